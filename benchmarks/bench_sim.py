"""Speed of Algorithms 2 and 3 (issue 6): DES events per second and the genealogy tree.

``run()`` returns rows {"benchmark", "value", "unit", "target", "notes"}; every
time is the median of several repetitions after an untimed call that
compiles (or loads from the numba cache) every kernel.  Everything runs on
one core: the lookup's serial kernel, direct integration with
``parallel=False``.  In the same run:

* the DES of Table 5.3 with the lookup (target >= 2e6 events/s, issue 15;
  >= 2e5 in issue 6), on the standard 3 s and on a 30 s run (fixed costs
  amortised): the compiled event loop of :mod:`trajdb.simulate.des_kernels`;
* the same DES with direct integration (adaptive Dormand-Prince), and the
  ratio of the two (target >= 10x);
* the one-event-at-a-time reference DES (one model call per impact) with the
  lookup: the baseline of the batching;
* a 15-generation genealogy with about 1e5 grains in every generation
  (10^5 ancestors in a near-critical setup), and Table 5.2 from 10^5
  ancestors (target: seconds).

    python benchmarks/bench_sim.py     # prints the rows
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from trajdb.setup import TrajectoryConfig, load_des_config, load_genealogy_config, trajectory_model  # noqa: E402
from trajdb.simulate.des import simulate_des  # noqa: E402
from trajdb.simulate.des_reference import simulate_des_reference  # noqa: E402
from trajdb.simulate.genealogy import simulate_genealogy  # noqa: E402

REPEATS = 5
SHORT_REPEATS = 21  # the 3 s DES (a few ms a run)
SEED = 20240601
DATABASE = ROOT / "data" / "surrogate.nc"

# Near-critical genealogy (Fig. 5.18-(e): Dissipation Model 2, e_bar = 1e-8 J): N(g) stays ~N(0).
CRITICAL = {"impact.dissipation.model": "energy_angle", "impact.dissipation.alpha0_inf": 0.4,
            "impact.dissipation.alpha0_sup": 0.9, "impact.dissipation.e_inf": 1e-8,
            "impact.dissipation.e_sup": 1e-8}


def _median(fn, repeats=REPEATS):
    fn()  # compile / warm up / load caches
    times, out = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), times, out


def _des_rate(setup, model, engine=simulate_des, repeats=REPEATS):
    seeds = iter(range(SEED, SEED + 100))
    t, ts, ds = _median(lambda: engine(setup, model, np.random.default_rng(next(seeds)), record_events=False),
                        repeats)
    return ds.attrs["n_events"] / t, t, ts, ds


def _short_des_rate(setup, model, repeats=SHORT_REPEATS):
    """The 3 s DES: a run takes milliseconds, so the median of many runs (seeds one after another, after one
    that compiles) of each run's own events per second, which a busy moment of a shared machine moves less
    than the five of the longer rows.  Returns (rate, median time, times, last Dataset, events of each)."""
    seeds = iter(range(SEED, SEED + 100))
    simulate_des(setup, model, np.random.default_rng(next(seeds)), record_events=False)
    times, events, ds = [], [], None
    for _ in range(repeats):
        t = time.perf_counter()  # (the Generator made inside the time, as in the other rows)
        ds = simulate_des(setup, model, np.random.default_rng(next(seeds)), record_events=False)
        times.append(time.perf_counter() - t)
        events.append(ds.attrs["n_events"])
    rate = statistics.median(n / t for n, t in zip(events, times))
    return rate, statistics.median(times), times, ds, events


def run() -> list[dict]:
    """Benchmark rows: {"benchmark", "value", "unit", "target", "notes"}."""
    lookup = trajectory_model(TrajectoryConfig(database=str(DATABASE)))
    direct = trajectory_model(TrajectoryConfig(model="direct", method="adaptive", parallel=False))
    des = load_des_config(ROOT / "pipelines" / "table53.toml")
    rows = []

    rate_l, t_l, ts_l, ds_l, n_l = _short_des_rate(des, lookup)
    q1, _, q3 = statistics.quantiles(ts_l, n=4)
    rows.append({"benchmark": "DES (Table 5.3, T_final = 3 s), lookup, one core", "value": rate_l,
                 "unit": "events/s", "target": ">= 2e6",
                 "notes": f"median over {SHORT_REPEATS} seeds of each run's events / its time ({min(n_l)} to "
                          f"{max(n_l)} events, median {statistics.median(n_l):.0f}); time a run: median "
                          f"{t_l * 1e3:.2f} ms, quartiles {q1 * 1e3:.2f}, {q3 * 1e3:.2f}, "
                          f"{min(ts_l) * 1e3:.2f} to {max(ts_l) * 1e3:.2f}; the last run "
                          f"{ds_l.attrs['flights']} flights"})
    long = des.replace({"des.t_final": 30.0})
    rate_30, t_30, _, ds_30 = _des_rate(long, lookup, repeats=3)
    rows.append({"benchmark": "DES (Table 5.3, T_final = 30 s), lookup, one core", "value": rate_30,
                 "unit": "events/s", "target": ">= 2e6",
                 "notes": f"{ds_30.attrs['n_events']} events; median of 3: {t_30 * 1e3:.1f} ms"})
    rate_d, t_d, ts_d, ds_d = _des_rate(des, direct, repeats=3)
    rows.append({"benchmark": "DES (Table 5.3, T_final = 3 s), direct integration, one core", "value": rate_d,
                 "unit": "events/s", "target": "(baseline)",
                 "notes": f"adaptive DP5(4), rtol 1e-10; {ds_d.attrs['n_events']} events; median of 3: {t_d:.2f} s"})
    rows.append({"benchmark": "DES speed-up: lookup over direct integration", "value": rate_l / rate_d,
                 "unit": "x", "target": ">= 10x", "notes": "same setup, same batching, one core"})
    rate_r, t_r, _, ds_r = _des_rate(des.replace({"des.t_final": 1.0, "des.t_transient": 0.5}), lookup,
                                     engine=simulate_des_reference, repeats=3)
    rows.append({"benchmark": "DES one event at a time (reference engine), lookup", "value": rate_r,
                 "unit": "events/s", "target": "(baseline)",
                 "notes": f"two model calls per impact; T_final = 1 s, {ds_r.attrs['n_events']} events; "
                          f"batched engine is {rate_l / rate_r:.0f}x faster"})

    gen = load_genealogy_config(ROOT / "pipelines" / "table52.toml")
    crit = gen.replace({**CRITICAL, "ancestors.n": 100_000})
    seeds = iter(range(SEED, SEED + 100))
    t_g, ts_g, ds_g = _median(lambda: simulate_genealogy(crit, lookup, np.random.default_rng(next(seeds)),
                                                         record_grains=False), 3)
    N = ds_g.N.values
    rows.append({"benchmark": "genealogy, 15 generations of ~1e5 grains (16 flown), lookup, one core",
                 "value": t_g, "unit": "s", "target": "seconds",
                 "notes": f"near-critical setup (Fig. 5.18-(e)), N(0) = 1e5; N(g) from {N.min():.3g} to "
                          f"{N.max():.3g}, {N.sum():.3g} grains flown; median of 3 "
                          f"({', '.join(f'{x:.2f}' for x in ts_g)}); "
                          f"{N.sum() / t_g:.3g} grains/s"})
    t52 = gen.replace({"ancestors.n": 100_000})
    t_5, _, ds_5 = _median(lambda: simulate_genealogy(t52, lookup, np.random.default_rng(next(seeds)),
                                                      record_grains=True), 3)
    rows.append({"benchmark": "genealogy, Table 5.2 from 1e5 ancestors, grains recorded", "value": t_5,
                 "unit": "s", "target": "seconds",
                 "notes": f"{ds_5.N.values.sum():.3g} grains over {int((ds_5.N.values > 0).sum())} generations; "
                          "median of 3"})
    return rows


if __name__ == "__main__":
    for r in run():
        print(f"{r['benchmark']}: {r['value']:.4g} {r['unit']} (target {r['target']}) - {r['notes']}")
