"""Transport on other planets: Q(u*), zq and hop length with Algorithm 1 with feedback, and the fast path against it.

For one Algorithm 1 feedback preset (a planet: its ``[physics]`` and grain size; nothing refitted per planet):

1. :func:`impact_threshold_scan`: the impact threshold u*_it that emerges from Algorithm 1 at the preset's grain
   size, a quick scan: splash only (:data:`trajdb.studies.thresholds.SPLASH_ONLY`), started by the preset's
   ``initial.n0`` grains; a run *sustains* saltation by the verdict of the planets' threshold study
   (:func:`sustains_or_grows` = :func:`trajdb.studies.threshold_search.sustains_saltation`: stopped at the
   particle cap, or at least ``n_min`` grains airborne in the second half of the window and not decaying -- a
   short run of a planet whose layer settles slowly, or one whose box leaks); the bracket [lo, hi] (first
   ``lo_factor``, ``hi_factor`` times the fluid threshold of the preset's onset law, :func:`fluid_threshold_of`;
   hi raised where it does not sustain) is cut at ``per_round`` points log-evenly per round until hi / lo <=
   :data:`IT_RATIO`; u*_it = hi (the steps ``raise_top`` and ``cut`` of :mod:`trajdb.studies.threshold_search`);
2. :func:`flux_sweep`: Algorithm 1 at :data:`USTAR_FACTORS` x u*_it(d) for each grain size
   :data:`DIAMETER_FACTORS` x d (moved by :func:`grain_overrides`; u*_it scanned at each d): Q (every airborne
   grain), zq (:func:`layer_zq`) and the mean hop length (:func:`hop_length`);
3. :func:`compare_paths`: the DES with feedback on the preset's wind family
   (:func:`trajdb.studies.des_preset.des_from_preset`: the family's shape iterated on the DES, built and kept)
   against Algorithm 1 at two u*, both with turbulence off (:data:`TURBULENCE_OFF`: the families hold mean-wind
   flights), several seeds each: the ratios of Q and of the mean airborne count N with their Monte Carlo
   standard errors, and the wall times of both paths (the family's build included in the DES's).

Every Algorithm 1 run is :func:`trajdb.studies.flux.run_once` (:func:`alg1_point` keeps its numbers of
:data:`POINT_KEYS`).  Every Algorithm 1 run and every DES point is kept in a cache folder (JSON, under a digest
of the whole setup as TOML, the seed and what was asked), so an interrupted study resumes where it stopped and a
rerun only writes.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from trajdb.cluster import map_processes
from trajdb.fluid_thresholds import fluid_threshold
from trajdb.setup import load_saltation_config
from trajdb.studies.flux import ZQ_SHARE, hop_length, layer_zq, mean_se, preset_diameter, ratio_se, run_once
from trajdb.studies.planets import grain_overrides
from trajdb.studies.threshold_search import Search, cut, raise_top, sustains_saltation
from trajdb.studies.thresholds import SPLASH_ONLY, fluid_law

__all__ = ["quick_overrides", "fluid_threshold_of", "sustains_or_grows", "QUICK", "TURBULENCE_OFF", "USTAR_FACTORS",
           "QUICK_USTAR_FACTORS", "DIAMETER_FACTORS", "COMPARE_FACTORS", "ITERATION", "IT_RATIO", "RATIO_TARGET",
           "CACHE_VERSION", "POINT_KEYS", "ZQ_SHARE", "preset_diameter", "hop_length",
           "layer_zq", "alg1_point", "run_points", "impact_threshold_scan", "grain_overrides", "flux_sweep",
           "des_point", "compare_paths", "ratio_se"]

logger = logging.getLogger(__name__)

#: Quick look: the preset's run and sampling start times times this factor, at most this many profile samples.
QUICK = {"time_factor": 0.5, "n_samples": 40}
#: The fast-path comparison runs both paths on the mean wind (the wind families hold mean-wind flights).
TURBULENCE_OFF = {"turbulence.model": "none"}
#: u* of the sweep, in units of the impact threshold of each grain size (~1.1x to ~3x).
USTAR_FACTORS = (1.1, 1.5, 2.0, 2.5, 3.0)
QUICK_USTAR_FACTORS = (1.1, 1.5, 2.2, 3.0)
#: Grain sizes of the sweep, in units of the preset's d.
DIAMETER_FACTORS = (1.0, 2.0)
#: The two u* of the fast-path comparison (at the preset's d), in units of its impact threshold.
COMPARE_FACTORS = (1.5, 2.2)
#: The impact-threshold scan stops when its bracket's ends are within this ratio.
IT_RATIO = 1.08
#: The wind family's shape iteration of the comparison (:func:`trajdb.studies.family_shape.self_consistent_family`):
#: every step damped by half and up to 12 iterations; the default iteration (only turning changes halved, 6 at most)
#: swung by a factor ~10 in Q on Mars and ended unconverged (measured there, see ``damping``'s docstring).
ITERATION = {"damping": 0.5, "max_iter": 12}
#: Q and mean N of the DES within this relative difference of Algorithm 1's (the issue's target).
RATIO_TARGET = 0.10
#: Changes when what a cached point holds changes.
CACHE_VERSION = 2


def quick_overrides(config, overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The overrides of a quick look at a preset (:data:`QUICK`): its run time and the start of its statistics
    halved (kept in proportion: the planets' settling times differ, 3 s on Earth's preset, 4 s on Mars's)."""
    cfg = load_saltation_config(config, overrides)
    f = QUICK["time_factor"]
    return {"time.t_final": f * cfg.time.t_final, "sampling.t_start": f * cfg.sampling.t_start,
            "sampling.n_samples": min(int(cfg.sampling.n_samples), int(QUICK["n_samples"]))}


def fluid_threshold_of(cfg, d: float) -> float:
    """u*_ft [m s-1] at ``d`` [m] of the setup's fluid law (:func:`trajdb.studies.thresholds.fluid_law`), with its
    physics (:func:`trajdb.fluid_thresholds.fluid_threshold`)."""
    return float(np.asarray(fluid_threshold(fluid_law(cfg), d, cfg.physics)).reshape(-1)[0])


def sustains_or_grows(run: Mapping[str, Any], n_min: float, tolerance: float) -> bool:
    """The verdict of :func:`trajdb.studies.threshold_search.sustains_saltation` (a layer that does not decay over the
    window, or stopped at the particle cap) on a run of :func:`alg1_point`; ``tolerance`` is the setup's
    ``sampling.steady_tolerance`` where the run does not carry it."""
    return sustains_saltation({"tolerance": tolerance, **run}, n_min)[0]


#: What a point of :func:`alg1_point` keeps of :func:`trajdb.studies.flux.run_once` (JSON: no profiles), by its
#: own name -> run_once's.
POINT_KEYS = {"Q": "Q", "Q_profile": "Q_profile", "zq": "zq_layer", "ustar_surface": "ustar_surface",
              "saltation_height": "saltation_height", "steady_state": "steady_state", "stop_reason": "stop_reason",
              "n_airborne": "n_airborne", "n_wind": "n_wind", "zq_run": "zq", "zq_se": "zq_layer_se",
              "hop_length": "hop_length", "lid_share": "lid_share", "box_fits_flight": "box_fits_flight",
              "n_first": "n_first", "n_second": "n_second", "tolerance": "tolerance", "wall_time": "call_wall_time",
              "seed": "seed", "ustar": "ustar", "d": "d"}


def alg1_point(config, overrides: Mapping[str, Any], seed: int) -> dict[str, Any]:
    """One Algorithm 1 run summarised (:func:`trajdb.studies.flux.run_once`), the numbers of :data:`POINT_KEYS`:
    those of :func:`trajdb.studies.flux.run_summary` (no profiles; its zq as ``zq_run``), zq of :func:`layer_zq`,
    the mean hop length (:func:`hop_length`), the share of the window's grains that left through the lid, the
    mean airborne count over each half of the sampling window and the wall time of the run's call."""
    s = run_once(config, overrides, seed)
    out = {k: s[v] for k, v in POINT_KEYS.items()}
    out["box_fits_flight"] = float(out["box_fits_flight"])
    return out


def _digest(doc) -> str:
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()[:20]


def _key(config, overrides, seed, kind: str, extra=None) -> str:
    cfg = load_saltation_config(config, overrides)
    return f"{kind}_{cfg.name}_{_digest({'v': CACHE_VERSION, 'toml': cfg.toml, 'seed': seed, 'x': extra})}"


def _load(cache: Path | None, key: str):
    if cache is None:
        return None
    p = cache / f"{key}.json"
    try:
        return json.loads(p.read_text()) if p.is_file() else None
    except (OSError, ValueError):
        return None  # damaged: run it again


def _store(cache: Path | None, key: str, value) -> None:
    if cache is None:
        return
    cache.mkdir(parents=True, exist_ok=True)
    p = cache / f"{key}.json"
    tmp = p.with_name(f".{p.name}.tmp")
    tmp.write_text(json.dumps(value, default=float))
    tmp.replace(p)


def run_points(config, tasks: Sequence[tuple[Mapping[str, Any], int]], *, workers: int = 1, cache=None,
               runner: Callable | None = None) -> list[dict[str, Any]]:
    """:func:`alg1_point` for each (overrides, seed) of ``tasks``, in order; points found in ``cache`` (a folder)
    are not rerun, new ones are kept there.  ``workers`` processes; ``runner`` replaces :func:`alg1_point`
    (tests)."""
    cache = Path(cache) if cache is not None else None
    keys = [_key(config, o, s, "alg1") for o, s in tasks]
    out = [_load(cache, k) for k in keys]
    todo = [i for i, r in enumerate(out) if r is None]
    fn = runner or alg1_point
    args = [(config, dict(tasks[i][0]), int(tasks[i][1])) for i in todo]
    if workers <= 1 or len(args) <= 1:
        new = []
        for i, a in zip(todo, args):  # stored one by one: an interrupted serial study keeps what it ran
            new.append(fn(*a))
            _store(cache, keys[i], new[-1])
    else:
        new = map_processes(fn, args, min(workers, len(args)))
        for i, r in zip(todo, new):
            _store(cache, keys[i], r)
    for i, r in zip(todo, new):
        out[i] = r
    return out


def impact_threshold_scan(config, *, overrides: Mapping[str, Any] | None = None, lo_factor: float = 0.1,
                          hi_factor: float = 1.0, hi_max_factor: float = 3.0, ratio: float = IT_RATIO,
                          n_min: float = 20.0, seed: int = 0, workers: int = 1, per_round: int | None = None,
                          cache=None, runner: Callable | None = None) -> dict[str, Any]:
    """The impact threshold of the preset at its grain size, a quick scan (see the module docstring).

    Returns ``ustar_it`` (the bracket's upper end; NaN where no u* up to ``hi_max_factor`` u*_ft sustains
    saltation), ``ustar_it_lo``, ``ustar_ft`` (:func:`fluid_threshold_of`), ``law`` (its name), ``runs``
    [(u*, sustains, N, wall time)]
    and ``note`` (why a bracket is open).  Each round runs ``per_round`` (default ``workers``) u* at once.
    """
    over = {**dict(overrides or {}), **SPLASH_ONLY}
    cfg = load_saltation_config(config, over)
    u_ft = fluid_threshold_of(cfg, preset_diameter(cfg))
    law = fluid_law(cfg)

    def run(us):
        return run_points(config, [({**over, "flow.ustar": float(u)}, seed) for u in us], workers=workers,
                          cache=cache, runner=runner)

    search = Search(run, lambda r: sustains_or_grows(r, n_min, cfg.sampling.steady_tolerance))

    def result(ustar_it, ustar_it_lo, note):
        runs = [(float(u), ok, float(r["n_airborne"]), float(r.get("wall_time", math.nan)))
                for u, r, ok, *_ in search.runs]
        return {"ustar_it": ustar_it, "ustar_it_lo": ustar_it_lo, "ustar_ft": u_ft, "law": law, "runs": runs,
                "note": note}

    lo, hi = lo_factor * u_ft, hi_factor * u_ft
    v_lo, v_hi = search.test(lo, hi)
    lo, hi, v_hi = raise_top(search, lo, hi, v_hi, up=lambda h: h * 1.5, top=hi_max_factor * u_ft * (1 + 1e-9))
    if v_lo:
        return result(lo, math.nan, f"u* = {lo:.4g} m/s ({lo_factor:g} u*_ft) already sustains saltation: u*_it is "
                                    "below it")
    if not v_hi:
        return result(math.nan, hi, f"nothing up to {hi:.4g} m/s sustains saltation")
    lo, hi = cut(search, lo, hi, ratio=ratio, k=max(int(per_round or workers), 1))
    return result(hi, lo, "")


def flux_sweep(config, ustar_it: Mapping[float, float], *, overrides: Mapping[str, Any] | None = None,
               factors: Sequence[float] = USTAR_FACTORS, seed: int = 0, workers: int = 1, cache=None,
               runner: Callable | None = None) -> list[dict[str, Any]]:
    """Algorithm 1 at ``factors`` x u*_it(d) for each grain size of ``ustar_it`` (d / d_preset -> its impact
    threshold [m s-1]; the preset moved by :func:`grain_overrides`); one dict per run with ``d_factor``,
    ``ustar_factor`` and ``ustar_it_d`` (the threshold used).  A NaN threshold runs nothing."""
    over = dict(overrides or {})
    cfg = load_saltation_config(config, over or None)
    d0 = preset_diameter(cfg)
    tasks, meta = [], []
    for fd, u_it in ustar_it.items():
        if not math.isfinite(u_it):
            continue
        grain = {} if fd == 1.0 else grain_overrides(config, fd * d0)
        for fu in factors:
            tasks.append(({**over, **grain, "flow.ustar": float(fu * u_it)}, seed))
            meta.append({"d_factor": float(fd), "ustar_factor": float(fu), "ustar_it_d": float(u_it)})
    res = run_points(config, tasks, workers=workers, cache=cache, runner=runner)
    return [{**r, **m} for r, m in zip(res, meta)]


def des_point(config, overrides: Mapping[str, Any], *, seeds: int, family_cache=None, cache=None,
              iteration: Mapping[str, Any] | None = None, runner: Callable | None = None) -> dict[str, Any]:
    """The DES with feedback of the preset with ``overrides`` (turbulence off) over ``seeds`` seeds
    (:func:`trajdb.studies.des_preset.des_from_preset`): Q, mean N, u*_s and their standard errors, the wall
    time of the whole call (the family's iteration and build included) and of the family alone, whether the
    family's shape converged.  Kept in ``cache``: a rerun reads it (its wall times are those of the first run)."""
    over = {**dict(overrides), **TURBULENCE_OFF}
    key = _key(config, over, seeds, "des", dict(iteration or {}))
    cache = Path(cache) if cache is not None else None
    hit = _load(cache, key)
    if hit is not None:
        return hit
    if runner is not None:
        out = runner(config, over, seeds)
    else:
        from trajdb.studies.des_preset import des_from_preset

        t = time.perf_counter()
        ds = des_from_preset(config, overrides=over, seeds=seeds, root_seed=0, family_cache=family_cache,
                             progress=False, **dict(iteration or {}))
        wall = time.perf_counter() - t
        a = ds.attrs
        out = {"Q": float(a["Q"]), "Q_se": float(a.get("Q_se", math.nan)), "N": float(a["mean_N"]),
               "N_se": float(a.get("mean_N_se", math.nan)), "ustar_surface": float(a["ustar_surface"]),
               "steady": int(a["steady_state"]), "wall": wall, "wall_family": float(a["wall_family_s"]),
               "family_reused": int(a["family_reused"]), "converged": int(a["shape_converged"]),
               "iterations": int(a["shape_iterations"]), "seeds": int(seeds)}
    _store(cache, key, out)
    return out


def compare_paths(config, ustars: Sequence[float], *, overrides: Mapping[str, Any] | None = None, seeds: int = 3,
                  workers: int = 1, cache=None, family_cache=None, iteration: Mapping[str, Any] | None = None,
                  runner: Callable | None = None, des_runner: Callable | None = None) -> list[dict[str, Any]]:
    """The DES with feedback against Algorithm 1 at each u* of ``ustars`` (the preset's d), both with turbulence
    off, ``seeds`` seeds each (Algorithm 1: seeds 0..seeds-1; the DES: ``SeedSequence(0).spawn(seeds)``): one
    dict per u* with both paths' means and standard errors, the ratios DES / Algorithm 1 of Q and N with their
    standard errors, whether each is within :data:`RATIO_TARGET` and the wall times (Algorithm 1: the sum over
    its seeds; the DES: the whole call, its family included)."""
    over = {**dict(overrides or {}), **TURBULENCE_OFF}
    tasks = [({**over, "flow.ustar": float(u)}, s) for u in ustars for s in range(seeds)]
    alg = run_points(config, tasks, workers=workers, cache=cache, runner=runner)
    rows = []
    for i, u in enumerate(ustars):
        a = alg[i * seeds:(i + 1) * seeds]
        q, q_se = mean_se([r["Q"] for r in a])
        n, n_se = mean_se([r["n_airborne"] for r in a])
        d = des_point(config, {**over, "flow.ustar": float(u)}, seeds=seeds, family_cache=family_cache, cache=cache,
                      iteration=iteration, runner=des_runner)
        rq, rq_se = ratio_se(d["Q"], d["Q_se"], q, q_se)
        rn, rn_se = ratio_se(d["N"], d["N_se"], n, n_se)
        rows.append({"ustar": float(u), "Q_alg1": q, "Q_alg1_se": q_se, "N_alg1": n, "N_alg1_se": n_se,
                     "ustar_surface_alg1": mean_se([r["ustar_surface"] for r in a])[0],
                     "steady_alg1": int(all(r["steady_state"] == 1 for r in a)),
                     "wall_alg1": float(sum(r["wall_time"] for r in a)),
                     "Q_des": d["Q"], "Q_des_se": d["Q_se"], "N_des": d["N"], "N_des_se": d["N_se"],
                     "ustar_surface_des": d["ustar_surface"], "steady_des": d["steady"], "wall_des": d["wall"],
                     "wall_family": d["wall_family"], "family_converged": d["converged"],
                     "family_iterations": d["iterations"], "Q_ratio": rq, "Q_ratio_se": rq_se, "N_ratio": rn,
                     "N_ratio_se": rn_se, "Q_met": int(abs(rq - 1.0) <= RATIO_TARGET),
                     "N_met": int(abs(rn - 1.0) <= RATIO_TARGET), "seeds": int(seeds)})
    return rows
