"""Q over (u*, d) on the discrete-event path with wind feedback.

A map of the steady saltation flux over shear velocity and grain size, run
where it is cheap: Algorithm 3 with feedback on a wind family per cell
(:mod:`trajdb.family`, :mod:`trajdb.simulate.des_feedback`), with Algorithm 1
run only at a few cells per grain size.  Per grain size d (the preset moved
there by :func:`trajdb.studies.flux.preset_for_diameter`, nothing refitted):

1. **Algorithm 1 at the reference u*** (:data:`REFERENCE_USTAR`): its steady
   grain-borne stress tau_p(z) / tau_p(0) is the *shape* of the wind family;
   at other u* the shape is interpolated linearly in u* between the
   references (held at the nearest one outside them).  Measured for 242 um
   sand: the shape at 0.5 m/s used at 0.3 and 0.7 m/s changes the DES's Q by
   -2 % and +5 % against each u*'s own shape, so one shape per d would do
   roughly; interpolating between three does better.
2. **Algorithm 1 at the held-out u*** (:data:`CHECK_USTAR`): not used for
   any shape; the DES's Q there against Algorithm 1's is the map's
   validation (and the reference cells give the same check with their own
   shape).
3. **Every cell** (d, u*): one task builds the cell's wind family (states
   u*_s = 0, 0.1, ... m/s and u*; the (e1, theta1, phi1) axes of
   :data:`MAP_AXES`, integrated to :data:`MAP_RTOL`) and runs the DES with feedback on it.  Families are
   kept in ``family_root`` under a name with a hash of everything they are
   built from, so a rerun (or a later map sharing cells) reuses them and a
   changed shape never reuses a stale one.  The Algorithm 1 summaries are
   kept there too (``alg1/``, named by a hash of the whole setup and seed).

With ``shape = "des"`` no Algorithm 1 run shapes a family: each cell's shape is iterated to
self-consistency on its own DES (:mod:`trajdb.studies.family_shape`), one task per d along u* from the
highest down, each cell starting from the shape of the cell above; Algorithm 1 runs only at
:data:`CHECK_USTAR`, every one of them held out.  Measured (250 um, the 13 u* of the map, serial, this
2-core machine under a load of 11-15, one run after the other): 498 s against 615 s with the Algorithm 1
shapes (Algorithm 1 phase 89 s against 352 s, cells 408 s against 263 s); held-out Q ratios 1.024 and
1.029 (Algorithm 1 shapes: 1.024, 1.037); the two maps' Q within 3 % at every u* above the threshold.
The held-out Algorithm 1 runs and the chains are one pool of tasks (the chains first: the longest).  Measured
since (the DES compiled inside the iteration, families of :data:`MAP_AXES` at :data:`FAMILY_RTOL` 1e-6,
:func:`trajdb.studies.family_shape.next_shape`'s damping; all 65 cells from scratch, a 2-worker
LocalCluster on this 2-core machine shared with other jobs, load 2-5): 171.5 s (253 CPU-s; the code before,
right after on the same machine: 397.3 s, 551 CPU-s), the Algorithm 1
runs ~40 % of the workers' time; held-out Q ratios 0.998-1.055, median 1.04.
Then the families built in memory and written once, as one file each (:func:`trajdb.family.family_lookup`:
no parts folder, lock, per-state files or read-back; the map's Q and every held-out ratio the same to the bit).
Measured with ``benchmarks/bench_flux_map.py`` (all 65 cells from scratch, empty family cache, a 2-worker
LocalCluster on this 2-core machine shared with other jobs), one pair run one after the other under a load of
2-5: before 243.7 s (327.2 CPU-s in the workers), after 195.9 s (288.2 CPU-s), 0.80x; the chains' family
time (builds and hop flights, summed over cells) 261 s before, 170 s after; the DES runs 33-36 s; the ten
held-out Algorithm 1 runs 157-175 s summed (150 um at u* = 0.7 m/s alone 49-77 s), now ~41 % of the workers'
time.  Under a load of 8-11: before 608.9 s (its workers also compiled the numba kernels) and 770.5 s, after
581.8 s.  The 60 s target is missed: the held-out Algorithm 1 runs alone take ~80 s of each of the two workers
at this load.  A chain cell starting from the shape extrapolated linearly in u* through the two cells above,
instead of the shape of the cell above, was tried and dropped: 116 shape iterations instead of 102.  Held-out Q
ratios 0.9425-1.0459, median 1.027 (10 cells; the same to the bit in both codes; the presets moved since the
0.998-1.055 above).
Then the profile (each task's timeline and CPU-s, ``task_timeline``; ``benchmarks/bench_flux_map.py`` sums it). The
code before, all 65 cells from scratch (2-worker LocalCluster, this 2-core machine shared with ~7 other jobs and,
part of the time, this change's tests; load 10-13, warm numba cache): 1050.1 s, 410.0 CPU-s in the workers; the
held-out Algorithm 1 runs 750 s of the runs' own wall time summed against 1297 s for the chains, the one of 150 um
at u* = 0.7 m/s alone 171.5 s, and the airborne count going as ~1/d^3 (mean N 13744-27854 at 150 um, 239-678 at 500
um). Now the held-out runs below :data:`CHECK_BOX_D` run on a box narrowed to (d / 350 um)^3 of its width (every
one holding about the 900-2200 grains of the 350 um runs), and the tasks are handed out finest grains and check
runs first (:func:`_longest_first`). Measured the same way just before that run (load 9-15): 734.9 s (0.70x), 239.7
CPU-s in the workers (0.58x): held-out Algorithm 1 runs 61.2 CPU-s (their own wall 336 s summed, the longest 73 s),
the chains 175.9 CPU-s; the two workers busy to within 34 s of each other, the cluster started in 8 s. The map's Q
and mean N are the same to the bit (only the check changed); the narrowed runs' Q moved by -1.4 % to +1.0 % (mean
+0.4 %; abs(z) <= 1.6 against the two runs' batch-mean errors), the 350 and 500 um runs are the same runs. Held-out Q
ratios 0.9425-1.0418, median 1.0275, all 10 within 10 %; their standard errors 0.6-3.3 % (largest at 500 um, u* =
0.5 m/s: 239 grains; the DES's own error there 3.1 %). The 60 s target is missed: the chains alone are ~176 CPU-s
(family builds ~60 % of their wall time, DES runs ~26 %, hop flights ~13 %), more than 2 workers x 60 s. With
main's cheaper family shapes merged (118 shape iterations), a later pair of pairs at a load of 4-5, alternating:
main 266.2 and 342.0 s (297.3, 353.8 CPU-s), this code 199.2 and 216.8 s (184.9, 236.9 CPU-s): medians 304.1
against 208.0 s (0.68x); held-out Q ratios 0.9425-1.059, median 1.033.

Then the chains' levers, each first on single chains (seed 0, the 13 u* of a d, against the map's own cells, which
a chain alone reproduces to the bit) and then on the whole map from scratch, two maps side by side (same seed, the
same 2-core machine, 4 workers on it, load 5-12).  Profile (one process): a family build of 6 states x 3059 nodes
integrates in ~0.5 CPU-s, ~85 % of the build (the NetCDF write most of the rest); the 150 um chain, 44 CPU-s alone,
splits about 43 % family builds, 45 % DES runs (14,000-28,000 grains), 12 % hop flights; the 500 um chain ~14 CPU-s,
nearly all family builds.  Cells near their threshold iterate up to 7-10 times (every shape change within 3x its
noise, the runs not steady: 250 um at 0.2 m/s, 500 um at 0.35 m/s).  Levers (see :data:`MAP_RTOL`,
:data:`CHAIN_HOPS`, :data:`DES_BOX_D`): rtol 1e-4, 10,000 hops, the DES box narrowed as the held-out runs'.  The map
with rtol 1e-4 and 10,000 hops against the map before (the same to the bit as before, with
``--family-rtol 1e-6 --chain-hops 20000``): 738.9 s against 730.4 s, 282.4 against 280.1 worker CPU-s (the chains
207.3 against 208.9, the held-out runs 71.3 against 67.7): no saving, 139 shape iterations instead of 118 and 3 cells
unconverged; Q above the fluid threshold (53 cells) moved by a median -0.02 %, 95th percentile 4.7 %, at most
11.5 % (500 um at 0.4 m/s, z = -0.7; 500 um at 0.5 m/s +6.5 %); held-out ratios 1.004-1.0586, median 1.0315 (before
0.9425-1.059, 1.0326).  Kept: rtol 1e-4 alone (:data:`MAP_RTOL`; 20,000 hops), run alone on the machine
(load 3-5), alternating with the map before: 220.1 and 212.3 s, 223.4 and 222.6 worker CPU-s (the same map to
the bit both times), against 274.7 s, 247.4 CPU-s before (0.79x wall, 0.90x CPU; the chains 161.3 against 181.1
CPU-s, the held-out Algorithm 1 runs 57.4 against 62.5); 127 shape iterations, all 65 converged; Q above the fluid
threshold moved by a median +0.1 %, 95th percentile 5.9 %, per d at most 1.6 % (150 um), 2.5 % (200), 3.2 % (250),
9.3 % (350 um at 0.35 m/s, z = 2.8), 11.9 % (500 um at 0.5 m/s, z = 2.7: the cell whose held-out ratio was the
low 0.9425; 10,000 hops alone moved it +9.5 % too); held-out ratios 0.9911-1.0544, median 1.0311, standard errors
0.6-3.4 %, all 10 within 10 %.  The 60 s target stays missed: ~223 worker CPU-s, the chains ~161 of them, the
held-out runs ~57 (target ~120 in all).

The cell tasks and the Algorithm 1 runs go through
:func:`trajdb.cluster.make_runner` (serial, threads, a local dask cluster or
``tcp://``); each DES is seeded by (seed, d index, u* index), so the map is
the same whatever the scheduler and number of workers.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import time
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import xarray as xr

from trajdb.setup import load_saltation_config
from trajdb.studies.flux_map_tasks import alg1_task, cell_task, chain_task
from trajdb.studies.lookup_feedback import FAMILY_RTOL, MAP_AXES, STATE_STEP  # noqa: F401 (their home)

__all__ = ["flux_map", "DEFAULT_D", "DEFAULT_USTAR", "REFERENCE_USTAR", "CHECK_USTAR", "MAP_AXES", "STATE_STEP",
           "FAMILY_RTOL",
           "QUICK_AXES", "interpolate_shape", "CHECK_BOX_D", "check_box_factor", "DES_BOX_D", "MAP_RTOL", "CHAIN_HOPS"]

logger = logging.getLogger(__name__)

#: Grain diameters of the map [m]: fine to coarse sand.
DEFAULT_D = (1.5e-4, 2.0e-4, 2.5e-4, 3.5e-4, 5.0e-4)
#: Shear velocities of the map [m s-1]: below the impact threshold of the finest sand to 0.8 m/s.
DEFAULT_USTAR = tuple(float(u) for u in np.round(np.arange(0.2, 0.8001, 0.05), 3))
#: u* [m s-1] of the Algorithm 1 runs whose steady tau_p(z) shapes the wind families (above every d's threshold).
REFERENCE_USTAR = (0.4, 0.6, 0.8)
#: u* [m s-1] of the held-out Algorithm 1 runs: the map's validation, not used for any shape.
CHECK_USTAR = (0.5, 0.7)
#: Grain diameter [m] below which the held-out Algorithm 1 runs' box is narrowed (box.ly x (d / CHECK_BOX_D)^3):
#: the airborne count goes as 1/d^3 at a given flux (measured on the map: mean N x d^3 within 1.5x over 150-350 um
#: at u* = 0.5 and 0.7 m/s), so every held-out run holds about the grains of the 350 um run (~900-2200), and the
#: finest sand's runs cost what that one does instead of up to 23 times more.
CHECK_BOX_D = 3.5e-4
#: Grain diameter [m] below which the map's DES runs (cells and chains) run on a box narrowed the same way,
#: box.ly x (d / des_box_d)^3 (:func:`check_box_factor`); None (the default): the preset's box.  At 150 um the
#: preset's box holds 14,000-28,000 airborne grains, the DES's Q has a batch-mean error of 0.1-0.3 % and the DES
#: runs were about half of the 150 um chain's time.  Tried and rejected: 3.5e-4 m (every DES run holding about the
#: grains of the 350 um one) on the 150 um chain, seed 0: Q at u* = 0.8 m/s -6.0 % (z = -8.5 against both runs'
#: batch-mean errors), the other cells above the threshold -1.8 % to +3.0 %, and the chain's CPU 1.08x instead of
#: less: the cells at u* = 0.75-0.8 m/s (where 150 um sand's iteration swings) took 8 shape iterations each, not 1-4.
DES_BOX_D = None
#: Relative tolerance of the adaptive integration of the map's families (the ``family_rtol`` default; the
#: families of ``trajdb des`` keep :data:`trajdb.studies.lookup_feedback.FAMILY_RTOL`, 1e-6).  Measured against
#: 1e-8 (250 um, u* = 0.5 m/s, the closed-form start shape, 6 states x 3059 nodes): the integration 0.36 CPU-s
#: against 0.51 at 1e-6 (0.70x); e0 within 1.8e-4 (median) and 6.9e-3 (99th percentile) of 1e-8's (1e-6: 1.8e-6
#: and 5.9e-5), x_impact within 1.8e-4 at the 99th percentile.  On the chain of 250 um (seed 0, the 13 u*, against
#: 1e-6): its CPU 0.76x, Q above the fluid threshold -3.2 % to +1.9 %; 150 um: 0.94x (two cells took more
#: iterations), Q -1.6 % to +1.0 %.  These changes are the size of the chains' own slack: a shape accepted
#: within :data:`trajdb.studies.family_shape.SHAPE_TOL` of its fixed point moves Q by ~1 %, so two codes whose
#: iterations stop one step apart differ by that much (|z| up to ~4-9 against the batch-mean errors of Q alone).
#: On the whole map from scratch see the module docstring (worker CPU 0.90x, wall 0.79x; held-out ratios
#: 0.9911-1.0544).
MAP_RTOL = 1e-4
#: Launches flown for each next shape of a chain's cells at most (``chain_hops`` default; None:
#: :data:`trajdb.studies.family_shape.MAX_HOPS`, 20000, as ``trajdb des``).  Tried and rejected: 10000.  On single
#: chains (seed 0, the 13 u*, against 20000) it cut the chain's CPU (250 um 0.87x, 150 um 0.83x, Q above the fluid
#: threshold within -2.1 % to +1.7 %); on the whole map from scratch, with MAP_RTOL, it saved nothing (282.4
#: against 280.1 worker CPU-s, the two maps run side by side): 139 shape iterations instead of 118, three cells near
#: their threshold stopped unconverged at the 10th (250 um at 0.2 m/s, 500 um at 0.35 and 0.4 m/s), their runs not
#: steady; the shape's noise grows as 1/sqrt(hops) and so does the iteration's wandering where the runs never settle.
CHAIN_HOPS = None
#: Coarse axes of the ``quick`` smoke test (not a map to read).
QUICK_AXES = {"e1": tuple(float(e) for e in np.geomspace(1e-14, 1e-5, 12)),
              "theta1": (0.25, 5.0, 15.0, 30.0, 45.0, 60.0, 75.0, 89.0),
              "phi1": (0.0, 60.0, 120.0, 180.0)}


def check_box_factor(d: float, check_box_d: float | None = CHECK_BOX_D) -> float:
    """The factor on box.ly of the held-out Algorithm 1 run at grain diameter ``d`` [m]: min(1, (d / check_box_d)^3)
    (1 with ``check_box_d = None``)."""
    return 1.0 if check_box_d is None else min(1.0, (float(d) / float(check_box_d)) ** 3)


def interpolate_shape(ustar: float, ref_ustar, ref_shapes) -> np.ndarray:
    """The family shape at ``ustar``: linear in u* between the reference shapes, the nearest one outside them."""
    ref_ustar = np.asarray(ref_ustar, float)
    ref_shapes = np.asarray(ref_shapes, float)
    if ref_ustar.size == 1:
        return ref_shapes[0].copy()
    order = np.argsort(ref_ustar)
    ref_ustar, ref_shapes = ref_ustar[order], ref_shapes[order]
    u = min(max(float(ustar), ref_ustar[0]), ref_ustar[-1])
    k = int(np.clip(np.searchsorted(ref_ustar, u) - 1, 0, ref_ustar.size - 2))
    w = (u - ref_ustar[k]) / (ref_ustar[k + 1] - ref_ustar[k])
    return (1.0 - w) * ref_shapes[k] + w * ref_shapes[k + 1]


def _alg1_file(root: Path, config, overrides, seed) -> Path:
    """Where the summary of the Algorithm 1 run of (setup, seed) is kept: named by a hash of the whole setup."""
    toml = load_saltation_config(config, overrides).toml
    digest = hashlib.sha256(f"{toml}|seed={int(seed)}".encode()).hexdigest()[:16]
    return root / "alg1" / f"{digest}.npz"


def _longest_first(tasks, diameters, alg1_u):
    """The order the tasks are handed out in (the order only: every task is seeded by its own indices): finest
    grains first, and within a grain size the Algorithm 1 runs from the highest u* down, then the chain -- the
    most grains first, so that the longest tasks start at once and the short ones (coarse sand) fill the end.
    """
    def rank(task):
        key = task[0]
        return (diameters[key[1]], 0 if key[0] == "alg1" else 1, -alg1_u[key[2]] if key[0] == "alg1" else 0.0)

    return sorted(tasks, key=rank)


def _run_tasks(tasks, runner, stop, desc: str, progress: bool, keep_phase: bool = False) -> tuple[dict, float]:
    from tqdm.auto import tqdm

    out: dict = {}
    bar = tqdm(total=len(tasks), desc=desc, unit="task", disable=not progress)
    t = time.perf_counter()

    def on_result(key, result):
        out[key if keep_phase else key[1:]] = result  # (phase, i, j): dask task keys differ between the phases
        bar.update(1)

    try:
        runner.run(tasks, on_result, stop)
    finally:
        bar.close()
    return out, time.perf_counter() - t


def flux_map(config="feedback/quartz242", diameters=DEFAULT_D, ustars=DEFAULT_USTAR, *, family_root,
             reference_ustar=REFERENCE_USTAR, check_ustar=CHECK_USTAR, seed: int = 0, axes=None,
             state_step: float = STATE_STEP, family_rtol: float = MAP_RTOL,
             overrides: Mapping[str, Any] | None = None, shape: str = "alg1",
             des_times: tuple[float | None, float | None] = (None, None), scheduler="synchronous",
             workers: int | None = None, progress: bool = True, check_box_d: float | None = CHECK_BOX_D,
             des_box_d: float | None = DES_BOX_D, chain_hops: int | None = CHAIN_HOPS) -> xr.Dataset:
    """Q over (d, u*) on the DES path with feedback, validated against Algorithm 1 (see the module docstring).

    ``config`` is an Algorithm 1 feedback preset (moved to each d by
    :func:`~trajdb.studies.flux.preset_for_diameter`, then ``overrides``);
    ``des_times`` = (t_final, t_transient) [s] of the DES runs (None: the preset's
    time.t_final and sampling.t_start, as Algorithm 1's).  ``shape = "des"``: no Algorithm 1 run shapes
    a family; each cell's shape is iterated to self-consistency on its own DES, in one task per d
    along u* from the highest down, each cell starting from the shape of the cell above
    (:func:`trajdb.studies.flux_map_tasks.chain_task`); Algorithm 1 runs only at ``check_ustar``, all held out.
    Returns a Dataset over (d, ustar) — ``Q``, ``mean_N``, ``ustar_surface``,
    ``steady``, the wall times of each cell's family and DES — and over
    (d, ustar_alg1) the Algorithm 1 runs (``Q_alg1``, ``steady_alg1``,
    ``role_alg1``: reference or held out) with ``Q_ratio`` = DES / Algorithm 1
    at those cells; the phases' wall times and tasks/s as attributes.  ``check_box_d`` [m]: below it the held-out
    Algorithm 1 runs' box width is scaled by (d / check_box_d)^3 (:func:`check_box_factor`; None: the preset's box);
    ``des_box_d`` [m] the same for the DES runs of the cells and chains (None: the preset's box).  ``chain_hops``:
    launches flown for each next shape of a chain's cell at most (``shape = "des"``; None: family_shape.MAX_HOPS).
    ``Q_se``, ``Q_se_alg1``, ``Q_ratio_se``: Monte Carlo standard errors (batch means,
    :mod:`trajdb.studies.flux_map_tasks`); ``task_timeline``: every task's worker, start, end and CPU-s.
    """
    from trajdb.cluster import interrupt_flag, make_runner
    from trajdb.family import family_folder
    from trajdb.physics import threshold_shao_lu
    from trajdb.studies.flux import preset_for_diameter
    from trajdb.studies.lookup_feedback import family_from_saltation, family_states

    diameters = tuple(float(d) for d in diameters)
    ustars = tuple(float(u) for u in ustars)
    for name, vals in (("diameters", diameters), ("ustars", ustars), ("reference_ustar", tuple(reference_ustar)),
                       ("check_ustar", tuple(check_ustar))):
        bad = [v for v in vals if not (math.isfinite(float(v)) and float(v) > 0)]
        if bad or (not vals and name in ("diameters", "ustars") + (("reference_ustar",) if shape == "alg1" else ())):
            raise ValueError(f"flux_map: {name} must be positive, finite and not empty, got {list(vals)}")
        if len(set(vals)) != len(vals):
            raise ValueError(f"flux_map: {name} has repeated values: {list(vals)}")
    if shape not in ("alg1", "des"):
        raise ValueError(f"flux_map: shape = {shape!r} is not known; allowed: ['alg1', 'des']")
    if shape == "des":
        if tuple(des_times) != (None, None):
            raise ValueError("flux_map: shape = 'des' runs the preset's times; set time.t_final and "
                             "sampling.t_start in overrides instead of des_times")
        reference_ustar = ()
    if not state_step > 0:
        raise ValueError(f"flux_map: state_step = {state_step!r} m/s must be > 0")
    if not 0 < family_rtol < 1:
        raise ValueError(f"flux_map: family_rtol = {family_rtol!r} must be in (0, 1)")
    axes = {k: tuple(v) for k, v in (axes or MAP_AXES).items()}
    over = dict(overrides or {})
    per_d = {d: {**preset_for_diameter(config, d), **over} for d in diameters}
    cfgs = {d: load_saltation_config(config, per_d[d]) for d in diameters}  # every setup checked before work
    for name, v in (("check_box_d", check_box_d), ("des_box_d", des_box_d)):
        if v is not None and not (isinstance(v, (int, float)) and 0 < v < math.inf):
            raise ValueError(f"flux_map: {name} = {v!r} m must be a positive finite diameter or None")
    if chain_hops is not None and not (isinstance(chain_hops, int) and chain_hops >= 2):
        raise ValueError(f"flux_map: chain_hops = {chain_hops!r} must be an integer >= 2")

    def narrowed(box_d):
        return {d: ({} if check_box_factor(d, box_d) == 1.0
                    else {"box.ly": check_box_factor(d, box_d) * cfgs[d].box.ly}) for d in diameters}

    check_over, des_over = narrowed(check_box_d), narrowed(des_box_d)
    for d in diameters:  # checked before work
        load_saltation_config(config, {**per_d[d], **check_over[d]})
        load_saltation_config(config, {**per_d[d], **des_over[d]})
    des_d = {d: {**per_d[d], **des_over[d]} for d in diameters}  # the DES runs' overrides
    root = Path(family_root)
    root.mkdir(parents=True, exist_ok=True)
    refs, checks = tuple(float(u) for u in reference_ustar), tuple(float(u) for u in check_ustar)
    alg1_u = tuple(sorted(set(refs) | set(checks)))
    runner = make_runner(scheduler, workers)
    t_map = time.time()
    try:
        with interrupt_flag() as stop:
            def a_over(d, u):  # the held-out runs' box: check_box_d
                return {**per_d[d], "flow.ustar": u, **({} if u in refs else check_over[d])}

            a_tasks = [(("alg1", i, j), alg1_task, (config, a_over(d, u), seed,
                                                     str(_alg1_file(root, config, a_over(d, u), seed))))
                       for i, d in enumerate(diameters) for j, u in enumerate(alg1_u)]
            c_tasks, fams = [], {}
            if shape == "des":  # no shape needs Algorithm 1: its held-out runs share one pool with the chains
                d_tasks = [(("chain", i), chain_task, (config, des_d[d], ustars, str(root), axes, family_rtol,
                                                         state_step, seed, i, None, chain_hops))
                           for i, d in enumerate(diameters)]
                both, wall_alg1 = _run_tasks(_longest_first(d_tasks + a_tasks, diameters, alg1_u), runner, stop,
                                             "DES chains (one per d) and held-out Algorithm 1 runs", progress,
                                             keep_phase=True)
                alg1 = {k[1:]: v for k, v in both.items() if k[0] == "alg1"}
                cells = {(k[1], j): c for k, row in both.items() if k[0] == "chain" for j, c in row.items()}
                fams, wall_cells = {k: c["folder"] for k, c in cells.items()}, 0.0
            else:
                alg1, wall_alg1 = _run_tasks(a_tasks, runner, stop, "Algorithm 1 runs", progress)
            for i, d in enumerate(diameters if shape == "alg1" else ()):
                cfg = cfgs[d]
                ok = [j for j, u in enumerate(alg1_u) if u in refs and alg1[(i, j)]["steady_state"] == 1
                      and np.isfinite(alg1[(i, j)]["tau_p"][0]) and alg1[(i, j)]["tau_p"][0] > 0]
                if not ok:
                    raise RuntimeError(f"flux_map: no reference Algorithm 1 run reached a steady state with grains "
                                       f"at d = {d:g} m (u* = {list(refs)} m/s); choose larger reference_ustar")
                level = alg1[(i, ok[0])]["level"]
                shapes = [np.nan_to_num(alg1[(i, j)]["tau_p"]) / alg1[(i, j)]["tau_p"][0] for j in ok]
                for j, u in enumerate(ustars):
                    # the shape (s(0) = 1) stands for tau_p: family_from_saltation normalises it to itself
                    fam = family_from_saltation(
                        level, interpolate_shape(u, [alg1_u[k] for k in ok], shapes), d=d, ustar=u,
                        z0=cfg.flow.z0, physics=cfg.physics, states=family_states(u, state_step),
                        source=f"flux map: {cfg.name} at d = {d:g} m, u* = {u:g} m/s, shape interpolated "
                               f"from Algorithm 1 at u* = {[alg1_u[k] for k in ok]} m/s")
                    folder = family_folder(root, fam, axes, family_rtol)
                    fams[(i, j)] = folder
                    c_tasks.append((("cell", i, j), cell_task, (config, des_d[d], u, fam.to_json(), str(folder), axes,
                                                         family_rtol, (int(seed), i, j), tuple(des_times))))
            if shape == "alg1":
                cells, wall_cells = _run_tasks(c_tasks, runner, stop, "DES cells", progress)
    finally:
        runner.close()
    out = _assemble(config, diameters, ustars, alg1_u, refs, alg1, cells, cfgs, fams, axes, state_step,
                     wall_alg1, wall_cells, seed, threshold_shao_lu, overlapped=shape == "des")
    out.attrs["task_timeline"] = _timeline(t_map, diameters, ustars, alg1_u, alg1, cells, chained=shape == "des")
    out.attrs["family_rtol"] = float(family_rtol)
    out.attrs["check_box_ly"] = json.dumps({f"{d:g}": check_over[d].get("box.ly", cfgs[d].box.ly) for d in diameters})
    out.attrs["des_box_ly"] = json.dumps({f"{d:g}": des_over[d].get("box.ly", cfgs[d].box.ly) for d in diameters})
    out.attrs["chain_hops"] = -1 if chain_hops is None else int(chain_hops)  # -1: family_shape.MAX_HOPS
    out.attrs["family_shape"] = ("Algorithm 1's steady tau_p at the reference u*, interpolated in u*" if shape == "alg1"
                                 else "iterated to self-consistency on each cell's DES (no Algorithm 1; "
                                      "trajdb.studies.family_shape), every Algorithm 1 run held out")
    if shape == "des":
        for key, ln in (("shape_iterations", "iterations of the cell's family shape"),
                        ("shape_converged", "1 where the cell's shape met the convergence criterion")):
            out[key] = (("d", "ustar"), np.array([[cells[(i, j)][key] for j in range(len(ustars))]
                                                  for i in range(len(diameters))], np.int16),
                        {"units": "1", "long_name": ln})
        for part, ln in (("family", "building (or opening) the families"), ("des", "the DES runs"),
                         ("flights", "flying the windows' hops for the next shape")):
            key = f"wall_shape_{part}"
            out[key] = (("d", "ustar"), np.array([[cells[(i, j)][key] for j in range(len(ustars))]
                                                  for i in range(len(diameters))]),
                        {"units": "s", "long_name": f"wall time of the cell's shape iterations spent {ln}"})
    return out


def _assemble(config, diameters, ustars, alg1_u, refs, alg1, cells, cfgs, fams, axes, state_step, wall_alg1,
              wall_cells, seed, threshold_shao_lu, overlapped=False) -> xr.Dataset:
    nd, nu, na = len(diameters), len(ustars), len(alg1_u)

    def grid(key, dtype=float):
        return np.array([[cells[(i, j)][key] for j in range(nu)] for i in range(nd)], dtype)

    def agrid(key, dtype=float):
        return np.array([[alg1[(i, j)][key] for j in range(na)] for i in range(nd)], dtype)

    dims, adims = ("d", "ustar"), ("d", "ustar_alg1")
    q = grid("Q")
    q_alg1 = agrid("Q")
    # the map's column of each Algorithm 1 u* (where it is on the map's grid)
    col = {j: k for j, u in enumerate(alg1_u) for k, v in enumerate(ustars) if math.isclose(v, u, rel_tol=1e-9)}
    q_at = np.full((nd, na), np.nan)  # the DES's Q at the Algorithm 1 cells
    q_se_at = np.full((nd, na), np.nan)
    steady_at = np.zeros((nd, na), bool)
    for j, k in col.items():
        q_at[:, j] = q[:, k]
        q_se_at[:, j] = grid("Q_se")[:, k]
        steady_at[:, j] = grid("steady_state")[:, k] == 1
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(q_alg1 > 0, q_at / q_alg1, np.nan)
        rel_se = np.hypot(q_se_at / q_at, agrid("Q_se") / q_alg1)
    u_ft = np.array([float(threshold_shao_lu(cfgs[d].bed.bounds()[0], physics=cfgs[d].physics)) for d in diameters])
    data = {
        "Q": (dims, q, {"units": "kg m-1 s-1", "long_name": "steady horizontal mass flux Q, DES with feedback"}),
        "mean_N": (dims, grid("mean_N"), {"units": "1", "long_name": "mean number of airborne grains (DES)"}),
        "ustar_surface": (dims, grid("ustar_surface"),
                          {"units": "m s-1", "long_name": "surface friction velocity u*_s (DES)"}),
        "steady": (dims, grid("steady_state", np.int8),
                   {"units": "1", "long_name": "1 if the DES reached a steady state",
                    "flag_values": np.array([0, 1], np.int8), "flag_meanings": "not_steady steady"}),
        "stop_reason": (dims, grid("stop_reason", str), {"long_name": "why the DES stopped"}),
        "n_impacts": (dims, grid("n_impacts", np.int64), {"units": "1", "long_name": "impacts simulated (DES)"}),
        "wall_family": (dims, grid("wall_family"),
                        {"units": "s", "long_name": "time to build (or open) the cell's wind family"}),
        "family_reused": (dims, grid("family_reused", np.int8),
                          {"units": "1", "long_name": "1 where the cell's family was found built and reused",
                           "flag_values": np.array([0, 1], np.int8), "flag_meanings": "built reused"}),
        "wall_des": (dims, grid("wall_des"), {"units": "s", "long_name": "wall time of the cell's DES run"}),
        "Q_alg1": (adims, q_alg1, {"units": "kg m-1 s-1", "long_name": "Q of Algorithm 1 (Q_total of the run)"}),
        "steady_alg1": (adims, agrid("steady_state", np.int8),
                        {"units": "1", "long_name": "1 if the Algorithm 1 run reached a steady state",
                         "flag_values": np.array([0, 1], np.int8), "flag_meanings": "not_steady steady"}),
        "wall_alg1": (adims, agrid("wall_time"), {"units": "s", "long_name": "wall time of the Algorithm 1 run"}),
        "Q_des_at_alg1": (adims, q_at, {"units": "kg m-1 s-1", "long_name": "Q of the DES at the Algorithm 1 cells"}),
        "Q_ratio": (adims, ratio, {"units": "1", "long_name": "Q of the DES / Q of Algorithm 1"}),
        "Q_se": (dims, grid("Q_se"), {"units": "kg m-1 s-1", "long_name": "Monte Carlo standard error of Q (DES), "
                                      "Q x the batch-mean error of mean N / mean N (trajdb.studies.flux_map_tasks)"}),
        "Q_se_alg1": (adims, agrid("Q_se"), {"units": "kg m-1 s-1", "long_name": "Monte Carlo standard error of "
                                             "Q of Algorithm 1, batch means of its flux series"}),
        "Q_ratio_se": (adims, ratio * rel_se,
                       {"units": "1", "long_name": "standard error of Q_ratio (both errors, independent runs)"}),
        "ustar_ft": ("d", u_ft, {"units": "m s-1", "long_name": "fluid threshold of Shao & Lu, Eq. (1.3)"}),
    }
    role = np.array([0 if u in refs else 1 for u in alg1_u], np.int8)
    coords = {"d": ("d", np.array(diameters), {"units": "m", "long_name": "grain diameter"}),
              "ustar": ("ustar", np.array(ustars), {"units": "m s-1", "long_name": "shear velocity u*"}),
              "ustar_alg1": ("ustar_alg1", np.array(alg1_u), {"units": "m s-1",
                                                               "long_name": "u* of the Algorithm 1 runs"}),
              "role_alg1": ("ustar_alg1", role, {"units": "1", "long_name": "what the Algorithm 1 run is for",
                                                 "flag_values": np.array([0, 1], np.int8),
                                                 "flag_meanings": "family_shape held_out_check"})}
    out = xr.Dataset(data, coords=coords)
    n_a, n_c = len(alg1), len(cells)
    # the check counts cells where both paths reached a steady state (near a threshold both are transients)
    both = np.isfinite(ratio) & (agrid("steady_state") == 1) & steady_at
    ratios = {}
    for name, r in (("reference", 0), ("held_out", 1)):
        m = both & (role[None, :] == r)
        ratios[f"{name}_cells"] = int(m.sum())
        ratios[f"{name}_Q_ratio_median"] = round(float(np.median(ratio[m])), 4) if m.any() else float("nan")
        ratios[f"{name}_Q_ratio_range"] = (json.dumps([round(float(ratio[m].min()), 4),
                                                       round(float(ratio[m].max()), 4)]) if m.any() else "[]")
        ratios[f"{name}_Q_ratio_se_max"] = round(float(np.nanmax(ratio[m] * rel_se[m])), 4) if m.any() else float("nan")
    out.attrs.update({
        "preset": str(config), "seed": int(seed), "state_step": float(state_step),
        "axes": json.dumps({k: [len(v), min(v), max(v)] for k, v in axes.items()}),
        "family_folders": json.dumps({f"{diameters[i]:g},{ustars[j]:g}": Path(f).name for (i, j), f in fams.items()}),
        "alg1_tasks": n_a, "alg1_wall_seconds": round(wall_alg1, 3),
        "alg1_tasks_per_second": round(n_a / wall_alg1, 4) if wall_alg1 > 0 else float("nan"),
        "cell_tasks": n_c, "cell_wall_seconds": round(wall_alg1 if overlapped else wall_cells, 3),
        "cell_tasks_per_second": round(n_c / (wall_alg1 if overlapped else wall_cells), 4)
        if (wall_alg1 if overlapped else wall_cells) > 0 else float("nan"),
        # shape = "des": the Algorithm 1 runs and the cells are one phase (its wall time is both)
        "phases_overlapped": int(overlapped), "wall_seconds": round(wall_alg1 + (0.0 if overlapped else wall_cells), 3),
        "families_reused": int(grid("family_reused").sum()),
        "alg1_reused": int(agrid("reused").sum()),
        **ratios,
    })
    return out


def _timeline(t_map, diameters, ustars, alg1_u, alg1, cells, chained) -> str:
    """JSON: one row per task (and per cell of a chain) -- name, worker process id, start and end [s after the
    map's tasks were handed out], CPU-seconds of its worker process."""
    rows = []

    def row(name, t):
        rows.append([name, t["pid"], round(t["t0"] - t_map, 3), round(t["t1"] - t_map, 3), round(t["cpu"], 3)])

    for (i, j), a in sorted(alg1.items()):
        if "timing" in a:
            row(f"alg1 d={diameters[i]:g} u*={alg1_u[j]:g}", a["timing"])
    for (i, j), c in sorted(cells.items()):
        if "timing" in c:
            row(f"{'chain cell' if chained else 'cell'} d={diameters[i]:g} u*={ustars[j]:g}", c["timing"])
    return json.dumps(sorted(rows, key=lambda r: r[2]))
