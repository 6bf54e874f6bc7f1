"""The emergent impact threshold of an Algorithm 1 preset against the fluid threshold and measured thresholds.

:func:`threshold_table` gives, per grain diameter d, the fluid threshold
u*_ft (the law of the setup's ``entrainment.onset``, :func:`fluid_law`: Shao &
Lu, Eq. 1.3, for the Earth presets, Iversen & White 1982 for Mars, Titan and
Venus (:mod:`trajdb.fluid_thresholds`); Bagnold, Eq. 1.2, for reference; all
with the setup's :class:`~trajdb.physics.Physics`, so another planet's setup
reuses it as it is), the model's impact threshold
u*_it, their ratio, tau_it = rho_a u*_it^2 and, where a measured site has
this grain size (:func:`measured_thresholds`), the measured values and the
ratios model / measured.

Protocol of u*_it (the lowest u* at which saltation, once started, sustains
itself by splash):

* the preset moved to d by :func:`~trajdb.studies.flux.preset_for_diameter`
  (nothing refitted), every other setting as it is, except fluid
  entrainment, switched off (``entrainment.P = 0``, :data:`SPLASH_ONLY`):
  only impacts can keep grains in the air.  Below u*_ft this changes
  nothing, since the preset's onset gate lifts no grain while the surface
  stress is below u*_ft; above it, it keeps the wind from refilling a
  dying population, so the bracket may reach above u*_ft too;
* saltation is started by the preset's ``initial.n0`` grains released from
  rest at random heights: falling through the wind they hit the bed at
  speeds of saltating grains and splash;
* a run *sustains* saltation when it ends steady with at least ``n_min``
  grains airborne over its sampling window
  (:func:`~trajdb.studies.flux.sustains`); bisection (the steps of
  :mod:`trajdb.studies.threshold_search`) between
  ``lo_factor`` u*_ft (must not sustain) and ``hi_factor`` u*_ft (must) to
  ``tol`` (:func:`~trajdb.studies.flux.impact_threshold`); u*_it is the
  upper end of the last bracket;
* checks at the last bracket [lo, hi]: both ends rerun with another seed and
  with a run twice as long (sampling window twice as long too); the bracket
  *holds* when every rerun agrees (hi sustains, lo does not).  A second
  estimate that does not use n_min: the airborne count of the sustaining runs
  fitted as N = c (u*^2 - u*_0^2) (N falls continuously to 0 at u*_0).

Near the threshold the verdict of one run in the thesis's 5 cm box is noisy
(figures/thresholds/: the bracket's ends change verdict with the seed or the
run length at most sizes), so a bisected u*_it carries about +-0.025 m/s
beyond ``tol``; u*_0 moved by at most 0.027 m/s between seeds and run lengths.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np
import xarray as xr

from trajdb.checks import check_scalar
from trajdb.cluster import map_processes
from trajdb.fluid_thresholds import FLUID_THRESHOLD_LAWS, fluid_threshold
from trajdb.measurements import site_thresholds
from trajdb.physics import threshold_bagnold
from trajdb.setup import load_saltation_config
from trajdb.studies.flux import impact_threshold, preset_for_diameter, run_cases, sustains
from trajdb.studies.threshold_search import fit_u0

__all__ = ["SPLASH_ONLY", "TABLE_VARIABLES", "measured_thresholds", "diameter_threshold", "threshold_table",
           "fluid_law", "fit_zero"]

#: Overrides of every threshold run: no fluid entrainment, so only splash sustains saltation.
SPLASH_ONLY = {"entrainment.P": 0.0}

#: The columns of :func:`threshold_table`: name -> (units, long name).
TABLE_VARIABLES = {
    "ustar_ft": ("m s-1", "fluid threshold of the setup's onset law (Shao & Lu Eq. 1.3 unless the setup names "
                          "another) with the setup's physics"),
    "ustar_ft_bagnold": ("m s-1", "fluid threshold, Bagnold Eq. (1.2) (reference only)"),
    "ustar_it": ("m s-1", "model impact threshold: upper end of the last bisection bracket"),
    "ustar_it_lo": ("m s-1", "lower end of the last bisection bracket (does not sustain saltation)"),
    "ratio_it_ft": ("1", "u*_it / u*_ft (the setup's onset law)"),
    "tau_it": ("Pa", "model impact-threshold stress rho_a u*_it^2"),
    "tau_ft": ("Pa", "fluid-threshold stress rho_a u*_ft^2 (Shao & Lu)"),
    "n_airborne_it": ("1", "mean airborne grains of the run at u*_it"),
    "ustar_it_fit": ("m s-1", "u*_0 of N = c (u*^2 - u*_0^2) fitted to the sustaining runs (no n_min)"),
    "bracket_holds": ("1", "1 if the bracket's ends gave the same verdict with the check seed and the long runs"),
    "hi_sustains_seed2": ("1", "u*_it sustains saltation with the check seed"),
    "lo_sustains_seed2": ("1", "u*_it_lo sustains saltation with the check seed"),
    "hi_sustains_long": ("1", "u*_it sustains saltation in the run twice as long"),
    "lo_sustains_long": ("1", "u*_it_lo sustains saltation in the run twice as long"),
    "n_airborne_it_seed2": ("1", "mean airborne grains at u*_it, check seed"),
    "n_airborne_it_long": ("1", "mean airborne grains at u*_it, run twice as long"),
    "n_runs": ("1", "Algorithm 1 runs of this diameter (bracket search, bisection and checks)"),
    "wall_time": ("s", "wall-clock time of this diameter's runs"),
    # measured, where a site has this grain size (NaN elsewhere)
    "tau_it_measured": ("Pa", "measured impact-threshold stress (Martin & Kok threshold study)"),
    "tau_it_measured_se": ("Pa", "its standard error"),
    "tau_ft_measured": ("Pa", "measured fluid-threshold stress (Martin & Kok threshold study)"),
    "tau_ft_measured_se": ("Pa", "its standard error"),
    "ratio_measured": ("1", "measured u*_it / u*_ft (Martin & Kok threshold study)"),
    "ratio_measured_se": ("1", "its standard error"),
    "tau_it_site_fit": ("Pa", "impact-threshold stress of the site's flux-law fit"),
    "ustar_it_site_fit": ("m s-1", "impact-threshold u* of the site's flux-law fit"),
    "rho_air_site": ("kg m-3", "air density of the site: tau_it_site_fit / ustar_it_site_fit^2"),
    "tau_it_over_measured": ("1", "tau_it (model) / tau_it_measured"),
    "tau_it_over_site_fit": ("1", "tau_it (model) / tau_it_site_fit"),
    "ustar_it_over_site_fit": ("1", "u*_it (model) / ustar_it_site_fit"),
}
_STRINGS = ("site", "site_source", "note")
#: The columns of a diameter's own runs.
_MODEL = [k for k in TABLE_VARIABLES if k.endswith(("_seed2", "_long")) or k in (
    "ustar_it", "ustar_it_lo", "ratio_it_ft", "tau_it", "n_airborne_it", "ustar_it_fit", "bracket_holds", "n_runs")]


def measured_thresholds(path=None) -> list[dict[str, Any]]:
    """The field sites of the measurements file with measured thresholds, one dict per site
    (:func:`trajdb.measurements.site_thresholds`).  Validation data only: nothing here is fitted."""
    return site_thresholds(path)


def fluid_law(cfg) -> str:
    """The fluid-threshold law of a loaded setup: its ``entrainment.onset`` if that names a law, else "shao_lu"."""
    onset = getattr(getattr(cfg, "entrainment", None), "onset", "none")
    return onset if onset in FLUID_THRESHOLD_LAWS else "shao_lu"


def fit_zero(runs: Sequence[tuple[float, Mapping]], n_min: float) -> float:
    """u*_0 of N = c (u*^2 - u*_0^2) (:func:`~trajdb.studies.threshold_search.fit_u0`) over the sustaining runs
    (nan with fewer than 2)."""
    return fit_u0([(u, s["n_airborne"]) for u, s in runs if sustains(s, n_min)])


def diameter_threshold(config, d: float, *, lo_factor: float = 0.4, hi_factor: float = 1.0,
                       hi_max_factor: float = 2.0, tol: float = 0.005, seed: int = 0, check_seed: int = 1,
                       n_min: float = 20.0, overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The model columns of :data:`TABLE_VARIABLES` at diameter ``d`` [m] (the protocol of the module docstring).

    A ``hi_factor`` u*_ft that does not sustain saltation is raised by 25 % steps up to ``hi_max_factor``
    u*_ft; where no bracket is found (``lo_factor`` u*_ft sustains it, or nothing up to ``hi_max_factor``
    u*_ft does) the model columns are NaN and ``note`` says why.
    """
    import time

    t = time.perf_counter()
    over = {**dict(overrides or {}), **preset_for_diameter(config, d), **SPLASH_ONLY}
    cfg = load_saltation_config(config, over)
    u_ft = float(fluid_threshold(fluid_law(cfg), d, cfg.physics))
    base = {"ustar_ft": u_ft, "ustar_ft_bagnold": float(threshold_bagnold(d, physics=cfg.physics)),
            "tau_ft": cfg.physics.rho_air * u_ft ** 2}
    try:
        u_it, runs = impact_threshold(config, lo_factor * u_ft, hi_factor * u_ft, tol=tol, seed=seed,
                                      overrides=over, n_min=n_min, hi_max=hi_max_factor * u_ft * (1 + 1e-9))
    except ValueError as exc:
        return {**{k: math.nan for k in _MODEL}, **base, "note": f"no bracket: {exc}",
                "wall_time": time.perf_counter() - t}
    lo = max(u for u, s in runs if not sustains(s, n_min) and u < u_it)
    at_it = next(s for u, s in runs if u == u_it)
    longer = {"time.t_final": 2.0 * cfg.time.t_final, "sampling.t_start": 2.0 * cfg.sampling.t_start}
    s2 = run_cases(config, [{**over, "flow.ustar": u_it}, {**over, "flow.ustar": lo}], check_seed, 1, False)
    sl = run_cases(config, [{**over, **longer, "flow.ustar": u_it}, {**over, **longer, "flow.ustar": lo}], seed, 1,
                   False)
    checks = [sustains(s, n_min) for s in (*s2, *sl)]
    rho = cfg.physics.rho_air
    return {**base, "note": "", "ustar_it": u_it, "ustar_it_lo": lo, "ratio_it_ft": u_it / u_ft,
            "tau_it": rho * u_it ** 2, "n_airborne_it": at_it["n_airborne"], "ustar_it_fit": fit_zero(runs, n_min),
            "bracket_holds": int(checks == [True, False, True, False]),
            "hi_sustains_seed2": int(checks[0]), "lo_sustains_seed2": int(checks[1]),
            "hi_sustains_long": int(checks[2]), "lo_sustains_long": int(checks[3]),
            "n_airborne_it_seed2": s2[0]["n_airborne"], "n_airborne_it_long": sl[0]["n_airborne"],
            "n_runs": len(runs) + 4, "wall_time": time.perf_counter() - t}


def _site_columns(row: Mapping[str, Any] | None, model: Mapping[str, Any]) -> dict[str, Any]:
    g = (row or {}).get
    nan = math.nan
    out = {k: float(g(k, nan)) for k in ("tau_ft", "tau_ft_se", "ratio", "ratio_se")}
    out = {("tau_ft_measured" + k[6:] if k.startswith("tau_ft") else "ratio_measured" + k[5:]): v
           for k, v in out.items()}
    out["tau_it_measured"], out["tau_it_measured_se"] = float(g("tau_it", nan)), float(g("tau_it_se", nan))
    out["tau_it_site_fit"], out["ustar_it_site_fit"] = float(g("tau_it_site_fit", nan)), float(g("ustar_it_site_fit",
                                                                                                   nan))
    out["rho_air_site"] = out["tau_it_site_fit"] / out["ustar_it_site_fit"] ** 2
    out["tau_it_over_measured"] = model["tau_it"] / out["tau_it_measured"]
    out["tau_it_over_site_fit"] = model["tau_it"] / out["tau_it_site_fit"]
    out["ustar_it_over_site_fit"] = model["ustar_it"] / out["ustar_it_site_fit"]
    out["site"], out["site_source"] = str(g("site", "")), str(g("source", ""))
    return out


def threshold_table(config, diameters: Sequence[float], *, sites: Sequence[Mapping[str, Any]] = (),
                    lo_factor: float = 0.4, hi_factor: float = 1.0, hi_max_factor: float = 2.0,
                    tol: float = 0.005, seed: int = 0, check_seed: int = 1, n_min: float = 20.0,
                    overrides: Mapping[str, Any] | None = None,
                    workers: int = 1, progress: bool = False) -> xr.Dataset:
    """The thresholds of the module docstring over ``diameter`` [m], one bisection per diameter.

    ``sites``: measured sites (:func:`measured_thresholds`); a site whose ``d`` equals a diameter (within
    0.1 %) fills that diameter's measured columns.  Diameters run in ``workers`` processes.  Every input is
    checked before any run.
    """
    d = np.asarray(diameters, float)
    if d.ndim != 1 or d.size == 0:
        raise ValueError(f"diameters: need a non-empty list of diameters [m], got {diameters!r}")
    for x in d:
        check_scalar("diameter", x, 0.0, math.inf, lo_open=True, units="m")
    check_scalar("lo_factor", lo_factor, 0.0, hi_factor, lo_open=True, hi_open=True, units="1")
    check_scalar("hi_factor", hi_factor, lo_factor, math.inf, lo_open=True, units="1")
    check_scalar("hi_max_factor", hi_max_factor, hi_factor, math.inf, units="1")
    check_scalar("tol", tol, 0.0, math.inf, lo_open=True, units="m s-1")
    check_scalar("n_min", n_min, 0.0, math.inf, lo_open=True, units="1")
    cfg = load_saltation_config(config, {**dict(overrides or {}), **SPLASH_ONLY})  # a bad preset fails here
    from tqdm.auto import tqdm

    args = [(config, float(x), lo_factor, hi_factor, hi_max_factor, tol, seed, check_seed, n_min, overrides)
            for x in d]
    bar = tqdm(total=d.size, unit="diameter", desc="impact thresholds", disable=not progress)
    try:
        if workers <= 1 or d.size == 1:
            models = []
            for a in args:
                models.append(_one(*a))
                bar.update(1)
        else:
            models = map_processes(_one, args, min(workers, d.size), on_done=lambda: bar.update(1))
    finally:
        bar.close()
    rows = []
    for x, m in zip(d, models):
        site = next((s for s in sites if math.isclose(float(s["d"]), x, rel_tol=1e-3)), None)
        rows.append({**m, **_site_columns(site, m)})
    data = {k: ("diameter", np.array([r[k] for r in rows], float), {"units": u, "long_name": ln})
            for k, (u, ln) in TABLE_VARIABLES.items()}
    for k in _STRINGS:
        data[k] = ("diameter", np.array([r[k] for r in rows], dtype=object).astype(str), {"long_name": k})
    ds = xr.Dataset(data, coords={"diameter": ("diameter", d, {"units": "m", "long_name": "grain diameter"})})
    ds.attrs.update({"setup_name": cfg.name, "setup_toml": cfg.toml, "seed": int(seed), "check_seed": int(check_seed),
                     "tol": float(tol), "n_min": float(n_min), "lo_factor": float(lo_factor),
                     "hi_factor": float(hi_factor), "hi_max_factor": float(hi_max_factor),
                     "rho_air": float(cfg.physics.rho_air), "fluid_law": fluid_law(cfg),
                     "protocol": "splash only (entrainment.P = 0), started by initial.n0 grains released from rest; "
                                 "sustains = steady with >= n_min airborne; bisection on u*",
                     "workers": int(workers)})
    return ds


def _one(config, d, lo_factor, hi_factor, hi_max_factor, tol, seed, check_seed, n_min, overrides):
    return diameter_threshold(config, d, lo_factor=lo_factor, hi_factor=hi_factor, hi_max_factor=hi_max_factor,
                              tol=tol, seed=seed, check_seed=check_seed, n_min=n_min, overrides=overrides)
