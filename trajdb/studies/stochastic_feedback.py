"""The DES with wind feedback and turbulence against Algorithm 1 with both (issue: the fast path keeps up).

For each u* of an Algorithm 1 preset with ``flow.feedback = "kok2009"`` and ``[turbulence] model =
"langevin"`` (e.g. pipelines/calibrated/creyssels242.toml):

1. Algorithm 1 runs with feedback and turbulence over ``seeds`` seeds (:func:`trajdb.studies.flux.ustar_sweep`,
   seed k), their mean steady tau_p(z) gives the family's stress shape
   (:func:`trajdb.studies.lookup_feedback.family_from_saltation`, as the deterministic validation path does);
2. the stochastic wind family of that shape (:func:`trajdb.stochastic_family.stochastic_family_lookup`, the
   preset's own turbulence settings, states every :func:`~trajdb.studies.family_shape.state_step_for`) is
   built (timed, written once, reused from ``family_root``);
3. the DES with feedback (:mod:`trajdb.simulate.des_feedback`, its Python slab loop: the compiled one takes
   deterministic families only) runs on it with the same turbulence (:func:`trajdb.studies.turbulent_family.turbulent_des_setup`), run k from
   ``SeedSequence(seed).spawn(seeds)[k]``;

and :func:`compare_turbulent` tabulates Q and mean N of both paths (mean +- standard error over seeds), their
ratios with the standard error of the ratio, and the wall times (the family build included).
``python -m trajdb.studies.stochastic_feedback PREFIX SEEDS M SIDE u* ...`` runs it (SIDE: the bed's sides as a
fraction of the preset's, both paths).

Measured (pipelines/calibrated/creyssels242.toml, turbulence on, the six Creyssels u*, 2 seeds a side, M = 50,
both paths on half the preset's bed sides (0.025 m; Q per width), shape from Algorithm 1; a 2-core machine shared
at a load of 11-17, nice 10, so walls compare only within a row (one process ran a row's Algorithm 1 runs, then
the family, then the DES runs)):

======== ============== ============== ================= =========== ========= ===========
u* [m/s] Q DES / Alg 1  N DES / Alg 1  Q [kg/m/s] DES/A1 family [s]  DES [s]   Alg 1 [s]
======== ============== ============== ================= =========== ========= ===========
0.24151  0.923 +- 0.015 0.941 +- 0.015 0.0028 / 0.0030   82.0        16.2      24.9
0.32694  0.974 +- 0.014 0.965 +- 0.002 0.0101 / 0.0104   42.5        11.3      13.9
0.41234  0.993 +- 0.015 0.995 +- 0.008 0.0213 / 0.0215   140.0       40.7      64.3
0.49282  1.022 +- 0.007 1.000 +- 0.002 0.0367 / 0.0359   124.6       41.1      53.7
0.57483  1.010 +- 0.010 0.996 +- 0.002 0.0560 / 0.0555   146.0       42.4      58.8
0.68982  1.013 +- 0.007 0.998 +- 0.001 0.0943 / 0.0931   155.8       55.2      112.5
======== ============== ============== ================= =========== ========= ===========

(ratio +- its standard error over the seeds; walls: the family build, medians of the runs.)  Q and mean N within
10 % at all six.  Before the families covered grazing launches (theta1 to 85 degree, flatter ones flown at 85; 16 %
of the launches are flatter at 0.41 m/s) the same runs gave Q ratios 1.168, 1.149, 1.109 at 0.24, 0.41, 0.69 m/s.
The DES's Python slab loop is only 1.2-2.0x faster than Algorithm 1 with turbulence, and the family costs 1.4-3.3
Algorithm 1 runs: with turbulence the fast path does not yet pay for one new case.

At the flux map's held-out cells (:func:`compare_turbulent_held_out`: pipelines/feedback/quartz242.toml moved to
each d of :data:`~trajdb.studies.flux_map.DEFAULT_D` by :func:`~trajdb.studies.flux.preset_for_diameter`, with
``turbulence.model = "langevin"`` (default factors), u* in :data:`~trajdb.studies.flux_map.CHECK_USTAR`, both paths
on the map's check box (0.05 m x box.ly, box.ly x :func:`~trajdb.studies.flux_map.check_box_factor`), 2 seeds a
side, M = 50, seed 0, the families' axes of then (e1 from 1e-11 to 3e-6 J whatever the grain); two processes at once
(five cells each, coarsest first), nice 10, on this 2-core machine at a load of 4-6):

====== ======== ============== ============== ================= =========== ========== ======= =========
d [um] u* [m/s] Q DES / Alg 1  N DES / Alg 1  Q [kg/m/s] DES/A1 box.ly [m]  family [s] DES [s] Alg 1 [s]
====== ======== ============== ============== ================= =========== ========== ======= =========
150    0.5      1.029 +- 0.005 0.999 +- 0.001 0.0513 / 0.0498   0.0039      35.3       7.1     9.0
150    0.7      1.023 +- 0.007 1.003 +- 0.003 0.1201 / 0.1174   0.0039      48.5       8.3     12.1
200    0.5      1.013 +- 0.004 0.995 +- 0.003 0.0565 / 0.0558   0.0093      31.9       4.6     15.9
200    0.7      1.030 +- 0.001 1.006 +- 0.004 0.1351 / 0.1312   0.0093      41.6       5.8     21.3
250    0.5      0.995 +- 0.016 1.003 +- 0.002 0.0589 / 0.0591   0.0182      37.9       8.0     14.8
250    0.7      1.003 +- 0.010 0.992 +- 0.005 0.1439 / 0.1435   0.0182      53.3       11.2    22.6
350    0.5      1.020 +- 0.008 0.964 +- 0.009 0.0615 / 0.0603   0.05        38.5       7.2     11.7
350    0.7      1.056 +- 0.007 0.979 +- 0.003 0.1655 / 0.1567   0.05        50.4       10.6    18.2
500    0.5      0.899 +- 0.022 0.931 +- 0.017 0.0433 / 0.0482   0.05        99.4       11.1    34.3
500    0.7      0.838 +- 0.010 0.890 +- 0.004 0.1352 / 0.1614   0.05        95.3       11.6    36.9
====== ======== ============== ============== ================= =========== ========== ======= =========

(mean N: 236-2286 grains in every run.)  Q and mean N within 10 % at 8 of the 10 cells; missed at 500 um (Q
0.899 and 0.838, N 0.931 and 0.890; the DES's u*_s 0.36 against 0.33 at 0.7 m/s: too few grains).  Why (measured,
the DES of the first seed at 500 um, u* = 0.7 m/s, rerun on its family with a counter; the same Q): 1393 of its
39704 lookups (3.5 %) came back without an impact and their grains were dropped (:mod:`trajdb.simulate.des_feedback`
flies only status 0): 569 with e1 above the axes' 3e-6 J (5.9 m/s at 500 um; the highest launch 1.1e-5 J), 824 in
a cell with a node of which a realisation did not land; at 350 um, 0.7 m/s 2412 of 144690 (1.7 %; 39 above the
axes).  Algorithm 1 at 500 um flew 13-21 % of Q_total above sampling.z_max = 0.3 m (Q_total counts every grain;
"the box does not fit" warnings, also 10 % at 350 um, 0.7 m/s).
The walls of the two 500 um cells (each process's first) include the numba compilation (Algorithm 1's first seed
58 and 61 s, its second 10 and 12 s).  Then all ten again on families whose e1 axes reach 3e-5 J (14 and 27
log-spaced values from 1e-11 J, the same spacing; ``axes``/``center_axes`` of :func:`compare_turbulent_held_out`),
the same Algorithm 1 runs (their Q the same to the bit), two processes, load 3-5:

====== ======== ============== ============== ================= ========== ======= =========
d [um] u* [m/s] Q DES / Alg 1  N DES / Alg 1  Q [kg/m/s] DES/A1 family [s] DES [s] Alg 1 [s]
====== ======== ============== ============== ================= ========== ======= =========
150    0.5      1.014 +- 0.007 0.993 +- 0.002 0.0505 / 0.0498   70.0       6.0     9.5
150    0.7      1.036 +- 0.008 1.018 +- 0.005 0.1217 / 0.1174   87.7       5.6     15.0
200    0.5      0.991 +- 0.015 0.991 +- 0.007 0.0553 / 0.0558   38.8       5.2     8.0
200    0.7      1.023 +- 0.006 1.000 +- 0.003 0.1343 / 0.1312   53.8       7.3     11.9
250    0.5      0.999 +- 0.015 1.007 +- 0.002 0.0591 / 0.0591   41.8       5.4     7.6
250    0.7      1.006 +- 0.008 1.003 +- 0.005 0.1444 / 0.1435   54.2       8.1     14.9
350    0.5      1.015 +- 0.009 0.954 +- 0.011 0.0612 / 0.0603   42.7       5.7     11.7
350    0.7      1.052 +- 0.013 0.982 +- 0.011 0.1649 / 0.1567   59.4       7.5     16.7
500    0.5      1.018 +- 0.030 0.974 +- 0.013 0.0491 / 0.0482   28.7       2.0     3.5
500    0.7      1.060 +- 0.024 1.005 +- 0.001 0.1710 / 0.1614   35.9       1.5     4.9
====== ======== ============== ============== ================= ========== ======= =========

Q and mean N within 10 % at all ten (Q ratios 0.991-1.060, median 1.0165).  The 500 um DES of the first seed at 0.7
m/s, counted as above: 788 of 39007 lookups (2.0 %) dropped, none above the axes.  Axes to 3e-6 J are too short
for coarse sand with turbulence.  The DES is 1.4-3.3x faster than Algorithm 1 here (medians of two), and the family
costs 3.6-8.2 Algorithm 1 runs.

The families' default axes now follow the grain (:func:`~trajdb.studies.turbulent_family.turbulent_family_axes`:
the 242 um axis's launch speeds, 3.2 cm/s to 17.5 m/s, the top times max(1, u*_ft(d) / u*_ft(242 um)); at 500 um
8.8e-11 to 4.8e-5 J, 13 values, 23.5 m/s).  The held-out cells again with these defaults (no axes passed in), the
same Algorithm 1 runs (their Q the same to the bit), 2 seeds a side, M = 50, two processes, nice 10, load 2-5
(150 and 350 um: 6-9) (walls: medians of two; each process's first Algorithm 1 run includes the numba compilation):

====== ======== ============== ============== ================= ========== ======= ========= =========
d [um] u* [m/s] Q DES / Alg 1  N DES / Alg 1  Q [kg/m/s] DES/A1 family [s] DES [s] Alg 1 [s] no impact
====== ======== ============== ============== ================= ========== ======= ========= =========
150    0.7      1.027 +- 0.013 1.007 +- 0.005 0.1206 / 0.1174   91.2       18.3    19.1      0.07 %
250    0.5      1.000 +- 0.017 1.001 +- 0.009 0.0591 / 0.0591   21.7       4.1     10.4      0.008 %
350    0.7      1.025 +- 0.005 0.991 +- 0.004 0.1607 / 0.1567   105.9      14.9    15.6      0.38 %
500    0.5      1.051 +- 0.026 0.961 +- 0.015 0.0507 / 0.0482   136.8      6.5     26.8      2.5 %
500    0.7      1.060 +- 0.017 1.002 +- 0.005 0.1710 / 0.1614   132.2      6.2     29.9      2.5 %
====== ======== ============== ============== ================= ========== ======= ========= =========

Q and mean N within 10 % at all five, both 500 um cells included (with axes to 3e-6 J: Q 0.899 and 0.838); no launch
came above the axes (the highest: 1.2e-5 J = 11.9 m/s at 500 um, 0.7 m/s; 4.4e-7 J = 13.7 m/s at 150 um, 0.7 m/s,
where the top is now 17.5 m/s instead of 36 m/s).  "no impact": the DES's lookups given no impact
(``no_impact_fraction``; at 250 and 500 um counted on a rerun of the same DES runs, their Q the same to the bit).
These DES runs were the Python slab loop's; the compiled engine (``des_feedback_engine = "compiled"``) on the same
families gave the same Q and mean N at the 250 and 500 um cells (to rounding: 1 ulp in one run) and the same grains
given no impact, its runs 0.2-0.7 s (load 11).
Every grain given no impact is in a cell of a node none or few of whose realisations landed (status 1), at 250-500
um all at theta1 = 89.5 degree (at 150 um 31 of 36 such nodes, the others at 77.5 and 88 degree); at 500 um, 0.7
m/s 64 of the family's 4576 nodes, e1 = 6.5e-8 and 2.0e-7 J, every state (re-flown: status 4, 7-9 steps):
such a grazing node flies with :data:`trajdb.stochastic_family.FINE_RULE`, whose energies are a 242 um grain's, and
a heavier grain's hop at the same energy is shorter (1.5 ms at 6.5e-8 J: 7.1 steps of that rule's 2.2e-4 s, fewer
than the 10 a Newmark flight needs; 350 um: 10.0 and 10.4 steps, so a turbulent realisation that lands early falls
below 10).  With the node's step cut to its drag-free flight time / :data:`~trajdb.stochastic_family.MIN_NODE_STEPS`
where ``FINE_RULE`` gives it fewer than that many steps (a change to :func:`trajdb.stochastic_family.node_settings`
measured in a copy of this version, not in it), the same cells and Algorithm 1 runs, load 4-9:

====== ======== ============== ============== ================= ========== ======= ========= =========
d [um] u* [m/s] Q DES / Alg 1  N DES / Alg 1  Q [kg/m/s] DES/A1 family [s] DES [s] Alg 1 [s] no impact
====== ======== ============== ============== ================= ========== ======= ========= =========
150    0.7      1.036 +- 0.009 1.015 +- 0.003 0.1216 / 0.1174   108.4      25.4    54.3      0.05 %
250    0.5      0.986 +- 0.014 0.996 +- 0.004 0.0583 / 0.0591   21.4       3.9     5.9       0
350    0.7      1.028 +- 0.007 0.999 +- 0.008 0.1611 / 0.1567   134.6      16.9    51.9      0
500    0.5      1.035 +- 0.024 0.959 +- 0.010 0.0499 / 0.0482   131.8      7.1     48.9      0
500    0.7      1.031 +- 0.014 0.991 +- 0.006 0.1664 / 0.1614   124.9      8.8     51.4      0
====== ======== ============== ============== ================= ========== ======= ========= =========

(the copy compiled afresh: its walls include the numba compilation of every path.)  No grain given no impact at 250,
350 and 500 um (0 of 31,233 to 286,947 lookups a cell, two seeds); the family's integration steps +0.07 %.  At 150
um, 0.7 m/s 220 of 481,000 (0.05 %) are left: nodes that fly the settings' own rule (22-37 steps of their drag-free
flight) some of whose realisations the turbulence brings down in 6-9 steps (status 4), 18 of the family's 4224
nodes.  A more general remedy, measured in another copy (instead of the one above): a node some of whose
realisations did not land flies again from its own seed with every step of its rule halved, up to 3 times
(the per-state loop of :mod:`trajdb.stochastic_family`): at 150 um, 0.7 m/s Q 1.033 +- 0.009, N 1.014 +- 0.004; at 500
um, 0.7 m/s Q 1.040 +- 0.010, N 1.011 +- 0.009; every node landed (0 of 4224 and 4576), no grain given no impact
(0 of 481,144 and 75,673 lookups), integration steps +0.13 % and +0.05 % (load 10-13, families 190 and 255 s).
At 242 um (the first table's setup, u* = 0.41234 m/s, whose axes and numbers this version keeps to the bit: rerun,
Q 0.993 +- 0.015, N 0.995 +- 0.008, 0.02 % given no impact) the same remedy gave Q 1.002 +- 0.011, N 0.997 +-
0.004, none given no impact.

That remedy is in :mod:`trajdb.stochastic_family` now (:data:`~trajdb.stochastic_family.REFINE_TRIES`).  All ten
cells on this version (the families' default axes, the remedy, the compiled slab loop), 2 seeds a side, M = 50,
one process, nice 10, beside the flux map's benchmark and ``make bench`` (load 3-9; the walls are noisy: medians
of two; the 200 um families were built at the highest load):

====== ======== ============== ============== ========== ======= ========= =========
d [um] u* [m/s] Q DES / Alg 1  N DES / Alg 1  family [s] DES [s] Alg 1 [s] no impact
====== ======== ============== ============== ========== ======= ========= =========
150    0.5      1.006 +- 0.002 0.985 +- 0.003 49.7       3.6     35.7      0
150    0.7      1.033 +- 0.009 1.014 +- 0.004 18.6       0.5     6.2       0
200    0.5      0.996 +- 0.007 0.989 +- 0.005 264.3      6.4     103.1     0
200    0.7      1.026 +- 0.007 1.007 +- 0.004 185.6      0.3     97.0      0
250    0.5      0.987 +- 0.014 0.997 +- 0.006 13.2       0.1     3.1       0
250    0.7      1.011 +- 0.010 1.008 +- 0.006 16.3       0.4     4.6       0
350    0.5      0.977 +- 0.017 0.984 +- 0.009 14.7       0.1     2.6       0
350    0.7      1.027 +- 0.005 0.999 +- 0.003 25.2       0.2     5.9       0
500    0.5      1.068 +- 0.046 0.967 +- 0.011 24.0       0.0     2.8       0
500    0.7      1.040 +- 0.010 1.011 +- 0.009 28.2       0.1     3.4       0
====== ======== ============== ============== ========== ======= ========= =========

Q and mean N within 10 % at all ten (Q 0.977-1.068, N 0.967-1.014), no grain given no impact anywhere.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

__all__ = ["turbulent_family", "compare_turbulent", "compare_turbulent_held_out", "held_out_cells"]

def turbulent_family(cfg, ustar: float, level, tau_p, root, *, realisations: int, workers: int = 1,
                     axes=None, center_axes=None):
    """(lookup, reused, build seconds) of the stochastic family of Algorithm 1's tau_p(z) at its ``level`` (over
    ``axes`` / ``center_axes``; default: :func:`~trajdb.studies.turbulent_family.turbulent_family_axes` of the
    preset's grain)."""
    from trajdb.stochastic_family import stochastic_family_folder, stochastic_family_lookup
    from trajdb.studies.family_shape import state_step_for
    from trajdb.studies.lookup_feedback import family_from_saltation, family_states
    from trajdb.studies.turbulent_family import stochastic_settings_for, turbulent_family_axes

    lo, hi = cfg.bed.bounds()
    fam = family_from_saltation(level, tau_p, d=0.5 * (lo + hi), ustar=float(ustar), z0=cfg.flow.z0,
                                physics=cfg.physics, states=family_states(float(ustar), state_step_for(ustar)),
                                source=f"Algorithm 1 {cfg.name} (turbulence on) at u* = {float(ustar):g} m/s")
    default_axes, default_center = turbulent_family_axes(fam.d, fam.physics)
    axes, center_axes = axes or default_axes, center_axes or default_center
    settings = stochastic_settings_for(cfg, realisations)
    folder = stochastic_family_folder(root, fam, settings, axes, center_axes)
    t = time.perf_counter()
    lookup, reused = stochastic_family_lookup(fam, folder, settings, **axes, center_axes=center_axes,
                                              workers=workers)
    return lookup, reused, time.perf_counter() - t


def compare_turbulent(config, ustars, family_root, *, seeds: int = 3, seed: int = 0, realisations: int = 100,
                      overrides=None, workers: int = 1, axes=None, center_axes=None, progress=print) -> list[dict]:
    """One row per u* (module docstring): Q and mean N of both paths over ``seeds`` seeds, ratios +- SE, walls
    (``axes``, ``center_axes``: the family's, :func:`turbulent_family`)."""
    from trajdb.setup import load_saltation_config
    from trajdb.simulate.des_feedback import simulate_des_feedback
    from trajdb.studies.flux import path_ratios, ustar_sweep
    from trajdb.studies.turbulent_family import turbulent_des_setup

    cfg = load_saltation_config(config, overrides)
    if not (cfg.turbulence.active and cfg.flow.feedback == "kok2009"):
        raise ValueError(f"{cfg.name}: needs flow.feedback = 'kok2009' and turbulence.model = 'langevin'")
    rows = []
    seqs = np.random.SeedSequence(seed).spawn(seeds)
    for u in ustars:
        u = float(u)
        sweeps = [ustar_sweep(config, [u], seed=seed + k, overrides=overrides, progress=False) for k in range(seeds)]
        tau = np.mean([s.tau_p.values[0] for s in sweeps], axis=0)
        lookup, reused, t_family = turbulent_family(cfg, u, sweeps[0].level.values, tau, family_root,
                                                    realisations=realisations, workers=workers, axes=axes,
                                                    center_axes=center_axes)
        setup = turbulent_des_setup(config, ustar=u, family_folder=lookup.path, overrides=overrides)
        runs = [simulate_des_feedback(setup, lookup, np.random.default_rng(s)) for s in seqs]
        row = {"ustar": u, "seeds": seeds, "realisations": realisations, "family_reused": int(reused),
               "wall_family_s": t_family, "wall_des_s": [float(r.attrs["wall_time_s"]) for r in runs],
               "wall_alg1_s": [float(s.wall_time.values[0]) for s in sweeps],
               "Q_des": [float(r.attrs["Q"]) for r in runs], "N_des": [float(r.attrs["mean_N"]) for r in runs],
               "Q_alg1": [float(s.Q.values[0]) for s in sweeps], "N_alg1": [float(s.n_airborne.values[0]) for s in sweeps],
               "ustar_surface_des": [float(r.attrs["ustar_surface"]) for r in runs],
               "ustar_surface_alg1": [float(s.ustar_surface.values[0]) for s in sweeps],
               "steady_des": [int(r.attrs["steady_state"]) for r in runs],
               "steady_alg1": [int(s.steady_state.values[0]) for s in sweeps],
               "engine": runs[0].attrs["des_feedback_engine"],
               **{k: [int(r.attrs[k]) for r in runs] for k in ("n_impacts", "n_without_impact",
                                                                "n_settled_below_energy_range")}}
        # grains the family gave no impact, of the DES's lookups (each an impact or none; those in flight at the end
        # left out)
        row["no_impact_fraction"] = sum(row["n_without_impact"]) / max(1, sum(row["n_impacts"]) +
                                                                      sum(row["n_without_impact"]))
        rows.append(path_ratios(row))
        if progress:
            progress(f"u* = {u:g}: Q ratio {row['Q_ratio']:.3f} +- {row['Q_ratio_se']:.3f}, N ratio "
                     f"{row['N_ratio']:.3f} +- {row['N_ratio_se']:.3f}; family {t_family:.1f} s, DES "
                     f"{np.median(row['wall_des_s']):.1f} s, Algorithm 1 {np.median(row['wall_alg1_s']):.1f} s "
                     f"(medians); "
                     f"no impact {row['no_impact_fraction']:.2%} of the DES's lookups")
    return rows


def held_out_cells(diameters=None, ustars=None) -> list[tuple[float, float]]:
    """The flux map's held-out cells (d [m], u* [m/s]): :data:`~trajdb.studies.flux_map.DEFAULT_D` x
    :data:`~trajdb.studies.flux_map.CHECK_USTAR` unless given."""
    from trajdb.studies.flux_map import CHECK_USTAR, DEFAULT_D

    return [(float(d), float(u)) for d in (DEFAULT_D if diameters is None else diameters)
            for u in (CHECK_USTAR if ustars is None else ustars)]


def compare_turbulent_held_out(family_root, cells=None, *, config="feedback/quartz242", seeds: int = 2,
                               realisations: int = 50, check_box_d="map", seed: int = 0, workers: int = 1,
                               axes=None, center_axes=None, on_row=None, progress=print) -> list[dict]:
    """:func:`compare_turbulent` at the flux map's held-out cells (:func:`held_out_cells`), the map's preset moved
    to each d as the map moves it (:func:`trajdb.studies.flux.preset_for_diameter`) with ``turbulence.model =
    "langevin"``, both paths on the map's check box (box.ly x :func:`~trajdb.studies.flux_map.check_box_factor`,
    ``check_box_d = "map"``: the map's :data:`~trajdb.studies.flux_map.CHECK_BOX_D`; None: the preset's box).
    Every cell's setup is checked before work; ``on_row(row)`` is called as each cell finishes."""
    from trajdb.setup import load_saltation_config
    from trajdb.studies.flux import preset_for_diameter
    from trajdb.studies.flux_map import CHECK_BOX_D, check_box_factor

    box_d = CHECK_BOX_D if check_box_d == "map" else check_box_d
    cells = held_out_cells() if cells is None else [(float(d), float(u)) for d, u in cells]
    over = {}
    for d, _ in cells:  # checked before work
        o = {**preset_for_diameter(config, d), "turbulence.model": "langevin"}
        ly = load_saltation_config(config, o).box.ly
        if check_box_factor(d, box_d) != 1.0:
            o["box.ly"] = check_box_factor(d, box_d) * ly
        load_saltation_config(config, o)
        over[d] = o
    rows = []
    for d, u in cells:
        row = compare_turbulent(config, [u], family_root, seeds=seeds, seed=seed, realisations=realisations,
                                overrides=over[d], workers=workers, axes=axes, center_axes=center_axes,
                                progress=progress)[0]
        row.update(d=d, box_ly=float(load_saltation_config(config, over[d]).box.ly), config=str(config))
        rows.append(row)
        if on_row:
            on_row(row)
    return rows


if __name__ == "__main__":  # pragma: no cover - the validation runs
    # Creyssels: OUT_PREFIX SEEDS M BOX_SIDE_FACTOR u* ...;  the flux map's held-out cells: held-out OUT_PREFIX
    # SEEDS M d:u* ... (none: all ten)
    import sys

    if sys.argv[1] == "held-out":
        prefix, n_seeds, m = sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
        chosen = [tuple(float(x) for x in c.split(":")) for c in sys.argv[5:]] or None

        def write(row):
            Path(f"{prefix}_d{row['d'] * 1e6:.0f}_u{row['ustar']:.3f}.json").write_text(json.dumps(row, indent=1))

        compare_turbulent_held_out(prefix + "_families", chosen, seeds=n_seeds, realisations=m, on_row=write,
                                   progress=lambda s: print(s, flush=True))
        sys.exit(0)
    prefix, n_seeds, m, side = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
    box = {"box.lx": 0.05 * side, "box.ly": 0.05 * side}  # both paths on the same bed (Q is per width)
    for u in (float(x) for x in sys.argv[5:]):
        res = compare_turbulent("pipelines/calibrated/creyssels242.toml", [u], prefix + "_families", seeds=n_seeds,
                                realisations=m, overrides=box, progress=lambda s: print(s, flush=True))
        Path(f"{prefix}_u{u:.5f}.json").write_text(json.dumps(res[0], indent=1))
