"""The stress shape of a wind family without Algorithm 1: iterated to self-consistency on the DES itself.

A wind family (:class:`trajdb.family.WindFamily`) needs the shape
s(z) = tau_p(z) / tau_p(0) of the grain-borne stress.  Here it comes from the
discrete-event simulation with feedback (:mod:`trajdb.simulate.des_feedback`)
that runs on the family:

1. start from a closed form (:func:`initial_shape`, two exponentials; a
   starting guess only: the fixed point does not depend on it, which
   ``tests/test_family_shape.py`` checks from two starts);
2. build the family of s_k (:func:`trajdb.family.build_family`) and run the
   DES on it, recording every grain launched in the sampling window
   (``record_launches`` of :class:`trajdb.simulate.des_feedback.FeedbackEventLoop`, kept by either engine,
   the compiled one included: the DES knows a hop only by its launch and its impact);
3. fly a random sample of those launches once each, in the wind of the
   window's mean u*_s, with Algorithm 1's own kernels
   (:func:`trajdb.simulate.saltation.kernels.advance`, the same Newmark step
   and dt, the same count of level crossings: every crossing of a level adds
   m vx downward, subtracts it upward) -- :func:`hop_stress`; their
   tau_p(z_k) / tau_p(0) is s_{k+1}, taken whole until the change first turns back against the last one;
   from then on every step moves a share w of the change, halved at each turn (:func:`relaxed_shape`,
   adaptive damping: it damps the period-2 oscillation of 150 um sand and the swings of Mars);
4. stop when the family gives back its own shape: on the full family
   (the final stage, after a coarse one), max_k |s_{k+1}(z_k) - s_k(z_k)|
   <= max(``shape_tol``, 3 x the Monte Carlo noise of s_{k+1})
   (:data:`SHAPE_TOL`, :data:`NOISE_FACTOR`), in a run that reached a steady state (one still growing, or
   stopped at ``des.max_particles``, is no fixed point: on planets/mars at u* = 1 m/s a run of 44,600
   grains, not steady, met the shape test between two swings of Q).  Measured at 242 um: a shape change of 0.06 moved
   the DES's Q by 2.5 %, one of 0.01 by 0.3 %.

No Algorithm 1 run enters; Algorithm 1 is only the check, at held-out cells.
The flights' tau_p(0), scaled to every launch of the window, is the DES's own
bed stress counted a second way (``tau_p0_flights`` against ``tau_p0_des`` in
the history): a check that the recorded launches are the window's hops.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from trajdb.physics import DEFAULT_PHYSICS, drag_prefactor, particle_mass
from trajdb.wind import log_levels

__all__ = ["hop_stress", "initial_shape", "start_shape", "D_START", "shape_from_flights", "SHAPE_TOL", "NOISE_FACTOR",
           "MAX_ITER", "MAX_HOPS", "COARSE_HOPS", "DAMPING", "MIN_WEIGHT", "next_shape", "relaxed_shape",
           "MAX_COARSE", "COARSE_TOL", "COARSE_AXES", "COARSE_SIDE", "self_consistent_family", "preset_levels",
           "NoSaltation", "MIN_STATE_INTERVALS", "state_step_for", "TURBULENT_STEPS",
           "TURBULENT_STATE_MARGIN", "turbulent_states"]

logger = logging.getLogger(__name__)

#: Convergence of the iteration: largest change of s(z_k) between two iterations [1] ...
SHAPE_TOL = 0.03
#: ... or, where the sample of hops is small (near the threshold), this many times the shape's Monte Carlo
#: noise (:func:`shape_from_flights`): a change the sample cannot resolve is not asked for.
NOISE_FACTOR = 3.0
#: Iterations at most (each: one family build and one DES run).  Earth's presets converge in 2-3; planets/mars
#: (200 um, u* = 1 m/s, turbulence off) took 8 with the adaptive damping.
MAX_ITER = 10
#: The coarse stage: iterations at most, and the shape change that ends it [1].
MAX_COARSE = 3
COARSE_TOL = 0.05
#: The coarse stage's DES runs on a box of this fraction of the preset's sides (1/4 of its area) and half its times.
COARSE_SIDE = 0.5
#: (e1 [J], theta1, phi1 [degree]) axes of the coarse stage's families (about 1/5 of the map's nodes; the same
#: ranges, so that no launch falls outside and is integrated directly).
COARSE_AXES = {"e1": tuple(float(e) for e in np.geomspace(1e-14, 1e-5, 14)),
               "theta1": (0.25, 1.0, *(float(t) for t in np.arange(5.0, 85.1, 8.0)), 89.0),
               "phi1": tuple(float(p) for p in np.arange(0.0, 180.1, 45.0))}
#: Factor of the step's weight where the iteration turns back on itself (its change reverses: the DES answers a
#: shape too steep with one too flat and back, a period-2 oscillation, seen for 150 um sand at u* = 0.75-0.8 m/s:
#: Q 0.148, 0.210, 0.150 kg/m/s and u*_s 0.168, 0, 0.163 m/s in three final iterations): the first turn halves
#: the step (the next shape is the mean of the two), and the weight stays halved for the steps after it and is
#: halved again at each further turn (:func:`relaxed_shape`), down to :data:`MIN_WEIGHT`.  Halving only the
#: turning step (the rule before) let planets/mars swing on (200 um, u* = 1 m/s, see self_consistent_family).
DAMPING = 0.5
#: The smallest weight of a step (three turns).
MIN_WEIGHT = 0.125
#: Launches of the window flown for the stress profile at most (a random sample of them) ...
MAX_HOPS = 20000
#: ... and in the coarse stage, whose shape only has to come within :data:`COARSE_TOL` (its noise, 3 x which
#: also ends the stage, is about twice that of :data:`MAX_HOPS` hops).
COARSE_HOPS = 5000
#: With the preset's turbulence on: the shape is iterated on the deterministic DES (wind families, the compiled
#: engine; the window's hops flown with the turbulence) until it settles, then at most this many iterations on
#: stochastic families with the turbulent DES (:func:`self_consistent_family`'s ``turbulent_steps``; None: every
#: iteration turbulent, each building a stochastic family).
TURBULENT_STEPS = 1
#: The stochastic family of a turbulent step keeps the states up to the deterministic DES's u*_s + this margin
#: [m s-1], then u* (:func:`turbulent_states`).
TURBULENT_STATE_MARGIN = 0.15
#: The fewest u*_s intervals below u* a family's states have by default (:func:`state_step_for`).  At the u* of
#: Venus and Titan (0.03-0.2 m/s) the step of :data:`trajdb.studies.lookup_feedback.STATE_STEP` (0.1 m/s) left
#: one or two, the states 0 and u* alone below 0.1 m/s.  Measured (planets/venus, 300 um, u* = 0.08 m/s, half the
#: preset's times, 2 seeds, turbulence off; Algorithm 1 over 2 seeds Q 0.004201, N 1951): states every 0.1 m/s
#: (1 interval) gave the DES Q 0.003966, N 1796 (ratios 0.944, 0.921); every 0.02 (4) Q 0.004170, N 1896 (0.993,
#: 0.972); every 0.01 (8) Q 0.004258, N 1952 (1.014, 1.000).  Earth's families from u* = 0.4 m/s up keep the step.
MIN_STATE_INTERVALS = 4


def state_step_for(ustar: float, step: float | None = None) -> float:
    """The spacing of a family's u*_s states at u* [m s-1]: ``step`` (default
    :data:`trajdb.studies.lookup_feedback.STATE_STEP`), made finer where it would leave fewer than
    :data:`MIN_STATE_INTERVALS` intervals below u*."""
    from trajdb.studies.lookup_feedback import STATE_STEP

    step = STATE_STEP if step is None else float(step)
    return min(step, float(ustar) / MIN_STATE_INTERVALS)


def turbulent_states(states, surface_hint=None, margin: float | None = None) -> np.ndarray:
    """The states of a turbulent step's stochastic family: ``states`` up to ``surface_hint`` + ``margin`` (default
    :data:`TURBULENT_STATE_MARGIN`) [m s-1] and the last one (u*); all of ``states`` without a hint.  Above the
    steady u*_s the DES's wind passes only in the transient before its window, so those states are cut to one
    interval (each state is a full set of turbulent flights)."""
    states = np.asarray(states, float)
    if surface_hint is None or not np.isfinite(surface_hint):
        return states
    top = float(surface_hint) + (TURBULENT_STATE_MARGIN if margin is None else float(margin))
    return np.append(states[:-1][states[:-1] <= top], states[-1])


class NoSaltation(ValueError):
    """No grain flew in the sampling window: there is no grain-borne stress to give a shape."""


def hop_stress(e1, theta1, phi1, d, *, wind, ustar: float, z0: float, level_z, dl: float, dt: float,
               physics=None, t_max: float = 20.0, turbulence=None, rng=None) -> np.ndarray:
    """m vx summed over every crossing of the levels z_k by the hops launched at the bed with (e1 [J],
    theta1, phi1 [degree], d [m]) [kg m s-1]: downward +, upward - (Algorithm 1's count).

    Each grain flies once, from z = 0 to its impact, in ``wind`` (a :class:`trajdb.wind.TabulatedWind`)
    with Algorithm 1's kernels and time step ``dt`` [s]; with an active ``turbulence`` their Langevin
    fluctuations too, drawn from ``rng`` as Algorithm 1 draws them (a fresh pair at launch, one a row a step).
    """
    from trajdb.kinematics import ejection_velocity
    from trajdb.simulate.saltation.feedback import level_array
    from trajdb.simulate.saltation.kernels import (AU, AW, D, EID, FRAC, KD, NCOL, NIMP, TEJ, VX, VY, VZ, X, Y, Z,
                                                   advance, init_acceleration, launch)

    ph = physics or DEFAULT_PHYSICS
    e1, theta1, phi1, d = (np.asarray(v, float) for v in np.broadcast_arrays(e1, theta1, phi1, d))
    n = e1.size
    lev = level_array(z0, np.asarray(level_z, float), dl)
    flux = np.zeros(len(level_z))
    if n == 0:
        return flux
    S = np.zeros((n, NCOL))
    S[:, VX], S[:, VY], S[:, VZ] = ejection_velocity(e1, theta1, phi1, particle_mass(d, ph))
    S[:, X] = S[:, Y] = S[:, Z] = 0.0
    S[:, D], S[:, KD], S[:, FRAC], S[:, EID], S[:, TEJ] = d, drag_prefactor(d, ph), 1.0, -1.0, 0.0
    S[:, AU] = S[:, AW] = 0.0
    tp = turbulence.kernel_array() if turbulence is not None and turbulence.active else None
    if tp is not None:
        S[:, AU:AW + 1] = rng.standard_normal((n, 2))
    p = (float(ustar), float(z0), wind.kernel_array(), ph.nu_air, ph.kappa, ph.g)
    init_acceleration(S, 0, n, *p, tp)
    launch(S, 0, n, lev, flux, ph.rho_sand)
    imp = np.empty((n, NIMP))
    alive, steps = n, 0
    while alive > 0 and steps * dt < t_max:
        extra = () if tp is None else (tp, rng.standard_normal((alive, 2)))
        alive, _, _ = advance(S, alive, dt, steps * dt, *p, 1.0, 1.0, math.inf, imp, lev, flux, ph.rho_sand, *extra)
        steps += 1
    if alive:
        logger.warning("hop_stress: %d of %d grains still airborne after %g s (not counted further)", alive, n, t_max)
    return flux


def initial_shape(level_z, ustar: float, scale: float = 1.0) -> np.ndarray:
    """The starting guess s_0(z) = 0.25 exp(-z / h_1) + 0.75 exp(-z / h_2), h_1 = 0.004 m,
    h_2 = 0.065 m sqrt(u* / 0.5 m s-1), both times ``scale``.

    A guess only: the iteration forgets it, and it sets how many iterations are needed.  It is the
    shape of the DES's own fixed points for 242 um quartz (pipelines/feedback/quartz242.toml) at
    u* = 0.4-0.7 m/s, read off by eye: a quarter of the stress taken in the lowest few millimetres, the rest
    over a few centimetres (s(1 cm) = 0.66-0.74, s(5 cm) = 0.27-0.37, s(10 cm) = 0.11-0.17)."""
    z = np.asarray(level_z, float)
    h1, h2 = 0.004 * scale, 0.065 * scale * math.sqrt(float(ustar) / 0.5)
    return 0.25 * np.exp(-z / h1) + 0.75 * np.exp(-z / h2)


#: The grain size the closed form of :func:`initial_shape` was read at [m] (pipelines/feedback/quartz242.toml).
D_START = 2.42e-4


def start_shape(level_z, ustar: float, d: float) -> np.ndarray:
    """:func:`initial_shape` with its heights scaled by d / :data:`D_START` (a hop's height goes as v^2 / g with
    lift-off speeds v ~ sqrt(g d), so as d).  Measured: the DES's fixed point for 500 um quartz
    (pipelines/feedback/quartz500.toml, u* = 0.6 m/s) is within 0.042 of this start at every level (the best
    scale of the closed form there, 2.1, against d / D_START = 2.07) and 0.17 from the unscaled one."""
    return initial_shape(level_z, ustar, scale=float(d) / D_START)


def shape_from_flights(launches, rng: np.random.Generator, *, wind, ustar: float, z0: float, level_z, dl: float,
                       dt: float, physics=None, max_hops: int = MAX_HOPS,
                       turbulence=None) -> tuple[np.ndarray, float, float]:
    """s(z_k) of the window's hops (a random sample of at most ``max_hops``), m vx summed at the bed over every
    launch of the window (scaled from the sample) [kg m s-1], and the Monte Carlo noise of s: the sample is
    flown as two random halves a and b, and the noise is max_k |s_a(z_k) - s_b(z_k)| / 2 (the standard error
    of the mean of the two halves, at its largest level)."""
    e1, th, ph, d = launches
    n = e1.size
    if n == 0:
        raise NoSaltation("shape_from_flights: no grain was launched in the sampling window (no saltation to "
                          "shape the wind)")
    pick = rng.permutation(n)[:max_hops]
    halves = []
    for part in np.array_split(pick, 2):
        part = np.sort(part)
        halves.append(hop_stress(e1[part], th[part], ph[part], d[part], wind=wind, ustar=ustar, z0=z0,
                                 level_z=level_z, dl=dl, dt=dt, physics=physics, turbulence=turbulence, rng=rng))
    flux = halves[0] + halves[1]
    if not (flux[0] > 0 and halves[0][0] > 0 and halves[1][0] > 0):
        raise NoSaltation(f"shape_from_flights: the hops carry no stress to the bed (tau_p(0) sums "
                          f"{halves[0][0]!r}, {halves[1][0]!r})")
    noise = 0.5 * float(np.max(np.abs(halves[0] / halves[0][0] - halves[1] / halves[1][0])))
    return np.clip(flux / flux[0], 0.0, 1.0), float(flux[0]) * n / pick.size, noise


def relaxed_shape(shape, new, last_change=None, weight: float = 1.0,
                  damping: float | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """The shape of the next iteration, this iteration's change ``new - shape`` and the step's weight w:
    where the change points against the last one (``last_change``; negative dot product) the weight is
    ``weight x DAMPING`` (:data:`DAMPING`, not below :data:`MIN_WEIGHT`), else ``weight``; the next shape is
    ``new`` itself while w = 1, else ``shape + w x change``.  With ``damping`` (a number in (0, 1]) w is
    ``damping`` always."""
    shape, new = np.asarray(shape, float), np.asarray(new, float)
    change = new - shape
    if damping is not None:
        w = float(damping)
    elif last_change is not None and float(np.dot(change, last_change)) < 0:
        w = max(float(weight) * DAMPING, MIN_WEIGHT)
    else:
        w = float(weight)
    return (new if w == 1.0 else shape + w * change), change, w


def next_shape(shape, new, last_change=None, damping: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The shape of the next iteration and this iteration's change, a step of weight 1 before it
    (:func:`relaxed_shape`): ``new`` itself, or, where the change points against the last one,
    ``shape + DAMPING x change``.  With ``damping`` (a number in (0, 1]), always ``shape + damping x change``."""
    nxt, change, _ = relaxed_shape(shape, new, last_change, 1.0, damping)
    return nxt, change


def preset_levels(cfg) -> tuple[np.ndarray, float]:
    """The stress levels (z_k [m], dl) of an Algorithm 1 feedback preset's ``[feedback]`` grid."""
    return log_levels(cfg.flow.z0, cfg.feedback.z_top, cfg.feedback.n_levels)


def _one_iteration(cfg, config, ustar, shape, root, axes, rtol, state_step, seed, it, overrides, des_times,
                   max_hops, level_z, dl, stage, des_seed=None, des_turbulence: bool = True, surface_hint=None,
                   launch_top=None):
    """Build (or reuse) the family of ``shape``, run the DES on it, fly its window's hops: (row, new shape,
    folder, DES Dataset).  With the preset's turbulence on, ``des_turbulence`` False runs the deterministic DES
    on a wind family (the hops are still flown with the turbulence); ``surface_hint`` (the u*_s of the deterministic
    DES before a turbulent step) thins the stochastic family's states (:func:`turbulent_states`), ``launch_top`` (its
    largest launch energy [J]) cuts the family's e1 axis (:func:`trajdb.studies.turbulent_family.cut_e1_top`)."""
    import time

    from trajdb.family import WindFamily, family_folder, family_lookup
    from trajdb.simulate.des_feedback import FeedbackEventLoop
    from trajdb.studies.lookup_feedback import des_setup_from_saltation, family_states

    lo, hi = cfg.bed.bounds()
    fam = WindFamily(d=0.5 * (lo + hi), ustar=float(ustar), z0=cfg.flow.z0, dl=dl, shape=shape,
                     states=turbulent_states(family_states(float(ustar), state_step), surface_hint),
                     physics=cfg.physics,
                     source=f"self-consistent DES shape, {cfg.name} at u* = {float(ustar):g} m/s, iteration {it} "
                            f"({stage})")
    t, c = time.perf_counter(), time.process_time()
    if cfg.turbulence.active and des_turbulence:  # a stochastic family and the turbulent DES (turbulent_family)
        from trajdb.studies.turbulent_family import iteration_family

        lookup, reused, folder, setup = iteration_family(config, fam, root, overrides, des_times,
                                                         launch_top=launch_top)
        wall_family = time.perf_counter() - t
    else:
        folder = family_folder(root, fam, axes, rtol)
        lookup, reused = family_lookup(fam, folder, axes, rtol=rtol)  # built here: its tables are not read back
        wall_family = time.perf_counter() - t
        setup = des_setup_from_saltation(config, ustar=float(ustar), family_folder=folder, overrides=overrides,
                                         t_final=des_times[0], t_transient=des_times[1])
    cpu_family = time.process_time() - c
    c = time.process_time()
    loop = FeedbackEventLoop(setup, lookup,
                             np.random.default_rng([seed, it] if des_seed is None else des_seed), record_launches=True)
    loop.run()
    ds = loop.dataset()
    a = ds.attrs
    t, cpu_des = time.perf_counter(), time.process_time() - c
    c = time.process_time()
    launches = loop.launches()
    try:
        new, tau0, noise = shape_from_flights(launches, np.random.default_rng([seed, it, 1]),
                                              wind=fam.profile(a["ustar_surface"]), ustar=float(ustar),
                                              z0=cfg.flow.z0, level_z=level_z, dl=dl, dt=cfg.time.dt,
                                              physics=cfg.physics, max_hops=max_hops, turbulence=cfg.turbulence)
        none = 0
    except NoSaltation:  # below the threshold: nothing shapes the wind, any shape is the same run
        new, tau0, noise, none = fam.shape, 0.0, 0.0, 1
    win_t = a["t_end"] - a["t_transient"]
    row = {"iteration": it, "stage": stage, "Q": float(a["Q"]), "mean_N": float(a["mean_N"]),
           "ustar_surface": float(a["ustar_surface"]), "steady": int(a["steady_state"]),
           "shape_change": float(np.max(np.abs(new - fam.shape))), "shape_noise": noise,
           "tau_p0_des": float(a["tau_p_surface"]),
           "tau_p0_flights": tau0 / (a["bed_area_m2"] * win_t) if win_t > 0 else float("nan"),
           "wall_family": wall_family, "wall_des": float(a["wall_time_s"]), "des_engine": a["des_feedback_engine"],
           "wall_flights": time.perf_counter() - t, "family_reused": int(reused), "no_saltation": none,
           "folder": str(folder), "cpu_family": cpu_family, "cpu_des": cpu_des,
           "e1_launch_max": float(launches[0].max()) if launches[0].size else float("nan"),
           "n_without_impact": int(a["n_without_impact"]),
           "cpu_flights": time.process_time() - c}  # CPU seconds of the process (all its threads)
    return row, new, folder, ds


def self_consistent_family(config, ustar: float, family_root, *, overrides=None, seed: int = 0, axes=None,
                           coarse_axes=None, rtol: float | None = None, state_step: float | None = None,
                           shape_tol: float = SHAPE_TOL, coarse_tol: float = COARSE_TOL, max_coarse: int = MAX_COARSE,
                           max_iter: int = MAX_ITER, max_hops: int = MAX_HOPS, start=None, des_seed=None,
                           progress: bool = False, damping: float | None = None, coarse_hops: int = COARSE_HOPS,
                           turbulent_steps: int | None = TURBULENT_STEPS, thin_states: bool = True,
                           cut_e1: bool = True):
    """The wind family of an Algorithm 1 feedback preset at u* [m s-1], its shape iterated to self-consistency
    on the DES (see the module docstring); families are kept in ``family_root`` under a digest of what they
    are built from (:func:`trajdb.family.family_folder`) and reused.

    Two stages: up to ``max_coarse`` iterations on families over ``coarse_axes`` (:data:`COARSE_AXES`) with
    DES runs of half the preset's times on a quarter of its bed area (:data:`COARSE_SIDE`), until the shape changes by <= ``coarse_tol``; then iterations on
    families over ``axes`` (:data:`trajdb.studies.lookup_feedback.MAP_AXES`) with the preset's times, until the
    family's own DES gives back its shape within max(``shape_tol``, :data:`NOISE_FACTOR` x its noise) (max
    over the levels of |s_new - s|) in a steady run -- the convergence criterion -- or ``max_iter`` iterations
    in all.  ``state_step``: the
    spacing of the u*_s states [m s-1] (default :func:`state_step_for`).  ``start``: the starting shape at the
    preset's levels (default :func:`initial_shape`).  ``seed`` (an int) seeds the coarse DES runs and the
    samples of hops; ``des_seed`` (int or SeedSequence; default: from ``seed``) every final-stage DES run, so
    that the last run is the run of ``des_seed`` on the last family.  Returns (folder of the last family, the DES Dataset on
    it, history: one dict per iteration; ``converged`` 1 on the last if the criterion was met, or if no grain
    flew in the window of a final-stage run (``no_saltation`` 1: below the threshold nothing shapes the wind)).
    ``progress``: a callable given one line per iteration, or True to log them at INFO level.  ``damping``: every
    next shape moves this share of the change (default: adaptive, :func:`relaxed_shape`: whole steps until the
    change first turns back, then halved at each turn and kept so).  Measured (planets/mars, 200 um, u* = 0.695
    m/s, half the preset's times, turbulence off): the iteration that halved only the turning step swung between
    Q = 0.0028 and 0.024 kg/m/s (u*_s 0 <-> 0.14 m/s) and ended unconverged after 6 iterations; ``damping = 0.5``
    with ``max_iter = 12`` converged at the 7th.  Measured on the whole preset (u* = 1 m/s, turbulence off, the
    CLI's default iteration): halving only the turning step swung for 10 iterations (Q between 0.0056 and 0.57
    kg/m/s, twice past des.max_particles) and ended unconverged; the adaptive damping with the steady-run test
    converged at the 8th (Q 0.284, 0.0498, 0.0159 kg/m/s in the last three: on Mars the test of the shape within
    3x its noise is loose, the DES's u*_s sits at 0 and Q follows the shape).  ``coarse_hops``: hops flown in a
    coarse iteration at most (:data:`COARSE_HOPS`).  ``turbulent_steps`` (a preset with turbulence; default
    :data:`TURBULENT_STEPS`): the coarse and final stages run the deterministic DES on wind families (the hops of
    their windows flown with the preset's turbulence), and once the final stage meets the criterion (or
    ``max_iter - turbulent_steps`` iterations are spent) at most ``turbulent_steps`` iterations (stage
    ``turbulent``) build stochastic families and run the turbulent DES, the last of them the result; only a
    turbulent iteration meeting the criterion counts as converged.  None: every iteration on stochastic families
    (each a stochastic family build).  ``thin_states``: a turbulent step's family keeps the states up to the last
    u*_s + :data:`TURBULENT_STATE_MARGIN`, then u* (:func:`turbulent_states`); False: all of them.  ``cut_e1``: a
    turbulent step's family keeps its e1 axis up to :data:`trajdb.studies.turbulent_family.E1_TOP_MARGIN` x the
    largest launch energy of the DES before it (:func:`trajdb.studies.turbulent_family.cut_e1_top`); False: the
    whole axis.
    """
    from pathlib import Path

    from trajdb.setup import load_saltation_config
    from trajdb.studies.lookup_feedback import FAMILY_RTOL, MAP_AXES

    cfg = load_saltation_config(config, overrides)
    if cfg.flow.feedback == "none":
        raise ValueError(f"{cfg.name}: flow.feedback = 'none'; a wind family needs an Algorithm 1 feedback preset "
                         "(flow.feedback = 'kok2009')")
    checks = [("max_iter", max_iter, 1), ("max_coarse", max_coarse, 0)]
    if turbulent_steps is not None:
        checks.append(("turbulent_steps", turbulent_steps, 1))
    for name, v, lo in checks:
        if not (isinstance(v, int) and lo <= v <= 50):
            raise ValueError(f"{name} = {v!r} must be an integer in [{lo}, 50]")
    if damping is not None and not (isinstance(damping, (int, float)) and 0.0 < damping <= 1.0):
        raise ValueError(f"damping = {damping!r} must be a number in (0, 1]")
    axes = {k: tuple(v) for k, v in (axes or MAP_AXES).items()}
    coarse_axes = {k: tuple(v) for k, v in (coarse_axes or COARSE_AXES).items()}
    if math.prod(len(v) for v in axes.values()) <= math.prod(len(v) for v in coarse_axes.values()):
        coarse_axes = axes  # the coarse families are never finer than the final ones
    rtol = FAMILY_RTOL if rtol is None else rtol
    state_step = state_step_for(ustar) if state_step is None else state_step
    level_z, dl = preset_levels(cfg)
    shape = initial_shape(level_z, ustar) if start is None else np.asarray(start, float)
    t_final, t_start = cfg.time.t_final, cfg.sampling.t_start
    root = Path(family_root)
    history: list[dict] = []
    last_change, weight = None, 1.0
    folder = ds = None
    # with turbulence and ``turbulent_steps``: the deterministic DES first, then at most that many turbulent steps
    pre = bool(cfg.turbulence.active) and turbulent_steps is not None
    reserve = int(turbulent_steps) if pre else 0
    n_turbulent = 0
    for it in range(max_iter):
        prev = history[-1] if history else None
        if pre and (it >= max_iter - reserve or (prev is not None and prev["stage"] in ("turbulent", "final")
                                                  and prev["stage_done"])) or (prev and prev["stage"] == "turbulent"):
            stage = "turbulent"
        # the last iteration allowed is always a final (or turbulent) one: the result is on a family over ``axes``
        elif it < min(max_coarse, max_iter - 1 - reserve) and not (prev and prev["stage"] == "final"):
            stage = "coarse"
        else:
            stage = "final"
        coarse = stage == "coarse"
        over = dict(overrides or {})
        if coarse:  # a quarter of the bed area: a quarter of the events (the hops' statistics do not change)
            over.update({"box.lx": COARSE_SIDE * cfg.box.lx, "box.ly": COARSE_SIDE * cfg.box.ly})
        row, new, folder, ds = _one_iteration(
            cfg, config, ustar, shape, root, coarse_axes if coarse else axes, rtol, state_step, seed, it, over,
            (0.5 * t_final, 0.5 * t_start) if coarse else (t_final, t_start),
            min(max_hops, coarse_hops) if coarse else max_hops, level_z, dl, stage,
            None if coarse or (pre and stage == "final") else des_seed,
            des_turbulence=not pre or stage == "turbulent",
            surface_hint=prev["ustar_surface"] if pre and stage == "turbulent" and prev and thin_states else None,
            launch_top=prev["e1_launch_max"] if pre and stage == "turbulent" and prev and cut_e1 else None)
        history.append(row)
        n_turbulent += stage == "turbulent"
        row["damped"] = 0  # 1 where the next shape was damped (next_shape)
        tol = max(shape_tol, NOISE_FACTOR * row["shape_noise"])
        # a run that is not steady (still growing, or stopped at des.max_particles) is no fixed point yet
        met = not coarse and ((row["shape_change"] <= tol and bool(row["steady"])) or bool(row["no_saltation"]))
        row["stage_done"] = int(met)
        # with the deterministic DES first, only a turbulent step ends the iteration
        done = met and not (pre and stage == "final")
        row["converged"] = int(done)
        line = (f"wind family shape, iteration {it + 1} ({stage}): Q = {row['Q']:.4g} kg/m/s, mean N = "
                f"{row['mean_N']:.4g}, u*_s = {row['ustar_surface']:.4g} m/s, shape change {row['shape_change']:.3g} "
                f"({row['wall_family'] + row['wall_des'] + row['wall_flights']:.1f} s)")
        if callable(progress):
            progress(line)
        elif progress:
            logger.info(line)
        if done or (pre and n_turbulent >= reserve):
            break
        if coarse and (row["shape_change"] <= max(coarse_tol, NOISE_FACTOR * row["shape_noise"])
                       or row["no_saltation"]):
            max_coarse = it + 1  # settled on the coarse families: go on to the final ones
        shape, last_change, weight = relaxed_shape(shape, new, last_change, weight, damping)
        row["damped"] = int(not np.array_equal(shape, new))
        row["weight"] = weight
    if not history[-1]["converged"]:
        logger.warning("self_consistent_family: %s at u* = %g m/s not converged in %d iterations (last shape "
                       "change %.3g > %g)", cfg.name, ustar, len(history), history[-1]["shape_change"], shape_tol)
    return Path(folder), ds, history
