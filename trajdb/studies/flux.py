"""Q(u*) studies with Algorithm 1: u* sweeps, the model's impact threshold, and the grain-size scaling of a preset.

* :func:`ustar_sweep`: one Algorithm 1 run per u* (in worker processes if
  asked), summarised over ``ustar``: Q, zq, u*_s, near-bed grain speed,
  saltation height, steady state, wall time, and the profiles q(z), u(z);
* :func:`impact_threshold`: the lowest u* at which the model sustains
  saltation (bisection; a run *sustains* it when it ends in a steady state
  with grains still hopping), the model's u*_it, composed of the steps of
  :mod:`trajdb.studies.threshold_search`;
* :func:`run_once`: one Algorithm 1 run summarised (every study's run: the
  sweeps here, the threshold ladders, the planets' transport points);
* :func:`preset_for_diameter`: the overrides that move a preset to another
  grain size without refitting anything (bed diameter d, roughness z0 = d/30
  of Eq. 1.15 with k_s = d, and lifted-grain energies scaled by d^3 so they
  leave at the same speeds).
"""

from __future__ import annotations

import logging
import math
import time
from typing import Any, Mapping, Sequence

import numpy as np
import xarray as xr

from trajdb.cluster import map_processes
from trajdb.instruments import Operator, apply_operator
from trajdb.physics import particle_mass
from trajdb.setup import load_saltation_config
from trajdb.studies.threshold_search import Search, bisect, raise_top, sustains

__all__ = ["ustar_sweep", "impact_threshold", "sustains", "preset_for_diameter", "preset_diameter", "run_summary",
           "run_once", "batch_mean_se", "mean_se", "ratio_se", "path_ratios", "run_cases", "window_halves", "layer_zq",
           "hop_length", "SUMMARY_VARIABLES",
           "PROFILE_VARIABLES", "ZQ_SHARE"]

logger = logging.getLogger(__name__)

#: Summary of one run: name -> (units, long name)
SUMMARY_VARIABLES = {
    "Q": ("kg m-1 s-1", "total horizontal mass flux of all airborne grains (Q_total of the run)"),
    "Q_profile": ("kg m-1 s-1", "integral of the sampled q(z) up to sampling.z_max"),
    "zq": ("m", "e-folding height of q(z), single fit of ln q below 10 cm weighted by q (no experiment's fit: "
                "see trajdb.instruments)"),
    "ustar_surface": ("m s-1", "surface friction velocity u*_s over the sampling window"),
    "grain_speed_near_bed": ("m s-1", "mean horizontal grain speed in the lowest sampled slice"),
    "saltation_height": ("m", "height below which half of Q flows"),
    "steady_state": ("1", "1 if the run reached a steady state"),
    "n_airborne": ("1", "mean number of airborne grains over the sampling window"),
    "n_wind": ("1", "grains lifted by the wind over the sampling window"),
    "wall_time": ("s", "wall-clock time of the run"),
}


#: Profiles over the sampling slices z a run summary carries besides q(z) (variables of the run's Dataset).
PROFILE_VARIABLES = ("concentration", "vx_mean", "vx_std", "n_grains_sampled", "wind_speed")
#: Share of the sampled flux below the top of the zq fit of :func:`layer_zq`.
ZQ_SHARE = 0.9


def preset_diameter(cfg) -> float:
    """The bed's grain diameter of a loaded setup [m] (the middle of its bounds)."""
    lo, hi = cfg.bed.bounds()
    return 0.5 * (lo + hi)


def preset_for_diameter(config, d: float) -> dict[str, Any]:
    """Overrides that move an Algorithm 1 preset to grains of diameter ``d`` [m] (monodisperse bed).

    The bed (``impact.diameters``) becomes a Dirac at d; z0 = d / 30 (Eq. 1.15,
    k_s = d) when the preset's z0 is d_preset / 30; the lifted grains' energy
    range is scaled by (d / d_preset)^3, i.e. they leave at the same speeds.
    Nothing else changes (no parameter is refitted).
    """
    cfg = load_saltation_config(config)
    d0 = preset_diameter(cfg)
    s = (d / d0) ** 3
    over = {"impact.diameters.model": "dirac", "impact.diameters.d": float(d),
            "entrainment.e1": [cfg.entrainment.e1[0] * s, cfg.entrainment.e1[1] * s]}
    if math.isclose(cfg.flow.z0, d0 / 30.0, rel_tol=0.01):
        over["flow.z0"] = float(d) / 30.0
    return over


def run_summary(ds: xr.Dataset) -> dict[str, Any]:
    """The numbers of :data:`SUMMARY_VARIABLES` and the profiles of one Algorithm 1 Dataset."""
    t0 = float(ds.attrs.get("sampling_t_start", np.nan))
    win = ds.time.values >= (t0 if np.isfinite(t0) else ds.time.values[-1] / 2)
    out = {k: float(ds.attrs.get(k, np.nan)) for k in ("zq", "ustar_surface", "grain_speed_near_bed",
                                                       "saltation_height")}
    out["Q"] = float(ds.attrs["Q_total"])
    out["Q_profile"] = float(ds.attrs["Q"])
    out["steady_state"] = int(ds.attrs["steady_state"])
    out["stop_reason"] = str(ds.attrs["stop_reason"])
    out["n_airborne"] = float(ds.n_airborne.values[win].mean())
    out["n_wind"] = float(ds.n_wind.values[win].sum())
    out["wall_time"] = float(ds.attrs.get("wall_time_s", np.nan))
    out["z"] = ds.z.values
    out["mass_flux"] = ds.mass_flux.values
    for k in PROFILE_VARIABLES:  # the profiles q(z) = rho_s phi(z) <vx>(z) is made of, and the wind beside them
        out[k] = ds[k].values
    out["level"] = ds.level.values if "level" in ds else None
    out["wind_level"] = ds.wind_level.values if "wind_level" in ds else None
    out["tau_p"] = ds.tau_p.values if "tau_p" in ds else None
    return out


def window_halves(ds, t_start: float) -> tuple[float, float]:
    """Mean airborne count of an Algorithm 1 run over the first and the second half of its statistics window
    (from ``t_start`` [s]); NaN for a window of one sample (the numbers
    :func:`~trajdb.studies.threshold_search.sustains_saltation` judges)."""
    n = ds.n_airborne.values[ds.time.values >= t_start]
    h = n.size // 2
    return (float(n[:h].mean()), float(n[h:].mean())) if h else (math.nan, math.nan)


def hop_length(ds, cfg) -> float:
    """Mean hop length [m] of an Algorithm 1 run: Q_total / (m x impacts per bed area and time) over the sampling
    window.  Q_total is the time mean of sum(m vx) / A, i.e. sum over hops of m x_hop / (A T); the impacts counted
    are every grain-bed impact of the window (rebounds and deposits: one per hop), so for a bed of one diameter
    the ratio is the mean x_hop of the window's hops (hops that straddle the window's ends aside)."""
    t0 = cfg.sampling.t_start
    win = ds.time.values >= t0
    n_imp = float(ds.n_impacts.values[win].sum()) if "n_impacts" in ds else math.nan
    T = float(win.sum()) * float(ds.attrs.get("dt_s", cfg.time.dt))
    m = float(particle_mass(np.array([preset_diameter(cfg)]), cfg.physics)[0])
    if not n_imp > 0:
        return math.nan
    return float(ds.attrs["Q_total"]) * cfg.box.lx * cfg.box.ly * T / (m * n_imp)


def layer_zq(z, q) -> tuple[float, float]:
    """zq [m] and its standard error: ln q fitted on z by :func:`trajdb.instruments.apply_operator` over a span
    from the bed to the height below which :data:`ZQ_SHARE` of the sampled flux flows (no experiment's span: the
    planets' layers differ by an order of magnitude in height).  (nan, nan) where fewer than three slices."""
    z, q = np.asarray(z, float), np.nan_to_num(np.asarray(q, float))
    if q.sum() <= 0:
        return math.nan, math.nan
    dz = float(z[1] - z[0])
    k = int(np.searchsorted(np.cumsum(q) / q.sum(), ZQ_SHARE))
    top = float(z[min(max(k, 2), z.size - 1)] + dz / 2)
    op = Operator(name=f"span 0-{top * 100:.3g} cm", dataset="model", sampling="span", heights=(0.0, top),
                  Q_method="fit", source="trajdb.studies.flux.layer_zq",
                  assumption=f"span from the bed to the height holding {ZQ_SHARE:.0%} of the sampled flux")
    try:
        r = apply_operator(op, z, q)
    except ValueError:
        return math.nan, math.nan
    return float(r.zq), float(r.zq_se)


#: Batches of a window for :func:`batch_mean_se` (a 3 s window: 0.3 s each).
N_BATCHES = 10


def batch_mean_se(x, n_batches: int = N_BATCHES) -> float:
    """Standard error of the mean of the series ``x`` by batch means: std of the means of ``n_batches``
    consecutive equal batches (ddof 1) / sqrt(n_batches); NaN for fewer than 2 values a batch (measured against
    the number of batches: :mod:`trajdb.studies.flux_map_tasks`)."""
    x = np.asarray(x, float)
    m = x.size // int(n_batches)
    if n_batches < 2 or m < 2:
        return float("nan")
    means = x[: m * n_batches].reshape(n_batches, m).mean(axis=1)
    return float(means.std(ddof=1) / np.sqrt(n_batches))


def mean_se(v) -> tuple[float, float]:
    """(mean, standard error of the mean) of the finite values of ``v`` over seeds (ddof 1); NaN where there
    are none, the error NaN for one value."""
    v = np.asarray(v, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return math.nan, math.nan
    return float(v.mean()), (float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else math.nan)


def ratio_se(a: float, a_se: float, b: float, b_se: float) -> tuple[float, float]:
    """a / b and its standard error from the two independent standard errors (first order); the error NaN
    where a or b is 0."""
    r = a / b
    return r, (abs(r) * math.sqrt((a_se / a) ** 2 + (b_se / b) ** 2) if a and b else math.nan)


def path_ratios(row: dict, keys=("Q", "N")) -> dict:
    """``row[k + "_ratio"]`` and ``row[k + "_ratio_se"]`` for each k of ``keys``: the fast path's mean over seeds
    (``row[k + "_des"]``) over Algorithm 1's (``row[k + "_alg1"]``), :func:`mean_se` and :func:`ratio_se`."""
    for k in keys:
        a, sa = mean_se(row[f"{k}_des"])
        b, sb = mean_se(row[f"{k}_alg1"])
        row[f"{k}_ratio"], row[f"{k}_ratio_se"] = ratio_se(a, sa, b, sb)
    return row


def run_once(config, overrides: Mapping[str, Any] | None, seed: int) -> dict[str, Any]:
    """One Algorithm 1 run summarised (the one home of it): :func:`run_summary` (numbers and profiles); the mean
    airborne count of each half of the statistics window (``n_first``, ``n_second``: :func:`window_halves`), the
    setup's ``steady_tolerance`` (``tolerance``), ``box_fits_flight`` and ``lid_share`` (the run's
    ``lid_flight_share``); zq of :func:`layer_zq` (``zq_layer``, ``zq_layer_se``) and :func:`hop_length`;
    ``seed``, ``ustar``, ``d`` (:func:`preset_diameter`) and ``call_wall_time`` [s] (the whole run's call;
    ``wall_time`` is the run's own steps); ``Q_se``, ``n_airborne_se``: batch-mean errors (:func:`batch_mean_se`)
    of Q and of the mean airborne count over the window."""
    from trajdb.simulate.saltation import run_saltation

    cfg = load_saltation_config(config, overrides)
    t = time.perf_counter()
    ds = run_saltation(cfg, seed=seed, progress=False)
    wall = time.perf_counter() - t
    ds.attrs["sampling_t_start"] = cfg.sampling.t_start
    s = run_summary(ds)
    s["n_first"], s["n_second"] = window_halves(ds, cfg.sampling.t_start)
    s["tolerance"] = float(cfg.sampling.steady_tolerance)
    s["box_fits_flight"] = int(ds.attrs.get("box_fits_flight", 1))
    s["lid_share"] = float(ds.attrs.get("lid_flight_share", math.nan))
    s["zq_layer"], s["zq_layer_se"] = layer_zq(s["z"], s["mass_flux"])
    win = ds.time.values >= cfg.sampling.t_start - 0.5 * cfg.time.dt  # Monte Carlo errors of the window means
    s["Q_se"], s["n_airborne_se"] = (batch_mean_se(ds[k].values[win]) for k in ("flux_total", "n_airborne"))
    s["hop_length"] = hop_length(ds, cfg)
    s.update({"seed": int(seed), "ustar": float(cfg.flow.ustar), "d": preset_diameter(cfg), "call_wall_time": wall})
    return s


#: The run of :func:`run_cases` (a name of its own: tests stand in for it).
_one_run = run_once


def run_cases(config, cases: Sequence[Mapping[str, Any]], seed: int, workers: int, progress: bool) -> list:
    """One Algorithm 1 run per overrides mapping of ``cases`` (worker processes if ``workers > 1``); summaries in order."""
    from tqdm.auto import tqdm

    bar = tqdm(total=len(cases), unit="run", desc="Algorithm 1 runs", disable=not progress)
    try:
        if workers <= 1 or len(cases) <= 1:
            out = []
            for c in cases:
                out.append(_one_run(config, dict(c), seed))
                bar.update(1)
            return out
        return map_processes(_one_run, [(config, dict(c), seed) for c in cases], min(workers, len(cases)),
                             on_done=lambda: bar.update(1))
    finally:
        bar.close()


def ustar_sweep(config, ustars, *, seed: int = 0, workers: int = 1, overrides: Mapping[str, Any] | None = None,
                progress: bool = True) -> xr.Dataset:
    """Algorithm 1 at each u* of ``ustars`` [m s-1] (same seed), summarised over ``ustar``.

    Returns a Dataset with the variables of :data:`SUMMARY_VARIABLES`,
    ``stop_reason``, and the profiles ``mass_flux`` (ustar, z) and, with
    feedback, ``wind_level`` and ``tau_p`` (ustar, level).
    """
    cfg = load_saltation_config(config, overrides)
    ustars = np.asarray(ustars, float)
    t = time.perf_counter()
    cases = [{**dict(overrides or {}), "flow.ustar": float(u)} for u in ustars]
    runs = run_cases(config, cases, seed, workers, progress)
    data = {k: ("ustar", np.array([r[k] for r in runs], float), {"units": u, "long_name": ln})
            for k, (u, ln) in SUMMARY_VARIABLES.items()}
    data["stop_reason"] = ("ustar", np.array([r["stop_reason"] for r in runs]), {"long_name": "why the run stopped"})
    data["mass_flux"] = (("ustar", "z"), np.stack([r["mass_flux"] for r in runs]),
                         {"units": "kg m-2 s-1", "long_name": "horizontal mass flux q(z)"})
    coords = {"ustar": ("ustar", ustars, {"units": "m s-1", "long_name": "shear velocity u*"}),
              "z": ("z", runs[0]["z"], {"units": "m", "long_name": "height of the slice centre"})}
    if runs[0]["level"] is not None:
        coords["level"] = ("level", runs[0]["level"], {"units": "m", "long_name": "height of the stress level"})
        data["wind_level"] = (("ustar", "level"), np.stack([r["wind_level"] for r in runs]),
                              {"units": "m s-1", "long_name": "mean wind speed with the grains' feedback"})
        data["tau_p"] = (("ustar", "level"), np.stack([r["tau_p"] for r in runs]),
                         {"units": "Pa", "long_name": "grain-borne shear stress"})
    ds = xr.Dataset(data, coords=coords)
    ds.attrs.update({"setup_name": cfg.name, "setup_toml": cfg.toml, "seed": int(seed),
                     "sweep_wall_time_s": time.perf_counter() - t, "workers": int(workers)})
    return ds


def impact_threshold(config, lo: float, hi: float, *, tol: float = 0.01, seed: int = 0,
                     overrides: Mapping[str, Any] | None = None, n_min: float = 20.0, workers: int = 1,
                     progress: bool = False, hi_max: float | None = None,
                     expand: float = 1.25) -> tuple[float, list[tuple[float, dict]]]:
    """The model's impact threshold u*_it [m s-1]: the lowest u* in [lo, hi] that sustains saltation.

    Bisection to ``tol``: a run sustains saltation when it ends in a steady
    state with at least ``n_min`` grains airborne on average over its
    sampling window.  ``hi`` must sustain it and ``lo`` must not (checked).
    With ``hi_max``, a ``hi`` that does not sustain it is raised by the factor
    ``expand`` (the failed one becoming ``lo``) until one does, up to ``hi_max``.
    Returns (u*_it, [(u*, summary), ...] of every run).
    """
    over = dict(overrides or {})

    def run(us):
        return run_cases(config, [{**over, "flow.ustar": float(u)} for u in us], seed, workers,
                         progress and len(us) > 1)

    search = Search(run, lambda s: sustains(s, n_min))
    v_lo, v_hi = search.test(lo, hi)
    if hi_max is not None and not v_lo:
        lo, hi, v_hi = raise_top(search, lo, hi, v_hi, up=lambda h: h * expand, top=hi_max)
    if v_lo or not v_hi:
        raise ValueError(f"impact_threshold: u* = {lo} must not sustain saltation and u* = {hi} must "
                         f"(got {v_lo} and {v_hi})")
    lo, hi = bisect(search, lo, hi, tol)
    return hi, [(u, s) for u, s, *_ in search.runs]
