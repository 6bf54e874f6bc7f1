"""Issue 15, item 1: sweeps as dask tasks — the same results whatever the scheduler, resumable, gathered by case."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from trajdb.cli import main
from trajdb.studies import sweep as tsweep
from trajdb.studies.sweep import run_sweep

QUICK_DES = {"des.t_final": 0.3, "des.t_transient": 0.15}
#: attributes that say how and when, not what
_HOW = ("sweep_wall_seconds", "sweep_scheduler", "sweep_tasks_run")


def _data(ds: xr.Dataset) -> xr.Dataset:
    return ds.drop_attrs(deep=False)


@pytest.mark.slow  # starts a 2-process tcp cluster; quick: test_cluster.py (tcp runner), seeds-vs-workers tests
def test_serial_and_a_two_worker_tcp_cluster_give_the_same_sweep_bit_for_bit(sim_database):
    from trajdb.cluster import local_cluster

    serial = run_sweep("sweeps/fig5_22", seeds=2, overrides=QUICK_DES, database=sim_database, progress=False)
    with local_cluster(2) as (address, _):
        assert address.startswith("tcp://127.0.0.1:")
        cluster = run_sweep("sweeps/fig5_22", seeds=2, overrides=QUICK_DES, database=sim_database, progress=False,
                            scheduler=address)
    assert serial.dataset.sizes["case"] == 20 and serial.dataset.sizes["seed"] == 2
    xr.testing.assert_identical(_data(serial.dataset), _data(cluster.dataset))
    for (la, a), (lb, b) in zip(serial.cases, cluster.cases):
        assert la == lb
        xr.testing.assert_identical(a.drop_vars([v for v in a.data_vars if "wall" in v]),
                                    b.drop_vars([v for v in b.data_vars if "wall" in v]))
    assert cluster.dataset.attrs["sweep_scheduler"].startswith("tcp://127.0.0.1:")


def test_a_case_equals_the_same_run_outside_a_sweep(sim_database):
    from trajdb.setup import load_sweep
    from trajdb.simulate.des import run_des

    res = run_sweep("sweeps/fig5_22", seeds=2, overrides=QUICK_DES, database=sim_database, progress=False)
    sw = load_sweep("sweeps/fig5_22", QUICK_DES)
    label, _, setup = sw.cases[5]
    alone = run_des(setup, seeds=2, database=sim_database, record_events=False)
    assert res.cases[5][0] == label
    np.testing.assert_array_equal(res.cases[5][1]["N"].values, alone["N"].values)
    for k in ("mean_N", "N_in", "f_in", "f_out"):
        assert res.dataset[f"{k}_mean"].values[5] == alone.attrs[k]


def test_an_interrupted_sweep_resumes_without_recomputing_finished_runs(sim_database, tmp_path, monkeypatch):
    out = tmp_path / "s.nc"
    ref = run_sweep("sweeps/fig5_22", seeds=2, overrides=QUICK_DES, database=sim_database, progress=False)
    real = tsweep.write_netcdf
    n = []

    def stop_after_seven(ds, path, **kw):
        real(ds, path, **kw)
        n.append(path)
        if len(n) == 7:
            raise KeyboardInterrupt

    monkeypatch.setattr(tsweep, "write_netcdf", stop_after_seven)
    with pytest.raises(KeyboardInterrupt, match="7 of 40 runs finished and kept in"):
        run_sweep("sweeps/fig5_22", seeds=2, overrides=QUICK_DES, database=sim_database, progress=False, out=out)
    monkeypatch.setattr(tsweep, "write_netcdf", real)
    assert len(list(out.with_name("s.nc.parts").glob("case*_seed*.nc"))) == 7 and not out.exists()
    res = run_sweep("sweeps/fig5_22", seeds=2, overrides=QUICK_DES, database=sim_database, progress=False, out=out)
    assert res.n_tasks_run == 33
    xr.testing.assert_identical(_data(res.dataset), _data(ref.dataset))
    with xr.open_dataset(out) as f:
        xr.testing.assert_identical(_data(f.load()), _data(ref.dataset))
    assert not out.with_name("s.nc.parts").exists()


def test_a_different_sweep_is_not_mixed_with_finished_runs(sim_database, tmp_path, monkeypatch):
    out = tmp_path / "s.nc"
    monkeypatch.setattr(tsweep, "write_netcdf", lambda *a, **k: (_ for _ in ()).throw(KeyboardInterrupt))
    with pytest.raises(KeyboardInterrupt):
        run_sweep("sweeps/fig5_22", overrides=QUICK_DES, database=sim_database, progress=False, out=out)
    monkeypatch.undo()
    with pytest.raises(ValueError, match="made with a different sweep"):
        run_sweep("sweeps/fig5_22", overrides={**QUICK_DES, "flow.ustar": 0.55}, database=sim_database,
                  progress=False, out=out)


def test_the_model_is_built_once_per_worker_process(sim_database, monkeypatch):
    from trajdb.setup import TrajectoryConfig, load_sweep

    monkeypatch.setattr(tsweep, "_MODELS", {})
    setup = load_sweep("sweeps/fig5_22", QUICK_DES).base
    spec = (TrajectoryConfig(database=str(sim_database)), None, None)
    a = tsweep._worker_model(spec)
    b = tsweep._worker_model(spec)
    assert a is b and len(tsweep._MODELS) == 1
    tsweep._run_task("des", setup, np.random.SeedSequence(1), None, spec, False)
    assert len(tsweep._MODELS) == 1


@pytest.mark.parametrize("sweep,overrides", [
    ("sweeps/fig5_18", {"genealogy.g_max": 3}),
    ("sweeps_saltation/fig5_05", {"time.t_final": 0.2, "sampling.t_start": 0.1, "sampling.n_samples": 5,
                                  "initial.n0": 10, "initial.z_max": 0.05}),
])
def test_genealogy_and_algorithm_1_sweeps_run_through_it(sweep, overrides, sim_database):
    res = run_sweep(sweep, seeds=2, overrides=overrides, database=sim_database, progress=False)
    ds = res.dataset
    assert ds.sizes["case"] == len(res.cases) >= 2 and list(ds["case_label"].values) == [c for c, _ in res.cases]
    bounds = {v.attrs.get("bounds") or v.encoding.get("bounds") for v in ds.variables.values()}
    for k, v in ds.data_vars.items():
        if v.dtype.kind not in "OSU" and k not in bounds:  # bounds inherit their coordinate's units (CF 7.1)
            assert "units" in v.attrs and "long_name" in v.attrs, k


def test_cli_sweep_writes_the_gathered_file_and_refuses_to_overwrite(sim_database, tmp_path, capsys):
    argv = ["sweep", "--config", "sweeps/fig5_22", "--set", "des.t_final=0.3", "--set", "des.t_transient=0.15",
            "--database", str(sim_database), "--out", str(tmp_path), "--quiet", "--per-run"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "sweep fig5_22: 20 cases x 1 seed(s), 20 runs computed" in out and "| 19 | u* = 0.7 m/s |" in out
    with xr.open_dataset(tmp_path / "fig5_22.nc") as ds:
        assert ds.sizes["case"] == 20 and ds.attrs["algorithm"] == "des"
    assert len(list(tmp_path.glob("fig5_22_case*.nc"))) == 20
    assert main(argv) == 2
    assert "already exists; pass --overwrite" in capsys.readouterr().err


# -- the registry the sweep runs through ---------------------------------------------------------------------

def test_every_setup_finds_its_simulator_in_the_registry():
    from trajdb.setup import load_setup
    from trajdb.simulate.registry import SIMULATORS, get_simulator, simulator_for, simulator_names
    from trajdb.simulate.validation import VALIDATION_PATHS, validation_path

    assert simulator_for(load_setup("table52")).name == "genealogy"
    assert simulator_for(load_setup("table53")).name == "des"
    assert simulator_for(load_setup("table53", {"flow.feedback": "kok2009"})).name == "des_feedback"
    assert simulator_for(load_setup("table51")).name == "saltation"
    assert set(SIMULATORS) == {"genealogy", "des", "des_feedback", "saltation"}
    assert simulator_names() == ["genealogy", "des", "des_feedback", "saltation"]
    assert list(VALIDATION_PATHS) == ["genealogy", "des", "saltation"]
    assert set(VALIDATION_PATHS) <= set(SIMULATORS)
    from trajdb.cli import build_parser  # the command line offers exactly the simulators with a validation path

    sub = next(a for a in build_parser()._actions if getattr(a, "choices", None) and "validate-sim" in a.choices)
    algo = next(a for a in sub.choices["validate-sim"]._actions if a.dest == "algorithm")
    assert set(algo.choices) == set(VALIDATION_PATHS)
    assert not get_simulator("saltation").needs_model and get_simulator("des").needs_model
    with pytest.raises(ValueError, match="not known; allowed"):
        get_simulator("algorithm4")
    with pytest.raises(ValueError, match="no validation path"):
        validation_path("des_feedback")


def test_one_function_gives_every_simulator_its_seeds():
    from trajdb.simulate.common import DEFAULT_ROOT_SEED, per_run_seeds, seed_sequences
    from trajdb.simulate.registry import get_simulator

    spawned = get_simulator("des").seeds(7, 3)
    assert [s.spawn_key for s in spawned] == [(0,), (1,), (2,)] and {s.entropy for s in spawned} == {7}
    assert [s.spawn_key for s in seed_sequences(7, 3)] == [s.spawn_key for s in spawned]
    assert get_simulator("genealogy").seeds(None, 1)[0].entropy == DEFAULT_ROOT_SEED
    assert get_simulator("saltation").seeds(5, 3) == [5, 6, 7] == per_run_seeds(5, 3, "offset")
    assert get_simulator("saltation").seeds(None, 2) == [0, 1]
    with pytest.raises(ValueError, match="seed policy"):
        per_run_seeds(0, 2, "shuffle")
    with pytest.raises(ValueError, match="must be >= 1"):
        per_run_seeds(0, 0, "offset")


def test_an_algorithm_1_case_equals_the_same_runs_outside_a_sweep():
    from trajdb.simulate.saltation import run_saltation

    quick = {"time.t_final": 0.1, "sampling.t_start": 0.05, "sampling.n_samples": 3, "initial.n0": 10,
             "initial.z_max": 0.05}
    res = run_sweep("sweeps_saltation/fig5_05", seeds=2, root_seed=4, overrides=quick, progress=False)
    assert res.dataset.attrs["seed_streams"] == "run i of a case uses numpy.random.default_rng(root_seed + i)"
    label, case = res.cases[1]
    setup = list(res.sweep.setups())[1][2]
    alone = run_saltation(setup, seed=4, seeds=2, progress=False)
    assert list(case.seed.values) == [4, 5] == list(alone.seed.values)
    np.testing.assert_array_equal(case.Q.values, alone.Q.values)
    np.testing.assert_array_equal(case.n_airborne.values, alone.n_airborne.values)
