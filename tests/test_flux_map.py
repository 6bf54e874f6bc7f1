"""Issue 15, item 2: Q over (u*, d) on the DES path with feedback, cell by cell equal to single runs."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import xarray as xr

from trajdb.studies.flux_map import QUICK_AXES, flux_map, interpolate_shape

PRESET = "feedback/quartz242"
#: a map small enough for a test: 1 s Algorithm 1 runs and DES runs on coarse families
SMALL = dict(diameters=(3.0e-4,), ustars=(0.45, 0.6), reference_ustar=(0.6,), check_ustar=(0.45,),
             axes=QUICK_AXES, state_step=0.3, des_times=(1.2, 0.6), seed=3, progress=False,
             overrides={"time.t_final": 1.2, "sampling.t_start": 0.6, "sampling.n_samples": 12})
_WALLS = ("wall_family", "wall_des", "wall_alg1", "family_reused")


def _data(ds):
    return ds.drop_vars([v for v in _WALLS if v in ds]).drop_attrs(deep=False)


@pytest.fixture(scope="module")
def small_map(tmp_path_factory):
    root = tmp_path_factory.mktemp("families")
    return flux_map(PRESET, family_root=root, **SMALL), root


def test_shape_is_linear_in_ustar_between_references_and_held_outside():
    a, b = np.array([1.0, 0.5, 0.1]), np.array([1.0, 0.7, 0.3])
    assert np.allclose(interpolate_shape(0.5, [0.4, 0.6], [a, b]), 0.5 * (a + b))
    assert np.allclose(interpolate_shape(0.45, [0.6, 0.4], [b, a]), 0.75 * a + 0.25 * b)  # order of refs free
    assert np.array_equal(interpolate_shape(0.2, [0.4, 0.6], [a, b]), a)
    assert np.array_equal(interpolate_shape(0.9, [0.4, 0.6], [a, b]), b)
    assert np.array_equal(interpolate_shape(0.9, [0.4], [a]), a)


def test_each_cell_is_the_des_run_on_its_family_and_alg1_the_run_of_its_overrides(small_map):
    from trajdb.family import FamilyLookup
    from trajdb.simulate.des_feedback import simulate_des_feedback
    from trajdb.studies.flux import _one_run, preset_for_diameter
    from trajdb.studies.lookup_feedback import des_setup_from_saltation

    m, root = small_map
    assert m["Q"].dims == ("d", "ustar") and m["Q"].shape == (1, 2)
    over = {**preset_for_diameter(PRESET, 3.0e-4), **SMALL["overrides"]}
    folders = json.loads(m.attrs["family_folders"])
    assert json.loads(m.attrs["des_box_ly"]) == {f"{3e-4:g}": 0.05}  # the DES on the preset's box (DES_BOX_D)
    for j, u in enumerate(SMALL["ustars"]):
        folder = root / folders[f"{3e-4:g},{u:g}"]
        setup = des_setup_from_saltation(PRESET, ustar=u, family_folder=folder, overrides=over, t_final=1.2,
                                         t_transient=0.6)
        one = simulate_des_feedback(setup, FamilyLookup(folder), np.random.default_rng([3, 0, j]))
        assert float(m["Q"][0, j]) == one.attrs["Q"] and float(m["mean_N"][0, j]) == one.attrs["mean_N"]
        assert int(m["steady"][0, j]) == one.attrs["steady_state"]
        # the held-out run (0.45) on the box narrowed by (300 / 350)^3 (flux_map.CHECK_BOX_D), the reference on all
        narrow = {"box.ly": 0.05 * (3 / 3.5) ** 3} if u == 0.45 else {}
        alg1 = _one_run(PRESET, {**over, "flow.ustar": u, **narrow}, 3)
        k = list(m["ustar_alg1"].values).index(u)
        assert float(m["Q_alg1"][0, k]) == alg1["Q"]
        assert math.isclose(float(m["Q_ratio"][0, k]), one.attrs["Q"] / alg1["Q"], rel_tol=1e-12)
    # role: the reference run shapes the families, the other is held out
    assert dict(zip(m["ustar_alg1"].values.tolist(), m["role_alg1"].values.tolist())) == {0.45: 1, 0.6: 0}
    assert m.attrs["alg1_tasks"] == 2 and m.attrs["cell_tasks"] == 2 and m.attrs["cell_tasks_per_second"] > 0


def test_des_box_d_narrows_the_des_runs_only_and_reuses_the_families_and_alg1_runs(small_map):
    from trajdb.family import FamilyLookup
    from trajdb.simulate.des_feedback import simulate_des_feedback
    from trajdb.studies.flux import preset_for_diameter
    from trajdb.studies.lookup_feedback import des_setup_from_saltation

    m, root = small_map
    narrow = flux_map(PRESET, family_root=root, **{**SMALL, "des_box_d": 3.5e-4})
    ly = 0.05 * (3 / 3.5) ** 3
    assert json.loads(narrow.attrs["des_box_ly"]) == {f"{3e-4:g}": pytest.approx(ly, rel=1e-12)}
    assert narrow.attrs["families_reused"] == 2 and narrow.attrs["alg1_reused"] == 2  # the box is not in them
    np.testing.assert_array_equal(narrow["Q_alg1"].values, m["Q_alg1"].values)
    over = {**preset_for_diameter(PRESET, 3.0e-4), **SMALL["overrides"], "box.ly": ly}
    folder = root / json.loads(narrow.attrs["family_folders"])[f"{3e-4:g},{0.6:g}"]
    setup = des_setup_from_saltation(PRESET, ustar=0.6, family_folder=folder, overrides=over, t_final=1.2,
                                     t_transient=0.6)
    one = simulate_des_feedback(setup, FamilyLookup(folder), np.random.default_rng([3, 0, 1]))
    assert narrow["Q"].sel(ustar=0.6).item() == one.attrs["Q"] != m["Q"].sel(ustar=0.6).item()


def test_family_records_the_interpolated_shape_and_states(small_map):
    from trajdb.family import FamilyLookup

    m, root = small_map
    folders = json.loads(m.attrs["family_folders"])
    fam = FamilyLookup(root / folders[f"{3e-4:g},{0.45:g}"]).family
    assert fam.ustar == 0.45 and np.allclose(fam.states, [0.0, 0.3, 0.45]) and fam.shape[0] == 1.0
    assert "interpolated from Algorithm 1 at u* = [0.6]" in fam.source


@pytest.mark.slow  # starts a 2-process tcp cluster; quick: test_cluster.py (tcp runner), the reuse tests here
def test_a_two_worker_tcp_cluster_gives_the_same_map_and_reuses_the_families(small_map):
    from trajdb.cluster import local_cluster

    serial, root = small_map
    with local_cluster(2) as (address, note):
        assert address.startswith("tcp://127.0.0.1:") and "2 worker processes" in note
        cluster = flux_map(PRESET, family_root=root, scheduler=address, **SMALL)
    xr.testing.assert_identical(_data(serial), _data(cluster))
    assert cluster.attrs["families_reused"] == 2 and int(cluster["family_reused"].sum()) == 2
    assert serial.attrs["alg1_reused"] == 0 and cluster.attrs["alg1_reused"] == 2  # the runs are kept too
    assert len(list((root / "alg1").glob("*.npz"))) == 2


def test_a_changed_shape_never_reuses_a_family(small_map, tmp_path):
    _, root = small_map
    other = flux_map(PRESET, family_root=root, **{**SMALL, "reference_ustar": (0.45,), "check_ustar": (0.6,)})
    assert other.attrs["families_reused"] == 0  # the shape comes from another run: new folders
    looser = flux_map(PRESET, family_root=root, **{**SMALL, "family_rtol": 1e-7})
    assert looser.attrs["families_reused"] == 0 and looser.attrs["family_rtol"] == 1e-7  # another tolerance too


@pytest.mark.parametrize("field, value", [("diameters", (-1e-4,)), ("ustars", ()), ("ustars", (0.4, 0.4)),
                                          ("reference_ustar", (float("nan"),)), ("family_rtol", 0.0),
                                          ("check_box_d", -1.0), ("check_box_d", "350 um"),
                                          ("des_box_d", 0.0), ("chain_hops", 1), ("chain_hops", 2.5)])
def test_bad_axes_are_refused_before_work(tmp_path, field, value):
    with pytest.raises(ValueError, match=field):
        flux_map(PRESET, family_root=tmp_path / "f", **{**SMALL, field: value})
    assert not (tmp_path / "f").exists()


@pytest.mark.slow  # the whole quick report (2 d x 3 u*, families and Algorithm 1 runs): 20-30 s on 2 cores
def test_make_flux_map_writes_figure_table_and_file(tmp_path):
    from trajdb.reports.maps import make_flux_map

    files = make_flux_map(tmp_path / "m", workers=1, quick=True, progress=False)
    assert sorted(f.name for f in files) == ["des_flux_map.csv", "des_flux_map.md", "des_flux_map.nc",
                                             "fig_des_flux_map.png"]
    md = (tmp_path / "m" / "des_flux_map.md").read_text()
    assert "tasks/s" in md and "held out" in md and "| d |" in md
    from .test_cf_outputs import cf_problems

    assert cf_problems(tmp_path / "m" / "des_flux_map.nc") == []
    with xr.open_dataset(tmp_path / "m" / "des_flux_map.nc") as ds:
        assert ds["Q"].attrs["units"] == "kg m-1 s-1" and ds.sizes["d"] == 2 and ds.sizes["ustar"] == 3
        assert ds["role_alg1"].attrs["flag_meanings"] == "family_shape held_out_check"
    assert (tmp_path / "m" / "families").is_dir()


@pytest.mark.slow  # an Algorithm 1 run twice (~8 s)
def test_a_damaged_kept_algorithm1_run_is_run_again(tmp_path):
    first = flux_map(PRESET, family_root=tmp_path, **SMALL)
    files = sorted((tmp_path / "alg1").glob("*.npz"))
    assert len(files) == 2
    files[0].write_bytes(b"not an npz")
    again = flux_map(PRESET, family_root=tmp_path, **SMALL)
    assert again.attrs["alg1_reused"] == 1 and again.attrs["families_reused"] == 2
    xr.testing.assert_identical(_data(first), _data(again))


@pytest.mark.parametrize("option", ["--out", "--families"])
def test_cli_refuses_a_file_for_a_folder_in_one_line(tmp_path, capsys, option):
    from trajdb.cli import main

    f = tmp_path / "a_file"
    f.write_text("x")
    args = ["figures", "fluxmap", "--quick", "--quiet", "--out", str(tmp_path / "out"), option, str(f)]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"trajdb: error: {option} {f}: is a file, not a folder"
    assert not (tmp_path / "out").exists()  # nothing made before the check


def test_the_des_with_feedback_sweeps_through_the_registry_like_single_runs(small_map, tmp_path):
    """A sweep of the feedback DES: run i of a case is the single run of the i-th spawned seed."""
    from trajdb.family import FamilyLookup
    from trajdb.simulate.common import seed_sequences
    from trajdb.simulate.des_feedback import simulate_des_feedback
    from trajdb.studies.flux import preset_for_diameter
    from trajdb.studies.lookup_feedback import des_setup_from_saltation
    from trajdb.studies.sweep import run_sweep

    m, root = small_map
    folder = root / json.loads(m.attrs["family_folders"])[f"{3e-4:g},{0.6:g}"]
    over = {**preset_for_diameter(PRESET, 3.0e-4), **SMALL["overrides"]}
    base = des_setup_from_saltation(PRESET, ustar=0.6, family_folder=folder, overrides=over, t_final=0.4,
                                    t_transient=0.2)
    (tmp_path / "base.toml").write_text(base.toml)
    (tmp_path / "sweep.toml").write_text('[sweep]\nname = "fb"\nbase = "base.toml"\n[[case]]\nlabel = "0.1 s"\n'
                                         '[[case]]\nlabel = "0.05 s"\nset = { "feedback.relax_time" = 0.05 }\n')
    res = run_sweep(tmp_path / "sweep.toml", seeds=2, root_seed=11, progress=False)
    ds = res.dataset
    assert ds.sizes["case"] == 2 and ds.attrs["algorithm"] == "des" and "Q_mean" in ds
    for c, (_, _, setup) in enumerate(res.sweep.setups()):
        alone = [simulate_des_feedback(setup, FamilyLookup(folder), np.random.default_rng(s))
                 for s in seed_sequences(11, 2)]
        combined = res.cases[c][1]
        for i, one in enumerate(alone):
            np.testing.assert_array_equal(combined.N.values[i], one.N.values)
            assert combined.Q_per_seed.values[i] == one.attrs["Q"]
        assert float(ds.Q_mean[c]) == combined.attrs["Q"] == pytest.approx(np.mean([a.attrs["Q"] for a in alone]))


@pytest.mark.parametrize("kw, msg", [({"shape": "field"}, "shape = 'field'"),
                                     ({"shape": "des", "des_times": (1.0, 0.5)}, "des_times")])
def test_bad_shape_options_are_refused_before_work(tmp_path, kw, msg):
    with pytest.raises(ValueError, match=msg):
        flux_map(PRESET, family_root=tmp_path / "f", **{**SMALL, **kw})
    assert not (tmp_path / "f").exists()


@pytest.mark.slow  # two cells, each shape iterated on its DES, and one Algorithm 1 run: ~10 s on 2 cores
def test_des_shaped_map_cells_are_their_own_iterations_and_alg1_only_checks(tmp_path):
    from trajdb.studies.family_shape import self_consistent_family
    from trajdb.studies.flux import preset_for_diameter

    kw = {**SMALL, "des_times": (None, None), "shape": "des"}
    ds = flux_map(PRESET, family_root=tmp_path / "f", **kw)
    assert ds.sizes["ustar_alg1"] == 1 and float(ds.ustar_alg1[0]) == 0.45 and int(ds.role_alg1[0]) == 1
    assert ds.attrs["reference_cells"] == 0 and "self-consistency" in ds.attrs["family_shape"]
    # the first cell of the chain (the highest u*) is the iteration of that cell alone, same seeds
    from trajdb.studies.family_shape import MAX_HOPS
    from trajdb.studies.flux_map import CHAIN_HOPS, MAP_RTOL

    # the map's tolerance and hops
    over = {**preset_for_diameter(PRESET, 3.0e-4), **SMALL["overrides"]}
    folder, alone, hist = self_consistent_family(PRESET, 0.6, tmp_path / "g", overrides=over, seed=3,
                                                 axes=QUICK_AXES, state_step=0.3, des_seed=[3, 0, 1],
                                                 rtol=MAP_RTOL, max_hops=CHAIN_HOPS or MAX_HOPS)
    assert ds.Q.sel(ustar=0.6).item() == alone.attrs["Q"] and ds.shape_iterations.sel(ustar=0.6).item() == len(hist)
    assert np.isfinite(ds.Q_ratio.values).all()


def test_batch_mean_error_is_the_spread_of_the_batch_means_and_the_error_of_iid_means():
    from trajdb.studies.flux_map_tasks import batch_mean_se

    x = np.repeat(np.arange(1.0, 11.0), 7)  # batch means 1..10 exactly
    assert batch_mean_se(x, 10) == pytest.approx(np.std(np.arange(1.0, 11.0), ddof=1) / math.sqrt(10), rel=1e-12)
    assert math.isnan(batch_mean_se(np.ones(15), 10))  # fewer than 2 values a batch
    # iid values: E[se^2] = sigma^2 / n; 400 series of 2000, the mean of se^2 has a relative MC error of
    # sqrt(2 / 9 / 400) = 2.4 % (10 batches: se^2 is sigma^2 / n x chi2(9) / 9): 4 errors allowed
    rng = np.random.default_rng(5)
    se2 = np.array([batch_mean_se(rng.normal(0.0, 2.0, 2000)) ** 2 for _ in range(400)])
    assert abs(se2.mean() / (4.0 / 2000) - 1.0) < 4 * math.sqrt(2 / 9 / 400)


def test_the_map_keeps_every_task_on_its_timeline_and_the_errors_of_both_paths(small_map):
    m, _ = small_map
    rows = json.loads(m.attrs["task_timeline"])
    assert sorted(r[0] for r in rows) == ["alg1 d=0.0003 u*=0.45", "alg1 d=0.0003 u*=0.6",
                                          "cell d=0.0003 u*=0.45", "cell d=0.0003 u*=0.6"]
    assert all(r[2] >= 0 and r[3] >= r[2] and r[4] >= 0 for r in rows)
    for v in ("Q_se", "Q_se_alg1"):
        q = m["Q" if v == "Q_se" else "Q_alg1"].values
        assert np.all((m[v].values > 0) & (m[v].values < 0.1 * q))
    rel = np.hypot(m.Q_se_alg1 / m.Q_alg1, m.Q_se.sel(ustar=m.ustar_alg1.values).values / m.Q_des_at_alg1)
    np.testing.assert_allclose(m.Q_ratio_se, m.Q_ratio * rel, rtol=1e-12)


def test_held_out_boxes_narrow_as_d_cubed_and_the_finest_grains_are_handed_out_first():
    from trajdb.studies.flux_map import _longest_first, check_box_factor

    assert check_box_factor(1.5e-4) == pytest.approx((1.5 / 3.5) ** 3, rel=1e-12)
    assert check_box_factor(5e-4) == check_box_factor(3.5e-4) == check_box_factor(1.5e-4, None) == 1.0
    d, u = (1.5e-4, 5e-4), (0.5, 0.7)
    tasks = [(("chain", 1), None, ()), (("chain", 0), None, ()), (("alg1", 1, 0), None, ()), (("alg1", 1, 1), None, ()),
             (("alg1", 0, 0), None, ()), (("alg1", 0, 1), None, ())]
    assert [t[0] for t in _longest_first(tasks, d, u)] == [("alg1", 0, 1), ("alg1", 0, 0), ("chain", 0),
                                                           ("alg1", 1, 1), ("alg1", 1, 0), ("chain", 1)]
