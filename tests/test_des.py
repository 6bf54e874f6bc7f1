"""Algorithm 3 (discrete-event simulation): event queue, bookkeeping, Eq. (5.1), caps, seeds, bad input."""

import hashlib
import math
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from trajdb import setup as C
from trajdb.simulate import des as des_module
from trajdb.simulate import des_kernels as K
from trajdb.simulate import des_plan
from trajdb.simulate.des import run_des, simulate_des
from trajdb.simulate.des_events import EVENT_FLUID, EVENT_IMPACT, des_summary
from trajdb.simulate.des_reference import simulate_des_reference
from trajdb.simulate.validation import compare_means

from .conftest import ChaoticFlight, FixedFlight

ROOT = Path(__file__).resolve().parents[1]
TABLE53 = ROOT / "pipelines" / "table53.toml"


def _digest(ds):
    h = hashlib.sha256()
    for k in ("event_time", "event_kind", "event_n_in", "event_n_out"):
        h.update(np.ascontiguousarray(ds[k].values).tobytes())
    return h.hexdigest()[:16]


#: setups of the bit-for-bit test: (overrides, n_events, N_final, flights, digest of the event log)
_GOLDEN = {
    "thesis": ({"des.t_final": 0.8, "des.t_transient": 0.4, "des.n0": 2}, 3129, 96, 4442, "a4eca4338ad94431"),
    "budget": ({"des.t_final": 0.6, "des.t_transient": 0.3, "des.n0": 5, "des.pool_budget": 150,
                "des.pool_roots": 32}, 2391, 84, 2232, "ecfe0c0ecebd4c74"),
    "model2": ({"des.t_final": 0.6, "des.t_transient": 0.3, "impact.dissipation.model": "energy_angle",
                "impact.dissipation.alpha0_inf": 0.4, "impact.dissipation.alpha0_sup": 0.9,
                "impact.dissipation.e_inf": 1e-8, "impact.dissipation.e_sup": 1e-8}, 2659, 99, 5452,
               "479bb2cd360f1286"),
}


@pytest.fixture(scope="module")
def table53():
    return C.load_des_config(TABLE53)


def test_table53_is_the_thesis_setup(table53):
    s = table53
    assert (s.flow.ustar, s.flow.z0, s.des.n0, s.des.t_final, s.des.t_transient) == (0.5, 1e-3, 1, 3.0, 1.5)
    assert (s.impact.dissipation.alpha_inf, s.impact.dissipation.alpha_sup) == (0.2, 0.6)
    assert s.impact.ejection.e_min == 5e-9 and s.impact.diameters.d == 5e-4
    assert (s.entrainment.f0, s.entrainment.n_inf) == (1e3, 100.0)
    ent = s.entrainment_model()
    assert ent.ejection.e1 == (5e-8, 5e-7) and ent.ejection.theta == (30.0, 80.0) and ent.ejection.phi == (-80, 80)
    assert ent.frequency(100.0) == pytest.approx(1e3 * math.exp(-1.0))


def _replay(times0, tau, t_final, f0, n_inf, n0):
    """The event sequence of the deterministic case, by an independent little simulation."""
    impacts = [tau] * n0
    N, t = n0, 1.0 / (f0 * math.exp(-n0 / n_inf))
    events = []
    while True:
        nxt_imp = min(impacts) if impacts else math.inf
        if min(t, nxt_imp) > t_final:
            break
        if nxt_imp <= t:
            impacts.remove(nxt_imp)
            N -= 1
            events.append((nxt_imp, EVENT_IMPACT, N))
        else:
            N += 1
            events.append((t, EVENT_FLUID, N))
            impacts.append(t + tau)
            t = t + 1.0 / (f0 * math.exp(-N / n_inf))
    return events


@pytest.mark.parametrize("engine", [simulate_des, simulate_des_reference])
def test_event_queue_order_in_a_deterministic_case(table53, engine):
    """Flights of exactly tau and no grain ever ejected: every event time is known in advance."""
    s = table53.replace({"impact.ejection.e_min": 1.0, "des.t_final": 0.5, "des.t_transient": 0.25, "des.n0": 3,
                         "entrainment.n_inf": 20.0})
    ds = engine(s, FixedFlight(tau=0.037), np.random.default_rng(0))
    expect = _replay(None, 0.037, 0.5, 1e3, 20.0, 3)
    assert ds.sizes["event"] == len(expect)
    np.testing.assert_allclose(ds.event_time.values, [e[0] for e in expect], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(ds.event_kind.values, [e[1] for e in expect])
    np.testing.assert_array_equal(ds.event_N.values, [e[2] for e in expect])
    assert (np.diff(ds.event_time.values) >= 0).all()


@pytest.mark.parametrize("engine, budget", [(simulate_des, 4_000_000), (simulate_des, 40),
                                            (simulate_des_reference, 4_000_000)])
def test_every_impact_ends_a_flight_launched_earlier(table53, engine, budget):
    """Flights of exactly tau with random ejections: the impacts are the launches shifted by tau
    (also when every growth of a batch is cut short by a tiny pool_budget)."""
    tau = 0.023
    s = table53.replace({"des.t_final": 0.8, "des.t_transient": 0.4, "des.n0": 2, "des.pool_budget": budget,
                         "des.pool_roots": 64})
    ds = engine(s, FixedFlight(tau=tau, gain=1.4), np.random.default_rng(9))
    t, kind = ds.event_time.values, ds.event_kind.values
    n_in, n_out = ds.event_n_in.values, ds.event_n_out.values
    launched = np.where(kind == EVENT_FLUID, 1, np.where(n_out == 1, 0, n_in + 1))
    starts = np.concatenate([np.zeros(2), np.repeat(t, launched)])
    expect = np.sort(starts + tau)
    expect = expect[expect <= 0.8]
    got = np.sort(t[kind == EVENT_IMPACT])
    assert got.size == expect.size and got.size > 200
    np.testing.assert_allclose(got, expect, rtol=0, atol=1e-9)
    assert (n_in[kind == EVENT_IMPACT] > 0).any() and (n_out == 1).any()


def test_same_seed_same_run_different_seed_different_run(table53, lookup):
    s = table53.replace({"des.t_final": 1.0, "des.t_transient": 0.5})
    a = simulate_des(s, lookup, np.random.default_rng(3))
    b = simulate_des(s, lookup, np.random.default_rng(3))
    xr.testing.assert_identical(a, b)
    c = simulate_des(s, lookup, np.random.default_rng(4))
    assert not np.array_equal(a.N.values, c.N.values)


def test_bookkeeping_and_balance(table53, lookup):
    ds = simulate_des(table53, lookup, np.random.default_rng(1))
    t, kind = ds.event_time.values, ds.event_kind.values
    n_in, n_out, N = ds.event_n_in.values, ds.event_n_out.values, ds.event_N.values
    assert (np.diff(t) >= 0).all() and t[-1] <= 3.0
    np.testing.assert_array_equal(N, 1 + np.cumsum(n_in - n_out))  # N_in - N_out = change in N
    assert ds.attrs["N_final"] - 1 == n_in.sum() - n_out.sum()
    assert ((kind == EVENT_FLUID) <= (n_in == 1)).all() and (n_out[kind == EVENT_FLUID] == 0).all()
    # fluid events follow each other by 1 / f_wind(N) of Eq. (3.7), N just after the event
    tf, Nf = t[kind == EVENT_FLUID], N[kind == EVENT_FLUID]
    np.testing.assert_allclose(np.diff(tf), np.exp(Nf[:-1] / 100.0) / 1e3, rtol=1e-9)
    # N(t) on the grid is N after the last event at or before each time
    grid = ds.time.values
    i = np.searchsorted(t, grid, side="right")
    np.testing.assert_array_equal(ds.N.values, np.where(i > 0, N[np.maximum(i - 1, 0)], 1))
    # Eq. (5.1) as a bookkeeping identity over the window [1.5, 3]
    a = ds.attrs
    N15 = N[np.searchsorted(t, 1.5, side="left") - 1]
    assert a["balance"] - a["f_out"] == pytest.approx((N[-1] - N15) / 1.5, abs=1e-9)
    assert a["steady_state"] == 1 and a["stop_reason"] == "t_final"
    # the standard setup is in the thesis's range (Table 5.4: N_in 1.8-1.9, f_out 1350-1450 Hz)
    assert 1.6 < a["N_in"] < 2.0 and 1150 < a["f_out"] < 1650 and 100 < a["mean_N"] < 300


def test_des_summary_by_hand():
    times = np.array([0.5, 1.0, 1.2, 1.6, 2.0])
    kind = np.array([EVENT_IMPACT, EVENT_FLUID, EVENT_IMPACT, EVENT_IMPACT, EVENT_FLUID])
    n_in = np.array([2, 1, 0, 0, 1])
    n_out = np.array([0, 0, 1, 0, 0])
    N = 1 + np.cumsum(n_in - n_out)  # 3, 4, 3, 3, 4
    s = des_summary(times, kind, n_in, n_out, N, 1, t_transient=1.0, t_end=2.0, reached_t_final=True,
                    tolerance=0.05)
    assert s["f_in"] == pytest.approx(2.0) and s["N_in"] == pytest.approx(1.0) and s["f_out"] == pytest.approx(1.0)
    # N = 4 on [1.0, 1.2), 3 on [1.2, 2.0): mean 3.2
    assert s["mean_N"] == pytest.approx(3.2)
    assert s["imbalance"] == pytest.approx(1.0) and s["steady_state"] == 0


def test_runaway_stops_at_the_particle_cap(table53, lookup):
    s = table53.replace({"flow.ustar": 0.7, "impact.dissipation.alpha_inf": 0.5,
                         "impact.dissipation.alpha_sup": 0.9, "des.max_particles": 3000})
    ds = simulate_des(s, lookup, np.random.default_rng(0))
    a = ds.attrs
    assert a["stop_reason"] == "particle_cap" and a["steady_state"] == 0 and a["N_final"] >= 3000
    assert a["t_end"] < 3.0 and np.isnan(ds.N.values[ds.time.values > a["t_end"]]).all()
    ev = simulate_des(s.replace({"des.max_particles": 100_000, "des.max_events": 2000}), lookup,
                      np.random.default_rng(0))
    assert ev.attrs["stop_reason"] == "event_cap" and ev.attrs["n_events"] == 2000


@pytest.mark.slow  # 24 runs for a statistic; quick: test_engine_reproduces_the_pure_python_engine_bit_for_bit
def test_batched_engine_agrees_with_the_one_event_at_a_time_reference(table53, lookup):
    s = table53.replace({"des.t_final": 1.0, "des.t_transient": 0.5})
    n = 12
    fast = [simulate_des(s, lookup, np.random.default_rng(100 + i)).attrs for i in range(n)]
    slow = [simulate_des_reference(s, lookup, np.random.default_rng(200 + i)).attrs for i in range(n)]
    for q in ("mean_N", "f_out"):
        c = compare_means([a[q] for a in fast], [a[q] for a in slow])
        assert c["within"], (q, c)


def test_seeds_do_not_depend_on_workers(table53, tmp_path):
    s = table53.replace({"des.t_final": 0.6, "des.t_transient": 0.3})
    model = FixedFlight(tau=0.05, gain=1.5)
    one = run_des(s, seeds=3, trajectory_model=model, workers=1, root_seed=5)
    two = run_des(s, seeds=3, trajectory_model=model, workers=2, root_seed=5, out=tmp_path / "des.nc")
    np.testing.assert_array_equal(one.N.values, two.N.values)
    np.testing.assert_array_equal(one.event_time.values, two.event_time.values)
    assert not np.array_equal(one.N.values[0], one.N.values[1])
    back = xr.open_dataset(tmp_path / "des.nc")
    try:
        assert back.N.dims == ("seed", "time")
        for k in ("mean_N", "N_in", "f_in", "f_out", "steady_state", "setup_toml", "root_seed", "trajectory_model"):
            assert k in back.attrs
        assert back.attrs["steady_state"] in (0, 1)
    finally:
        back.close()


def test_single_seed_file_has_the_summary_attributes(tmp_path, lookup):
    ds = run_des(TABLE53, out=tmp_path / "d.nc", trajectory_model=lookup, overrides={"des.t_final": 1.0,
                                                                                     "des.t_transient": 0.5})
    back = xr.open_dataset(tmp_path / "d.nc")
    try:
        assert back.N.dims == ("time",) and back.time.attrs["units"] == "s"
        for k in ("mean_N", "N_in", "f_in", "f_out"):
            assert back.attrs[k] == pytest.approx(ds.attrs[k])
        assert back.attrs["steady_state"] in (0, 1) and back.attrs["database"].endswith("surrogate.nc")
        assert "event_time" in back
    finally:
        back.close()


@pytest.mark.parametrize("overrides, words", [
    ({"entrainment.f0": 0.0}, ["entrainment.f0", "0.0"]),
    ({"entrainment.f0": -5.0}, ["entrainment.f0", "-5"]),
    ({"entrainment.n_inf": 0.0}, ["entrainment.n_inf"]),
    ({"des.t_final": 0.0}, ["des.t_final"]),
    ({"des.t_final": -1.0}, ["des.t_final", "-1"]),
    ({"des.t_transient": 3.0}, ["des.t_transient", "3.0"]),
    ({"des.speed": 2}, ["unknown", "speed", "[des]"]),
    ({"entrainment.onset": "magic"}, ["entrainment.onset", "magic"]),
    ({"impact.dissipation.model": "friction"}, ["impact.dissipation.model", "friction"]),
    ({"trajectory.model": "oracle"}, ["trajectory.model", "oracle"]),
])
def test_bad_setups_are_named(table53, overrides, words):
    with pytest.raises(ValueError) as err:
        table53.replace(overrides)
    for w in words:
        assert w in str(err.value)


def test_unknown_section_and_algorithm(tmp_path):
    text = TABLE53.read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text + "\n[wind]\nspeed = 3\n")
    with pytest.raises(ValueError, match=r"unknown section\(s\) \['wind'\]"):
        C.load_des_config(bad)
    with pytest.raises(ValueError, match="'genealogy' setup is needed"):
        C.load_genealogy_config(TABLE53)


def test_database_must_cover_the_setup(table53, lookup):
    with pytest.raises(ValueError, match=r"flow.ustar = 0.75 .*ustar range \[0.2, 0.7\]"):
        run_des(table53, trajectory_model=lookup, overrides={"flow.ustar": 0.75})
    with pytest.raises(ValueError, match="impact.diameters.d"):
        simulate_des(table53.replace({"impact.diameters.d": 1.2e-3}), lookup, np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"entrainment.e1 \(high\)"):
        simulate_des(table53.replace({"entrainment.e1": [5e-8, 5e-5]}), lookup, np.random.default_rng(0))


# --------------------------------------------------------------------------
# The compiled engine (trajdb.simulate.des_kernels): the same runs, bit for bit
# --------------------------------------------------------------------------

@pytest.mark.parametrize("case", sorted(_GOLDEN))
def test_engine_reproduces_the_pure_python_engine_bit_for_bit(table53, case):
    """The event logs of the pure-Python event loop the compiled one replaced (its last version, with the
    stop of the "budget" case below), pinned: the thesis's impact model (fused kernel), a growth cut by
    the budget, and Dissipation Model 2 (the impact model called as it is).  The "budget" case never ended
    in the Python loop: once every started root's stream reached T_final the loop asked for a growth
    that could not happen; the compiled loop stops there (every event up to T_final is known), which
    changes no run that ended."""
    overrides, n_events, n_final, flights, digest = _GOLDEN[case]
    ds = simulate_des(table53.replace(overrides), ChaoticFlight(), np.random.default_rng(11))
    a = ds.attrs
    assert (a["n_events"], a["N_final"], a["flights"], a["stop_reason"]) == (n_events, n_final, flights, "t_final")
    assert _digest(ds) == digest


@pytest.mark.parametrize("n, scale", [(700, 2e-6), (20, 2e-3)])
def test_fused_impact_kernel_draws_what_the_impact_model_draws(table53, n, scale):
    """launch_impacts = ImpactModel.impact (Dissipation Model 1, Ejection Model 2, Dirac bed):
    the same grains, angles, diameters and N_ej, and the Generator left in the same state; the second
    batch ejects more grains than the kernel's first room (4 per impact), so it grows it in mid-impact."""
    impact = table53.impact
    par = des_plan._fused_impact(impact)
    assert par is not None
    rng = np.random.default_rng(4)
    e0 = rng.uniform(0.0, 1.0, n) ** 3 * scale if n > 100 else rng.uniform(0.5, 1.0, n) * scale
    e0[:2] = (0.0, 2e-4)  # nothing ejected; many
    s_f = np.stack([rng.uniform(0.0, 1.0, n), e0, rng.uniform(0, 90, n), rng.uniform(-30, 30, n),
                    np.full(n, impact.diameters.d)])
    s_i = rng.integers(0, 50, n)
    a, b = np.random.default_rng(9), np.random.default_rng(9)
    ui, uf, n_ej = K.launch_impacts(s_i, s_f, *par, *K.rng_pointers(a))
    res = impact.impact(s_f[1], s_f[2], s_f[3], b, d0=s_f[4])
    np.testing.assert_array_equal(n_ej, res.n_ejected)
    np.testing.assert_array_equal(ui, s_i[res.parent])
    np.testing.assert_array_equal(uf[0], s_f[0][res.parent])
    for row, want in zip(uf[1:], (res.e1, res.theta1, res.phi1, res.d)):
        np.testing.assert_array_equal(row, want)
    assert n_ej[0] == 0 and n_ej[1] > 3 and a.random() == b.random()
    if n < 100:
        assert n_ej.sum() > 2 * max(64, 4 * n)


def test_fused_impact_kernel_and_the_impact_model_give_the_same_run(table53, lookup, monkeypatch):
    s = table53.replace({"des.t_final": 0.6, "des.t_transient": 0.3})
    fused = simulate_des(s, lookup, np.random.default_rng(2))
    monkeypatch.setattr(des_plan, "_fused_impact", lambda impact: None)
    plain = simulate_des(s, lookup, np.random.default_rng(2))
    xr.testing.assert_identical(fused, plain)


@pytest.mark.parametrize("overrides", [{}, {"impact.ejection.model": "equipartition", "impact.ejection.e_min": 2e-8}])
def test_room_of_the_engine_arrays_changes_nothing(table53, monkeypatch, overrides):
    """Every array of the engine (roots, pools, streams, heap, event log, a growth's events) grown from
    one entry on: the same run as with the usual first room."""
    s = table53.replace({"des.t_final": 0.5, "des.t_transient": 0.25, "des.n0": 3, **overrides})
    usual = simulate_des(s, ChaoticFlight(), np.random.default_rng(6))
    monkeypatch.setattr(des_module, "_ROOM", (1, 1, 1, 1, 1))
    tight = simulate_des(s, ChaoticFlight(), np.random.default_rng(6))
    xr.testing.assert_identical(usual, tight)
    assert usual.attrs["n_events"] > 1000


def test_run_does_not_depend_on_what_the_lookup_answered_before(table53, sim_database, lookup):
    """The DES asks the lookup at the run's one (d, u*, z0) (TrajectoryLookup.fixed), so a lookup used
    before (its tables cached) and a fresh one give the same run."""
    s = table53.replace({"des.t_final": 0.5, "des.t_transient": 0.25})
    fresh = C.trajectory_model(C.TrajectoryConfig(database=str(sim_database)))
    a = simulate_des(s, fresh, np.random.default_rng(8))
    lookup.impact_arrays(np.full(5000, 2e-7), np.full(5000, 45.0), np.zeros(5000), 5e-4, 0.5, 1e-3)
    b = simulate_des(s, lookup, np.random.default_rng(8))
    xr.testing.assert_identical(a, b)


def test_sort_of_a_growth_is_lexsort():
    """The streams' order (root, then time, ties kept): np.lexsort((t, r))."""
    rng = np.random.default_rng(0)
    for k, m, digits in [(1, 0, 3), (7, 300, 1), (512, 3000, 9), (3, 500, 2)]:
        r = rng.integers(0, k, m)
        t = np.round(rng.random(m), digits)
        np.testing.assert_array_equal(K.sort_by_root_then_time(r, t, k), np.lexsort((t, r)))


def test_sort_of_a_growth_with_many_events_per_root_is_lexsort():
    """Roots with many events (past the insertion sort's few) and many ties in time: np.lexsort((t, r))."""
    rng = np.random.default_rng(1)
    for k, m, digits in [(2, 5000, 1), (40, 20000, 2), (1, 49, 1), (1, 50, 3)]:
        r = rng.integers(0, k, m)
        t = np.round(rng.random(m), digits)
        np.testing.assert_array_equal(K.sort_by_root_then_time(r, t, k), np.lexsort((t, r)))


@pytest.mark.parametrize("case", ["plain", "budget", "outside"])
def test_compiled_growth_gives_the_run_of_one_call_per_generation(table53, lookup, monkeypatch, case):
    """A pool's growth in one compiled call, the lookup's own kernel flying each generation
    (:func:`~trajdb.simulate.des_growth.grow_generations`), and the loop of one lookup call and one
    generation kernel per generation it replaced: the same run to the bit, when a growth stops at the
    budget, and when the kernel finds launches outside its grid and hands them back to the trajectory model
    (here a grid narrowed to e1 <= 2e-7 J, answered by the lookup's full table)."""
    from trajdb.lookup_fixed import FixedLookup
    from trajdb.lookup_layout import AX_E1, FP_HI

    overrides = {"des.t_final": 0.6, "des.t_transient": 0.3, "des.n0": 3}
    if case == "budget":
        overrides.update({"des.pool_budget": 150, "des.pool_roots": 32})
    s = table53.replace(overrides)
    asked = []
    flights = des_module._Engine.flights
    monkeypatch.setattr(des_module._Engine, "flights", lambda eng, uf: asked.append(uf.shape[1]) or flights(eng, uf))
    if case == "outside":
        grid_of = FixedLookup.kernel_grid

        def narrow(self):
            g = grid_of(self)
            fp = g[2].copy()
            fp[FP_HI + AX_E1] = 2e-7
            return g[:2] + (fp,) + g[3:]

        monkeypatch.setattr(FixedLookup, "kernel_grid", narrow)
    compiled = simulate_des(s, lookup, np.random.default_rng(12))
    n_handed_back = len(asked)
    monkeypatch.setattr(des_plan, "_compiled_flights", lambda fixed, fused: None)
    asked.clear()
    per_generation = simulate_des(s, lookup, np.random.default_rng(12))
    xr.testing.assert_identical(compiled, per_generation)
    assert compiled.attrs["n_events"] > 1000 and len(asked) > 0
    assert (n_handed_back > 0) == (case == "outside")


def _summary_by_numpy(times, n_in, n_out, N_after, n0, t_transient, t_end):
    """The window sums of Table 5.4 in numpy (the formulas the compiled ones replaced)."""
    width = t_end - t_transient
    sel = (times >= t_transient) & (times <= t_end)
    inputs = sel & (n_in > 0)
    n_inputs = int(inputs.sum())
    i0 = int(np.searchsorted(times, t_transient, side="left"))
    N_start = float(N_after[i0 - 1]) if i0 > 0 else float(n0)
    edges = np.concatenate([[t_transient], times[sel], [t_end]])
    levels = np.concatenate([[N_start], N_after[sel]])
    return {"f_in": n_inputs / width, "N_in": float(n_in[inputs].sum() / n_inputs) if n_inputs else math.nan,
            "f_out": float(n_out[sel].sum()) / width, "mean_N": float(np.sum(levels * np.diff(edges)) / width)}


def test_event_columns_and_summary_are_numpys_to_the_bit():
    """The compiled event columns, sampled N(t) and window sums of des_summary / des_dataset against numpy's
    formulas: ties in time, events on the window's edges, windows before, across and after the events."""
    from trajdb.simulate import des_events as E

    rng = np.random.default_rng(3)
    m = 5000
    times = np.sort(np.round(rng.uniform(0.0, 3.0, m), 3))  # many ties
    codes = rng.choice([-1, 0, 1, 2, 3, 7], m)
    kind, n_in, n_out, N_after, n_fluid = E._columns(codes, 4)
    assert np.array_equal(n_in, np.where(codes < 0, 1, np.maximum(codes - 1, 0)))
    assert np.array_equal(n_out, np.where(codes < 0, 0, codes == 0)) and n_fluid == (codes < 0).sum()
    assert np.array_equal(kind, np.where(codes < 0, EVENT_FLUID, EVENT_IMPACT)) and kind.dtype == np.int8
    assert np.array_equal(N_after, 4 + np.cumsum(n_in - n_out))
    tgrid = np.arange(3001) * 1e-3
    idx = np.searchsorted(times, tgrid, side="right")
    want = np.where(idx > 0, N_after[np.maximum(idx - 1, 0)], 4).astype(float)
    want[tgrid > 2.5] = np.nan
    np.testing.assert_array_equal(E._sampled_n(times, N_after, 4, tgrid, 2.5), want)
    for t0, t1 in [(1.5, 3.0), (times[100], times[4000]), (0.0, 0.0005), (-1.0, 5.0), (3.5, 4.0)]:
        got = des_summary(times, kind, n_in, n_out, N_after, 4, t0, t1, True, 0.05)
        for k, v in _summary_by_numpy(times, n_in, n_out, N_after, 4, t0, t1).items():
            assert got[k] == v or (math.isnan(v) and math.isnan(got[k])), (k, t0, t1)


def test_des_dataset_is_put_together_as_the_constructor_makes_it(tmp_path):
    """des_dataset's direct assembly and xr.Dataset(...) of the same variables: identical, in the same order,
    with the same index, and the same bytes in a NetCDF file."""
    from trajdb.simulate.des_events import _dataset

    tgrid = np.arange(11) * 0.1
    data = {"N": ("time", np.arange(11.0), {"units": "1"}), "event_time": ("event", np.array([0.2, 0.5]), {}),
            "mean_N": ((), np.float64(2.5), {"units": "1"}), "steady_state": ((), np.int32(1), {})}
    a = _dataset(data, "time", tgrid, {"units": "s", "long_name": "time"})
    b = xr.Dataset(data, coords={"time": ("time", tgrid, {"units": "s", "long_name": "time"})})
    xr.testing.assert_identical(a, b)
    assert list(a.variables) == list(b.variables) and a.xindexes["time"].equals(b.xindexes["time"])
    a.to_netcdf(tmp_path / "a.nc")
    b.to_netcdf(tmp_path / "b.nc")
    assert (tmp_path / "a.nc").read_bytes() == (tmp_path / "b.nc").read_bytes()


# --------------------------------------------------------------------------
# What runs of one (setup, model) share: made once, the runs unchanged
# --------------------------------------------------------------------------

def test_a_kept_plan_gives_the_runs_of_a_fresh_one(table53, lookup, monkeypatch):
    """The plan of a (setup, model) (entrainment model, lifetimes, the lookup at the run's (d, u*, z0), the
    impact kernels) is made once and kept while both are the same objects: every run is the one a fresh plan
    gives, the coverage is checked again for another setup, and an uncovered setup still raises."""
    s = table53.replace({"des.t_final": 0.4, "des.t_transient": 0.2})
    checked = []
    check = des_plan.check_coverage
    monkeypatch.setattr(des_plan, "check_coverage", lambda su, m: checked.append(su) or check(su, m))
    fresh = []
    for seed in (3, 4):
        monkeypatch.setattr(des_plan, "_KEPT", [None])
        fresh.append(simulate_des(s, lookup, np.random.default_rng(seed)))
    monkeypatch.setattr(des_plan, "_KEPT", [None])
    checked.clear()
    kept = [simulate_des(s, lookup, np.random.default_rng(seed)) for seed in (3, 4, 3)]
    assert checked == [s]  # one plan for the three runs
    for a, b in zip(fresh + fresh[:1], kept):
        xr.testing.assert_identical(a, b)
        np.testing.assert_array_equal(a.event_time.values, b.event_time.values)
    other = s.replace({"flow.ustar": 0.45})
    assert not xr.Dataset.identical(simulate_des(other, lookup, np.random.default_rng(3)), kept[0])
    assert checked == [s, other]
    with pytest.raises(ValueError, match="impact.diameters.d"):
        simulate_des(s.replace({"impact.diameters.d": 1.2e-3}), lookup, np.random.default_rng(0))
    xr.testing.assert_identical(simulate_des(s, lookup, np.random.default_rng(4)), fresh[1])


def test_runs_share_the_time_index_not_its_attributes(table53, tmp_path):
    """The N(t) coordinate of runs on one time grid is made once (its pandas index, read only, shared as a
    shallow copy shares it); each run's Dataset is the constructor's, its coordinate's attributes its own,
    and its NetCDF file the same bytes."""
    s = table53.replace({"des.t_final": 0.3, "des.t_transient": 0.15})
    a, b = (simulate_des(s, FixedFlight(), np.random.default_rng(k)) for k in (1, 2))
    for ds in (a, b):
        data = {k: (v.dims, v.values, dict(v.attrs)) for k, v in ds.data_vars.items()}
        made = xr.Dataset(data, coords={"time": ("time", np.arange(301) * 1e-3, {"units": "s", "long_name": "time"})},
                          attrs=dict(ds.attrs))
        xr.testing.assert_identical(ds, made)
        assert list(ds.variables) == list(made.variables) and ds.xindexes["time"].equals(made.xindexes["time"])
        ds.to_netcdf(tmp_path / "a.nc")
        made.to_netcdf(tmp_path / "b.nc")
        assert (tmp_path / "a.nc").read_bytes() == (tmp_path / "b.nc").read_bytes()
    a.time.attrs["units"] = "ms"
    assert b.time.attrs["units"] == "s"
    assert simulate_des(s, FixedFlight(), np.random.default_rng(2)).time.attrs["units"] == "s"
    assert not a.time.values.flags.writeable
