"""Stochastic wind families (trajdb.stochastic_family): build, seeds, lookup, against direct turbulent flights."""

import numpy as np
import pytest

from tests.feedback_helpers import D, PHYS, USTAR, Z0
from trajdb.family import WindFamily
from trajdb.stochastic_db import StochasticSettings, node_realisations, node_seed
from trajdb.stochastic_family import (FAMILY_SETTINGS, StochasticFamilyLookup, stochastic_family_lookup,
                                      stochastic_family_tables)
from trajdb.wind import log_levels

TINY = {"e1": (1e-9, 1e-8), "theta1": (30.0, 60.0), "phi1": (0.0, 90.0)}


def _family(states=(0.1, USTAR)):
    z, dl = log_levels(Z0, 0.5, 64)
    return WindFamily(d=D, ustar=USTAR, z0=Z0, dl=dl, shape=np.exp(-z / 0.02), states=list(states), physics=PHYS,
                      source="test")


def _settings(m=30):
    return StochasticSettings.from_mapping({**FAMILY_SETTINGS, "realisations": m})


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    folder = tmp_path_factory.mktemp("sfam") / "f"
    lookup, reused = stochastic_family_lookup(_family(), folder, _settings(), **TINY)
    assert not reused
    return folder, lookup


def test_nodes_are_stochastic_db_nodes_seeded_by_their_stacked_index(tiny):
    """Each node is stochastic_db's reducer of M flights in its state's wind, seeded by its flat index over
    (e1, theta1, phi1, d, u*_s, z0): recomputed here for one node of the second state."""
    folder, lookup = tiny
    fam, st = lookup.family, lookup.settings
    ds = lookup._lookup  # the StochasticLookup over the stacked grid
    assert np.array_equal(ds.axes["ustar"], fam.states)
    idx = int(np.ravel_multi_index((1, 0, 1, 0, 1, 0), (2, 2, 2, 1, 2, 1)))
    rng = np.random.Generator(np.random.PCG64(node_seed(st.seed, idx)))
    node = node_realisations(1e-8, 30.0, 90.0, D, USTAR, Z0, st, PHYS, rng, wind=fam.profile(fam.states[1]))
    flat = int(np.ravel_multi_index((1, 0, 1, 0, 1, 0), ds._lengths))
    assert np.array_equal(ds._qtab[flat], node["quantile"])
    assert np.array_equal(ds._ranks[flat], node["rank"])


def test_reopened_file_gives_the_same_tables(tiny):
    folder, lookup = tiny
    again = StochasticFamilyLookup(folder)
    assert np.array_equal(again._lookup._qtab, lookup._lookup._qtab, equal_nan=True)
    assert np.array_equal(again._lookup._ranks, lookup._lookup._ranks)
    assert np.array_equal(again._lookup._cnode, lookup._lookup._cnode)


@pytest.mark.slow
def test_workers_give_the_same_tables(tiny):
    folder, lookup = tiny
    two, _ = stochastic_family_tables(_family(), _settings(), **TINY, workers=2)
    flat = np.ascontiguousarray(two["quantile"].transpose("e1", "theta1", "phi1", "d", "ustar", "z0", "channel",
                                                          "level").values.reshape(lookup._lookup._qtab.shape))
    assert np.array_equal(flat, lookup._lookup._qtab, equal_nan=True)
    ranks = two["rank"].transpose("e1", "theta1", "phi1", "d", "ustar", "z0", "realisation", "channel").values
    assert np.array_equal(ranks.reshape(lookup._lookup._ranks.shape), lookup._lookup._ranks)


def test_same_seed_same_draws_whatever_the_batching(tiny):
    folder, lookup = tiny
    n = 40
    rng = np.random.default_rng(3)
    q = (rng.uniform(1e-9, 1e-8, n), rng.uniform(30, 60, n), rng.uniform(-90, 90, n), np.full(n, D), USTAR, Z0)
    lookup.set_wind_state(0.2)
    whole = lookup.impact_arrays(*q, rng=np.random.default_rng(7))
    for chunk in (1, 7):
        g = np.random.default_rng(7)
        parts = [lookup.impact_arrays(*(a[i:i + chunk] for a in q[:4]), USTAR, Z0, rng=g) for i in range(0, n, chunk)]
        for k in whole:
            assert np.array_equal(np.concatenate([p[k] for p in parts]), whole[k]), k
    assert np.all(whole["status"] == 0)
    # the state moves the draws; set_wind_state clamps to the states
    lookup.set_wind_state(5.0)
    assert lookup.ustar_surface == USTAR
    other = lookup.impact_arrays(*q, rng=np.random.default_rng(7))
    assert not np.array_equal(other["e0"], whole["e0"])


def test_queries_off_the_family_flow_are_refused(tiny):
    _, lookup = tiny
    with pytest.raises(ValueError, match="is not the wind family's u\\*"):
        lookup.impact_arrays([1e-9], [30.0], [0.0], [D], 0.5, Z0, rng=np.random.default_rng(0))


def test_setup_refuses_wrong_combinations(tiny, tmp_path):
    """turbulence with feedback needs trajectory.model = 'family'; a stochastic family needs turbulence on (and
    the same settings); a deterministic family with turbulence is refused -- one line each."""
    from tests.feedback_helpers import des_feedback_setup, small_family
    from trajdb.setup import check_coverage

    folder, _ = tiny
    with pytest.raises(ValueError, match="needs trajectory.model = 'family'"):
        des_feedback_setup(folder, 0.2, 0.1, 0.005, **{"turbulence.model": "langevin", "trajectory.model": "lookup"})
    with pytest.raises(ValueError, match="trajectory.outside = 'integrate' is not available"):
        des_feedback_setup(folder, 0.2, 0.1, 0.005, **{"turbulence.model": "langevin"})
    from trajdb.setup.common import trajectory_model

    plain = des_feedback_setup(folder, 0.2, 0.1, 0.005, **{"trajectory.outside": "nan"})
    model = trajectory_model(plain.trajectory)
    assert isinstance(model, StochasticFamilyLookup)
    with pytest.raises(ValueError, match="turbulence.model = 'none' but the trajectory model"):
        check_coverage(plain, model)
    turb = des_feedback_setup(folder, 0.2, 0.1, 0.005, **{"turbulence.model": "langevin", "trajectory.outside": "nan",
                                                        "turbulence.sigma_u": 2.0})
    with pytest.raises(ValueError, match="turbulence.sigma_u = 2.0 differs"):
        check_coverage(turb, model)
    det = small_family(tmp_path / "det")
    with pytest.raises(ValueError, match="answers one deterministic flight"):
        check_coverage(des_feedback_setup(det, 0.2, 0.1, 0.005, **{"turbulence.model": "langevin",
                                                                 "trajectory.outside": "nan"}),
                       trajectory_model(des_feedback_setup(det, 0.2, 0.1, 0.005).trajectory))


@pytest.mark.slow
def test_des_with_feedback_and_turbulence_runs_and_repeats(tiny):
    """The DES with feedback takes the stochastic family (the compiled slab loop): same seed, same run."""
    from tests.feedback_helpers import des_feedback_setup
    from trajdb.simulate.des_feedback import simulate_des_feedback

    folder, lookup = tiny
    setup = des_feedback_setup(folder, 0.1, 0.05, 0.005, **{"turbulence.model": "langevin",
                                                            "trajectory.outside": "nan", "des.n0": 20,
                                                            "entrainment.e1": [1e-9, 5e-9]})
    a = simulate_des_feedback(setup, lookup, np.random.default_rng(11))
    b = simulate_des_feedback(setup, StochasticFamilyLookup(folder), np.random.default_rng(11))
    assert a.attrs["des_feedback_engine"] == "compiled"
    assert a.attrs["n_impacts"] > 0
    assert np.array_equal(a.N.values, b.N.values, equal_nan=True) and a.attrs["Q"] == b.attrs["Q"]
    c = simulate_des_feedback(setup, lookup, np.random.default_rng(12))
    assert not np.array_equal(a.N.values, c.N.values, equal_nan=True)


@pytest.mark.slow
@pytest.mark.parametrize("m", [100, 250])
def test_lookup_against_direct_turbulent_flights_in_a_state(tmp_path, m):
    """Off-node ejections (inside cells in e1, theta1, phi1 and between two states): M lookup draws against 1000
    direct turbulent flights in the wind of the query's state (the family's profile at that u*_s), two-sample KS
    per output at alpha = 0.01.  At most one failure among the 4 x 5 tests is allowed (the expected count at
    alpha 0.01 with an exact lookup is 0.2; the lookup's own interpolation adds to it)."""
    from scipy.stats import ks_2samp

    from trajdb.trajectory import DirectTrajectories

    fam = _family(states=(0.2, 0.3, USTAR))
    st = _settings(m)
    axes = {"e1": (1e-9, 3e-9, 1e-8, 3e-8), "theta1": (30.0, 40.0, 50.0, 60.0), "phi1": (0.0, 45.0)}
    center = {"e1": tuple(np.geomspace(1e-9, 3e-8, 13)), "theta1": tuple(np.arange(30.0, 60.1, 2.5)),
              "phi1": (0.0, 15.0, 30.0, 45.0)}
    lookup, _ = stochastic_family_lookup(fam, tmp_path / "f", st, **axes, center_axes=center)
    fails, tests = [], 0
    rng = np.random.default_rng(5)
    for e1, th, ph, us in [(2e-9, 35.0, 20.0, 0.3), (5e-9, 45.0, 10.0, 0.25), (1.5e-8, 55.0, 30.0, 0.35),
                           (4e-9, 52.0, 40.0, 0.3)]:
        lookup.set_wind_state(us)
        drawn = lookup.impact_arrays(np.full(m, e1), np.full(m, th), np.full(m, ph), np.full(m, D), USTAR, Z0,
                                     rng=rng)
        direct = DirectTrajectories(method=st.integrator, physics=PHYS, parallel=False, wind=fam.profile(us),
                                    turbulence=st.turbulence, rng=np.random.default_rng(9))
        ref = direct.impact_arrays(np.full(1000, e1), th, ph, D, USTAR, Z0)
        for k in ("e0", "theta0", "t_impact", "x_impact", "z_max"):
            tests += 1
            p = ks_2samp(drawn[k], ref[k]).pvalue
            if p < 0.01:
                fails.append((e1, th, ph, us, k, p))
    assert len(fails) <= 1, fails


def test_des_preset_takes_turbulence_now():
    """`trajdb des --config <preset with turbulence>` is no longer refused: the preset check passes it."""
    from trajdb.studies.des_preset import check_preset

    cfg = check_preset("pipelines/calibrated/creyssels242.toml")
    assert cfg.turbulence.model == "langevin" and cfg.flow.feedback == "kok2009"


@pytest.mark.slow
def test_des_with_feedback_and_turbulence_against_algorithm1_at_one_ustar(tmp_path):
    """The issue's target at one Creyssels u* (0.41234 m/s), one seed a side, both on half the preset's bed
    sides (Q is per width; mean N is compared on the same bed): Q and mean N of the DES with feedback and
    turbulence on a stochastic family (M = 50, Algorithm 1's shape) within 10 % of Algorithm 1 with both."""
    from trajdb.studies.stochastic_feedback import compare_turbulent

    row = compare_turbulent("pipelines/calibrated/creyssels242.toml", [0.41234], tmp_path, seeds=1,
                            realisations=50, overrides={"box.lx": 0.025, "box.ly": 0.025}, progress=None)[0]
    assert row["engine"] == "compiled"
    assert abs(row["Q_ratio"] - 1) <= 0.10, row
    assert abs(row["N_ratio"] - 1) <= 0.10, row


@pytest.mark.slow
def test_turbulent_des_keeps_up_at_a_held_out_cell_of_the_flux_map(tmp_path):
    """The issue's target at one of the flux map's held-out cells (200 um, u* = 0.5 m/s), one seed a side: the map's
    preset moved to d with turbulence on, both paths on the map's narrowed check box; Q and mean N within 10 %."""
    from trajdb.studies.flux_map import check_box_factor
    from trajdb.studies.stochastic_feedback import compare_turbulent_held_out, held_out_cells

    assert len(held_out_cells()) == 10 and (2e-4, 0.5) in held_out_cells()
    row = compare_turbulent_held_out(tmp_path, [(2e-4, 0.5)], seeds=1, progress=None)[0]
    assert row["box_ly"] == pytest.approx(0.05 * check_box_factor(2e-4)) and row["d"] == 2e-4
    assert abs(row["Q_ratio"] - 1) <= 0.10, row
    assert abs(row["N_ratio"] - 1) <= 0.10, row

@pytest.mark.slow
def test_shape_iteration_runs_on_a_stochastic_family(tmp_path, monkeypatch):
    """family_shape with turbulence on: each iteration builds a stochastic family and runs the turbulent DES
    (small axes, M = 20, short times: that it runs and records its iterations, not its accuracy)."""
    import trajdb.studies.turbulent_family as sf
    from trajdb.studies.family_shape import self_consistent_family

    small = {"e1": tuple(np.geomspace(1e-11, 3e-6, 6)), "theta1": (10.0, 30.0, 50.0, 70.0, 85.0),
             "phi1": (0.0, 90.0, 180.0)}
    monkeypatch.setattr(sf, "turbulent_family_axes", lambda d, physics: (small, small))
    monkeypatch.setattr(sf, "ITERATION_REALISATIONS", 20)
    over = {"time.t_final": 1.0, "sampling.t_start": 0.5, "box.lx": 0.025, "box.ly": 0.025}
    folder, ds, hist = self_consistent_family("pipelines/calibrated/creyssels242.toml", 0.41234, tmp_path,
                                              overrides=over, max_iter=2, max_coarse=0, state_step=0.2)
    assert folder.name.endswith("_turbulent") and len(hist) >= 1
    assert ds.attrs["des_feedback_engine"] == "compiled" and ds.attrs["Q"] > 0


def test_grazing_and_slow_nodes_fly_with_the_fine_rule_and_land():
    """A node whose drag-free flight lasts under MIN_NODE_STEPS steps of the settings' rule (slow, grazing) takes
    FINE_RULE; every node down to 1e-11 J and up to 89.5 degree then lands in all its realisations."""
    from trajdb.stochastic_family import FINE_RULE, node_settings

    st = _settings(20)
    assert node_settings(st, 1e-8, 45.0, D, PHYS) is st
    fine = node_settings(st, 4e-9, 88.0, D, PHYS)
    assert fine.rule.e_axis == FINE_RULE["e_axis"] and fine.turbulence == st.turbulence and fine.seed == st.seed
    ds, center = stochastic_family_tables(_family(), st, e1=(1e-11, 1e-9), theta1=(85.0, 89.5), phi1=(0.0,))
    assert np.all(ds["status"].values == 0) and np.all(ds["n_landed"].values == 20)
    assert np.all(center["status"].values == 0)


@pytest.mark.slow
def test_hop_stress_flies_turbulent_hops_when_asked():
    """The shape iteration with turbulence on flies the window's hops with the Langevin fluctuations (Algorithm 1's
    kernels and draws): same rng, same stress; another from the mean-wind count, which is unchanged without it."""
    from trajdb.studies.family_shape import hop_stress
    from trajdb.turbulence import Turbulence

    fam = _family()
    z, dl = log_levels(Z0, 0.5, 64)
    g = np.random.default_rng(0)
    n = 200
    hops = (g.uniform(1e-9, 1e-8, n), g.uniform(30, 70, n), g.uniform(-30, 30, n), np.full(n, D))
    kw = dict(wind=fam.profile(0.2), ustar=USTAR, z0=Z0, level_z=z, dl=dl, dt=1e-3, physics=PHYS)
    mean = hop_stress(*hops, **kw)
    assert np.array_equal(mean, hop_stress(*hops, **kw, turbulence=Turbulence(), rng=np.random.default_rng(1)))
    t1 = hop_stress(*hops, **kw, turbulence=Turbulence(model="langevin"), rng=np.random.default_rng(1))
    t2 = hop_stress(*hops, **kw, turbulence=Turbulence(model="langevin"), rng=np.random.default_rng(1))
    assert np.array_equal(t1, t2) and not np.array_equal(t1, mean)
    assert 0.5 < t1[0] / mean[0] < 2.0  # the same hops, the same order of stress at the bed


def test_threaded_and_single_thread_draws_are_the_same(tiny):
    """A batch of SERIAL_BELOW or more draws on the threaded kernel, a smaller one on the single-thread one: the
    same numbers."""
    from trajdb.stochastic_lookup import SERIAL_BELOW

    _, lookup = tiny
    n = SERIAL_BELOW + 88
    rng = np.random.default_rng(4)
    q = (rng.uniform(1e-9, 1e-8, n), rng.uniform(30, 60, n), rng.uniform(-90, 90, n), np.full(n, D))
    lookup.set_wind_state(0.3)
    whole = lookup.impact_arrays(*q, USTAR, Z0, rng=np.random.default_rng(8))
    g = np.random.default_rng(8)
    parts = [lookup.impact_arrays(*(a[i:i + 100] for a in q), USTAR, Z0, rng=g) for i in range(0, n, 100)]
    for k in whole:
        assert np.array_equal(np.concatenate([p[k] for p in parts]), whole[k]), k


def test_a_node_not_whole_flies_again_with_half_the_step(monkeypatch):
    """Grazing launches of coarse sand (500 um, 89.5 degree, 6.5e-8 J: a hop of ~1.5 ms, 7 steps of the fine rule)
    do not land in every realisation; such a node flies again from its own seed with halved steps and lands."""
    import trajdb.stochastic_family as sf
    from trajdb.physics import Physics

    z, dl = log_levels(Z0, 0.5, 64)
    fam = WindFamily(d=5e-4, ustar=0.7, z0=Z0, dl=dl, shape=np.exp(-z / 0.02), states=[0.3, 0.7], physics=Physics(rho_sand=2650.0),
                     source="test")
    axes = {"e1": (6.5e-8,), "theta1": (89.5,), "phi1": (0.0,)}
    args = (fam, _settings(20), axes, 0)
    monkeypatch.setattr(sf, "REFINE_TRIES", 0)
    assert sf._state_nodes(args)["status"][0, 0, 0] == 1
    monkeypatch.undo()
    node = sf._state_nodes(args)
    assert node["status"][0, 0, 0] == 0 and node["n_landed"][0, 0, 0] == 20


def test_path_ratios_are_the_ratio_of_the_seed_means_with_its_error():
    from trajdb.studies.flux import mean_se, path_ratios, ratio_se

    row = path_ratios({"Q_des": [1.0, 1.2, 1.1], "Q_alg1": [1.0, 0.9], "N_des": [10.0, 12.0], "N_alg1": [11.0, 11.0]})
    a, sa = mean_se([1.0, 1.2, 1.1])
    b, sb = mean_se([1.0, 0.9])
    assert (row["Q_ratio"], row["Q_ratio_se"]) == ratio_se(a, sa, b, sb) and row["Q_ratio"] == pytest.approx(1.1 / 0.95)
    assert row["N_ratio"] == pytest.approx(1.0) and row["N_ratio_se"] > 0


def test_nodes_flown_in_one_call_are_the_nodes_flown_one_by_one():
    """_state_nodes flies every node's first flights in one compiled call (one Generator a node): the same
    quantiles, ranks, counts and steps to the bit as node_realisations node by node with the node's settings
    (FINE_RULE for the slow grazing ones), and a node not whole flown again from its seed with halved steps."""
    import trajdb.stochastic_family as sf
    from trajdb.physics import Physics

    z, dl = log_levels(Z0, 0.5, 64)
    fam = WindFamily(d=5e-4, ustar=0.7, z0=Z0, dl=dl, shape=np.exp(-z / 0.02), states=[0.3, 0.7],
                     physics=Physics(rho_sand=2650.0), source="test")
    axes = {"e1": (1e-9, 6.5e-8), "theta1": (40.0, 89.5), "phi1": (0.0, 90.0)}
    st = _settings(20)
    again = 0
    for s in range(2):
        got = sf._state_nodes((fam, st, axes, s))
        steps = 0
        for a, e in enumerate(axes["e1"]):
            for b, t in enumerate(axes["theta1"]):
                for c, p in enumerate(axes["phi1"]):
                    idx = int(np.ravel_multi_index((a, b, c, 0, s, 0), (2, 2, 2, 1, 2, 1)))
                    node_st = sf.node_settings(st, e, t, fam.d, fam.physics)
                    for _ in range(sf.REFINE_TRIES + 1):
                        rng = np.random.Generator(np.random.PCG64(node_seed(st.seed, idx)))
                        ref = node_realisations(e, t, p, fam.d, fam.ustar, fam.z0, node_st, fam.physics, rng,
                                                wind=fam.profile(fam.states[s]))
                        steps += ref["steps"]
                        if ref["status"] == 0:
                            break
                        node_st, again = sf.halved(node_st), again + 1
                    assert np.array_equal(got["quantile"][a, b, c], ref["quantile"], equal_nan=True)
                    assert np.array_equal(got["rank"][a, b, c], ref["rank"])
                    assert (got["n_landed"][a, b, c], got["status"][a, b, c]) == (ref["n_landed"], ref["status"])
        assert got["steps"] == steps
    assert again > 0  # the grazing node of the weaker state flew again
