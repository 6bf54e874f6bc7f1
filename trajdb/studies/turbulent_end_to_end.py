"""A new turbulent case on the fast path end to end, against Algorithm 1 (issue: the fast path keeps up).

For each u* of an Algorithm 1 preset with feedback and turbulence (e.g. pipelines/calibrated/creyssels242.toml):

1. ``trajdb des --config`` as a function (:func:`trajdb.studies.des_preset.des_from_preset`), its families built
   in an empty folder: the shape iterated on the deterministic DES, then the turbulent step(s) on a stochastic
   family (:func:`trajdb.studies.family_shape.self_consistent_family`), ``seeds`` DES runs with turbulence
   (run 0 the iteration's last), timed whole;
2. Algorithm 1 with feedback and turbulence over ``seeds`` seeds (:func:`trajdb.studies.flux.ustar_sweep`, seed
   ``seed + k``), timed whole;

and :func:`compare_preset_turbulent` tabulates Q and mean N of both paths (mean +- standard error over seeds),
their ratios with the standard error of the ratio (:func:`trajdb.studies.flux.ratio_se`), the walls of both
paths and the fast path's share spent on its families.  Unlike
:func:`trajdb.studies.stochastic_feedback.compare_turbulent` (the family's shape from Algorithm 1's tau_p), no
Algorithm 1 run enters the fast path here: this is the path a new case takes.

``python -m trajdb.studies.turbulent_end_to_end OUT.json SEEDS SIDE u* ...`` runs it (SIDE: the bed's sides as a
fraction of the preset's, both paths), one JSON line per u* appended to OUT.json.

Measured (pipelines/calibrated/creyssels242.toml, 2 seeds a side, seed 0; nice 10 on the shared 2-core machine at
a load of 2-15, so walls compare only within a row and CPU seconds (process_time) are the steadier measure).
Accuracy, both paths on half the preset's bed sides (0.025 m), the DES's Python slab loop (the compiled loop on
stochastic families, merged after, is the same run to the bit):

======== ================== ============== ============== ===================== ==================
u* [m/s] family             Q DES / Alg 1  N DES / Alg 1  turbulent step change CPU path / Alg 1
======== ================== ============== ============== ===================== ==================
0.32694  M = 50, 5 states   0.988 +- 0.020 0.979 +- 0.003 0.0149 (converged)    24.0 / 8.1 s
0.49282  M = 50, 6 states   1.015 +- 0.012 0.996 +- 0.008 0.0115 (converged)    25.3 / 12.4 s
0.68982  M = 50, 8 states   1.002 +- 0.006 0.999 +- 0.002 0.0171 (converged)    32.7 / 14.1 s
0.32694  M = 50, thinned: 5 0.988 +- 0.020 0.979 +- 0.003 (the same family)     23.1 / 8.6 s
0.49282  M = 50, thinned: 4 1.022 +- 0.008 1.007 +- 0.003 0.0163 (converged)    22.9 / 14.1 s
0.68982  M = 50, thinned: 4 1.013 +- 0.010 0.996 +- 0.004 0.0258 (converged)    26.0 / 16.6 s
======== ================== ============== ============== ===================== ==================

(thinned: :func:`trajdb.studies.family_shape.turbulent_states`, the states up to the deterministic DES's u*_s +
0.15 m/s, then u*.)  Q and mean N within 10 % at all three u* in every variant.  Cost at the preset's own size
(0.05 m bed sides), u* = 0.49282 m/s, 2 seeds:

* before (every iteration on a stochastic family of M = 100: 4 families; the Python slab loop): Q 1.031 +- 0.004,
  N 1.004 +- 0.002; wall 468.9 s vs 130.3 s (3.60), CPU 124.1 s vs 29.9 s (4.15);
* M = 50, all states, the Python slab loop: Q 1.020 +- 0.004, N 0.998 +- 0.002; wall 137.3 vs 83.9 s (1.64), CPU
  43.3 vs 24.8 s (1.75);
* the schedule before (4 families, M = 100) with the compiled slab loop: Q 1.023 +- 0.004, N 0.999 +- 0.002; wall
  341.0 vs 119.9 s (2.84), CPU 102.0 vs 29.0 s (3.52);
* M = 50, thinned states, the compiled slab loop, twice (the same Q and N to the bit: Q 1.021 +- 0.007, N 0.999 +-
  0.003): wall 111.1 vs 100.8 s (1.10) and 86.7 vs 97.5 s (0.89), CPU 22.4 vs 22.2 s (1.01) and 19.4 vs 25.0 s
  (0.78).  Of the second's 19.4 CPU-s: deterministic stages 4.0, the stochastic family 10.8, the DES's run 0 (in
  the iteration) 1.8, its hops 0.2, the rest (the second seed, output) 2.7; the first run's run 0 took 6.0 CPU-s
  (not understood).

So with turbulence a new case costs about one Algorithm 1 run (CPU 0.78-1.01 at 2 seeds), no longer 3.5-4.2; the
stochastic family is now the largest part (about half).

The turbulent step's family made cheaper, each lever alone (seed 0, u* = 0.49282 m/s, the bench row's case):

* where its time went (M = 50, 4 states, 12 x 11 x 4 nodes a state, 2,115 node flights with the re-flown ones):
  28.8e6 flight steps, the e1 rows from 1e-11 to 3e-6 J 0.9, 1.5, 1.4, 1.0, 1.3, 1.1, 1.5, 2.0, 2.8, 3.8, 5.0 and
  6.4e6 steps; the launches of the turbulent DES's window per e1 cell 8.7, 13.9, 18.0, 19.5, 17.8, 13.0, 6.9, 2.0,
  0.13 % and none above 3.03e-7 J (its largest 3.06e-7 J; the deterministic DES's 2.44e-7 J);
* the e1 axis cut above 3x the deterministic DES's largest launch
  (:func:`trajdb.studies.turbulent_family.cut_e1_top`: 11 nodes, the 3e-6 J row gone, -22 % of the steps): the same
  run to the bit (Q and N of the DES unchanged: no launch reached the cut node), no launch given no impact;
* M = 50 -> 30 -> 20 (:data:`~trajdb.studies.turbulent_family.ITERATION_REALISATIONS`): Q and N within 3.5 % at
  three u* at M = 50, 30, 25 and 20 (the table there);
* the nodes' first flights in one compiled call (:func:`trajdb.stochastic_family._first_flights`; ~1 ms of Python a
  node before, as much as a node's 30 flights): the same tables to the bit, the family's flights 5.2-5.6 -> 3.7
  CPU-s (4 states, in one process, interleaved).

Then, at M = 30 (load 2-3), the turbulent step's family 4.5 CPU-s (flights 3.0, their Python 0.5, the center 0.7),
the turbulent DES 1.4, the deterministic stages 3.6 (the first family 1.25 of it: loading the kernels), of 9.8
CPU-s in all.  The bench row (``trajdb des`` vs ``trajdb saltation`` in fresh processes, seeds 0 and 1,
interleaved, nice 10, medians; at most one launch of ~410,000 a run given no impact: in the transient, above the
cut axis), wall / CPU ratios to Algorithm 1:

* run 1 (load 4-5.6): before 2.03 / 1.28, cut 1.17 / 1.02, cut and M = 30 0.97 / 0.92, and the flights in one
  call 0.77 / 0.78 (Q 0.03616 vs 0.03562 kg/m/s, N 4072 vs 4100);
* run 2 (load 2-3): the flights in one call, M = 30: 0.87 / 0.84 (16.4 vs 18.8 s wall, 10.95 vs 13.11 CPU-s);
* run 3 (load 3.9-4.9): before 1.03 / 1.20, M = 30 0.79 / 0.80, M = 20 0.70 / 0.70 (19.3 vs 27.5 s wall, 12.2 vs
  17.6 CPU-s; Q 0.03619 vs 0.03562, N 4077 vs 4100);
* the row itself (``python -m benchmarks.bench_saltation end_to_end_turbulent``, M = 20): 0.84 wall (19.41 vs
  23.13 s), CPU 0.84 (12.37 vs 14.70 s) at load 3.9-4.5; again at load 3.2-3.5 0.79 wall (13.60 vs 17.30 s), CPU
  0.76 (8.83 vs 11.58 s), Q 1.016 and N 0.995 of Algorithm 1's; the code before, its own row a minute after (load
  2.9-3.1): 1.02 wall (16.58 vs 16.24 s), CPU 1.20 (14.82 vs 12.31 s).
"""

from __future__ import annotations

import json
import time

__all__ = ["compare_preset_turbulent"]


def _family_e1_top(folder) -> float | None:
    """The largest e1 node [J] of the stochastic family in ``folder`` (None for a wind family)."""
    from trajdb.stochastic_family import StochasticFamilyLookup, is_stochastic_family

    if not is_stochastic_family(folder):
        return None
    return float(StochasticFamilyLookup(folder).ranges()["e1"][1])


def compare_preset_turbulent(config, ustars, family_root, *, seeds: int = 2, seed: int = 0, overrides=None,
                             progress=print, **iteration) -> list[dict]:
    """One row per u* (module docstring); ``iteration``: keyword arguments of
    :func:`~trajdb.studies.family_shape.self_consistent_family` (e.g. ``turbulent_steps``)."""
    from pathlib import Path

    from trajdb.setup import load_saltation_config
    from trajdb.studies.des_preset import des_from_preset
    from trajdb.studies.flux import path_ratios, ustar_sweep

    cfg = load_saltation_config(config, overrides)
    if not (cfg.turbulence.active and cfg.flow.feedback == "kok2009"):
        raise ValueError(f"{cfg.name}: needs flow.feedback = 'kok2009' and turbulence.model = 'langevin'")
    rows = []
    for u in ustars:
        u = float(u)
        over = {**dict(overrides or {}), "flow.ustar": u}
        t, c = time.perf_counter(), time.process_time()
        ds = des_from_preset(config, overrides=over, seeds=seeds, root_seed=seed,
                             family_cache=Path(family_root) / f"ustar{u:g}", progress=False, **iteration)
        wall_des, cpu_des = time.perf_counter() - t, time.process_time() - c
        t, c = time.perf_counter(), time.process_time()
        sweeps = [ustar_sweep(config, [u], seed=seed + k, overrides=overrides, progress=False) for k in range(seeds)]
        wall_alg1, cpu_alg1 = time.perf_counter() - t, time.process_time() - c
        per = (lambda k: [float(v) for v in ds[f"{k}_per_seed"].values]) if seeds > 1 else (
            lambda k: [float(ds.attrs[k])])
        hist = json.loads(ds.attrs["shape_history"])
        row = {"ustar": u, "seeds": seeds, "wall_des_path_s": wall_des,
               "wall_family_s": float(ds.attrs["wall_family_s"]),
               "wall_alg1_s": wall_alg1, "Q_des": per("Q"), "N_des": per("mean_N"),
               "Q_alg1": [float(s.Q.values[0]) for s in sweeps],
               "N_alg1": [float(s.n_airborne.values[0]) for s in sweeps],
               "ustar_surface_des": per("ustar_surface"),
               "ustar_surface_alg1": [float(s.ustar_surface.values[0]) for s in sweeps],
               "shape_converged": int(ds.attrs["shape_converged"]),
               "stages": [h["stage"] for h in hist], "shape_changes": [round(h["shape_change"], 4) for h in hist],
               "walls_family": [round(h["wall_family"], 2) for h in hist],
               "walls_des": [round(h["wall_des"], 2) for h in hist],
               "walls_flights": [round(h["wall_flights"], 2) for h in hist],
               "cpus": [[round(h[k], 2) for k in ("cpu_family", "cpu_des", "cpu_flights")] for h in hist],
               "e1_launch_max": [h.get("e1_launch_max") for h in hist],
               "n_without_impact": int(ds.attrs["n_without_impact"]), "n_impacts": int(ds.attrs["n_impacts"]),
               "e1_axis_top": _family_e1_top(ds.attrs["family_folder"]),
               "cpu_des_path_s": cpu_des, "cpu_alg1_s": cpu_alg1, "cost_ratio": wall_des / wall_alg1,
               "cpu_ratio": cpu_des / cpu_alg1}
        rows.append(path_ratios(row))
        if progress:
            progress(f"u* = {u:g}: Q ratio {row['Q_ratio']:.3f} +- {row['Q_ratio_se']:.3f}, N ratio "
                     f"{row['N_ratio']:.3f} +- {row['N_ratio_se']:.3f}; fast path {wall_des:.1f} s (families "
                     f"{row['wall_family_s']:.1f} s), Algorithm 1 {wall_alg1:.1f} s: {row['cost_ratio']:.2f} (CPU "
                     f"{cpu_des:.1f} s vs {cpu_alg1:.1f} s: {row['cpu_ratio']:.2f})")
    return rows


if __name__ == "__main__":  # pragma: no cover - a study run by hand
    import sys
    import tempfile

    out, n_seeds, side = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
    box = {"box.lx": 0.05 * side, "box.ly": 0.05 * side}  # both paths on the same bed (Q is per width)
    with tempfile.TemporaryDirectory() as root:
        for u in sys.argv[4:]:
            for r in compare_preset_turbulent("pipelines/calibrated/creyssels242.toml", [float(u)], root,
                                              seeds=n_seeds, overrides=box):
                with open(out, "a") as f:
                    f.write(json.dumps(r) + "\n")
