"""Thresholds per planet: the fluid law's u*_ft(d) and the impact threshold that emerges from Algorithm 1.

The presets ``planets/earth``, ``planets/mars``, ``planets/titan`` and
``planets/venus`` (pipelines/planets/; nothing refitted per planet) over
grain diameters d.  Per (planet, d):

* u*_ft: the preset's onset law (:func:`trajdb.studies.thresholds.fluid_law`:
  Shao & Lu on Earth, Iversen & White 1982 elsewhere), with Shao & Lu's and
  Iversen & White's beside it;
* the emergent impact threshold, by the protocol of
  :mod:`trajdb.studies.thresholds` (the preset moved to d by
  :func:`grain_overrides`, the splash kept in grain units, nothing refitted;
  splash only, started by ``initial.n0`` grains released from rest), with two
  changes.  The verdict (:func:`sustains_saltation`): a run *sustains*
  saltation when its airborne count does not decay over the statistics
  window: mean of its second half >= n_min and >= (1 - steady_tolerance) times
  that of its first half; a run stopped by the particle cap (growing past
  ``run.max_particles``) sustains it too.  (The Earth study's "steady with >=
  n_min airborne" judged slowly growing Titan and Mars layers of 100-4000
  grains as not sustained.)  And the cheaper ladder of :func:`impact_ladder`:
  runs at u* = f u*_ft, f stepped down by ``step`` from ``start`` while saltation
  sustains itself (up by 1/step while it does not), one more run at the
  bracket's geometric middle; the bracket [lo, hi], and u*_0 of N = c (u*^2 -
  u*_0^2) fitted to the runs that sustain a steady layer (not capped, halves
  within the tolerance) up to :data:`FIT_REACH` times the bracket's upper end
  (:func:`~trajdb.studies.threshold_search.fit_u0`; it does not use n_min), with
  up to two more runs above the bracket where those span less than
  :data:`FIT_SPAN` in u*.  Verdict, ladder, bisection and fit are the steps of
  :mod:`trajdb.studies.threshold_search`; each run is
  :func:`trajdb.studies.flux.run_once`;
* at ``bisect_d`` (200 um) the bracket is bisected to ``tol`` u*_ft.

:func:`planet_thresholds` caches each planet's table in a NetCDF file of
``cache`` (reused when the preset's TOML and the study's settings are the same),
so ``trajdb figures planets`` reruns only what changed.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import xarray as xr

from trajdb.checks import check_scalar
from trajdb.cluster import map_processes
from trajdb.fluid_thresholds import fluid_threshold
from trajdb.io import write_netcdf
from trajdb.setup import load_saltation_config
from trajdb.studies.flux import preset_diameter, run_once, window_halves
from trajdb.studies import threshold_search as ts
from trajdb.studies.threshold_search import (FIT_REACH, FIT_SPAN, Search, fit_u0, geometric_middle, lower_bottom,
                                             raise_top, steady_fit_points, sustains_saltation, widen_fit)
from trajdb.studies.thresholds import SPLASH_ONLY, fluid_law

__all__ = ["PLANETS", "DIAMETERS", "RUN_OVERRIDES", "QUICK", "MEASURED_PATH", "planet_preset", "preset_diameter", "grain_overrides", "window_halves",
           "PROTOCOL", "FIT_REACH", "FIT_SPAN", "run_once", "sustains_saltation", "impact_ladder",
           "planet_table", "planet_thresholds", "measured_planet_thresholds"]

#: The measured thresholds drawn on the diagrams (validation only; every value with its source).
MEASURED_PATH = Path(__file__).resolve().parents[1] / "data" / "planet_thresholds.toml"
_MEASURED_KEYS = {"planet": str, "kind": str, "d": float, "ustar": float, "pressure": float, "temperature": float,
                  "gas": str, "g": float, "law_rho_air": float, "law_nu_air": float, "law_rho_sand": float,
                  "source": str, "how": str, "note": str}

#: The planets, each the preset ``planets/<name>``.
PLANETS = ("earth", "mars", "titan", "venus")
#: The grain diameters of the threshold diagram [m].
DIAMETERS = (50e-6, 100e-6, 200e-6, 500e-6, 1000e-6)
#: The runs: each preset's own times (chosen for its planet's flights; 4 s runs left the slow Martian layer
#: "not steady" at N > 100), fewer samples, and a lower particle cap (a run far above the threshold stops early
#: and counts as sustaining).
RUN_OVERRIDES = {"sampling.n_samples": 60, "run.max_particles": 20000}
#: The protocol in one line (in every table, and in the cache key: a table made by another protocol is not reused).
PROTOCOL = ("splash only (entrainment.P = 0), started by initial.n0 grains released from rest; sustains = airborne "
            "count not decaying over the window (second half >= n_min and >= (1 - steady_tolerance) x first half) or "
            "stopped at the particle cap; ladder in u*/u*_ft down to 0.005; u*_0 fit over the steady runs up to 2x "
            "the bracket's top, spanning >= 1.25x; bisection at bisect_d")
#: A quick look: three sizes, shorter runs, no bisection.
QUICK = {"diameters": (100e-6, 200e-6, 500e-6), "overrides": {"time.t_final": 2.5, "sampling.t_start": 1.25,
                                                               "sampling.n_samples": 30, "run.max_particles": 20000},
         "bisect_d": None}


def planet_preset(planet: str) -> str:
    """The preset name of ``planet`` (one of :data:`PLANETS`)."""
    if planet not in PLANETS:
        raise ValueError(f"planet = {planet!r}; allowed: {list(PLANETS)}")
    return f"planets/{planet}"


def grain_overrides(config, d: float) -> dict[str, Any]:
    """The overrides that move a preset to grains of diameter ``d`` [m] in grain units (:mod:`trajdb.scaling`):
    what the preset writes in SI for its own grains restated in the units that carry over -- the lifted grains'
    ``entrainment.e1`` as ``e1_grain`` (m g d), Kok & Renno's ``impact.gamma`` as ``gamma_grain`` (gamma sqrt(g d)),
    an absolute z0 of d_preset / 30 as ``flow.z0_rule = "d/30"`` -- then ``impact.diameters.d = d``: the move a
    preset written in grain units makes with ``--set impact.diameters.d`` alone (the planets' presets carry the
    Earth splash over in these units).  Heights (box, sampling, feedback top) stay as the preset has them."""
    from trajdb.io import read_toml
    from trajdb.paths import resolve_preset
    from trajdb.scaling import energy_unit, speed_unit

    doc = read_toml(resolve_preset(config))
    cfg = load_saltation_config(config)
    d0, ph = preset_diameter(cfg), cfg.physics
    ent, imp, flow = (doc.get(k, {}) for k in ("entrainment", "impact", "flow"))
    over: dict[str, Any] = {}
    if "e1" in ent:
        over["entrainment.e1_grain"] = [float(e) / energy_unit(d0, ph) for e in ent["e1"]]
    if "gamma" in imp:
        over["impact.gamma_grain"] = float(imp["gamma"]) * speed_unit(d0, ph)
    if "z0_rule" not in flow and math.isclose(cfg.flow.z0, d0 / 30.0, rel_tol=0.01):
        over["flow.z0_rule"] = "d/30"
    over["impact.diameters.d"] = float(d)
    return over


def impact_ladder(config, d: float, *, start: float = 1.0, step: float = 0.6, f_min: float = 0.005,
                  f_max: float = 4.0, n_min: float = 20.0, seed: int = 0, bisect: bool = False, tol: float = 0.02,
                  overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The emergent impact threshold of ``config`` at diameter ``d`` [m] by the ladder of the module docstring.

    Returns u*_ft (the onset law, Shao & Lu, Iversen & White), the bracket ``ustar_it_lo`` - ``ustar_it_hi``,
    ``ustar_it_fit`` (u*_0), ``ustar_it_bisect`` (NaN unless ``bisect``), the runs (u*, N, N first and second
    half, sustains, capped, steady, box fits),
    ``n_runs``, ``wall_time`` [s] and ``note`` (why a column is NaN).
    """
    t0 = time.perf_counter()
    over = {**dict(overrides or {}), **grain_overrides(config, d), **SPLASH_ONLY}
    cfg = load_saltation_config(config, over)
    law = fluid_law(cfg)
    u_ft = float(fluid_threshold(law, d, cfg.physics))
    out: dict[str, Any] = {"ustar_ft": u_ft, "ustar_ft_shao_lu": float(fluid_threshold("shao_lu", d, cfg.physics)),
                           "ustar_ft_iversen_white": float(fluid_threshold("iversen_white_1982", d, cfg.physics)),
                           "note": ""}
    search = Search(lambda us: [run_once(config, {**over, "flow.ustar": u}, seed) for u in us],
                    lambda s: sustains_saltation(s, n_min), scale=u_ft)
    (v,) = search.test(start)
    if v:  # down the ladder while saltation sustains itself
        lo, hi, v_lo = lower_bottom(search, start, start, True, down=lambda f: f * step, bottom=f_min)
        bracket, note = not v_lo, f"no bracket: sustains down to {f_min:g} u*_ft"
    else:  # up the ladder while it does not
        lo, hi, v_hi = raise_top(search, start, start, False, up=lambda f: f / step, top=f_max)
        bracket, note = v_hi, f"no bracket: nothing sustains up to {f_max:g} u*_ft"
    nan = math.nan
    out.update(ustar_it_lo=nan, ustar_it_hi=nan, ustar_it_bisect=nan)
    if not bracket:
        out["note"] = note
    else:
        lo, hi = geometric_middle(search, lo, hi)
        out.update(ustar_it_lo=lo * u_ft, ustar_it_hi=hi * u_ft)
        if bisect:
            lo, hi = ts.bisect(search, lo, hi, tol)
            out.update(ustar_it_bisect=hi * u_ft, ustar_it_lo=lo * u_ft, ustar_it_hi=hi * u_ft)
        widen_fit(search, hi, step=step, x_max=f_max)  # the fit wants steady layers spanning >= FIT_SPAN in u*
    pts = steady_fit_points(search, out["ustar_it_hi"])
    out["ustar_it_fit"] = fit_u0([(u, s["n_airborne"]) for u, s, ok, capped, steady in search.runs
                                  if steady and u in pts and s["n_airborne"] >= n_min])
    runs = search.runs
    out["runs"] = [(u, float(s["n_airborne"]), float(s["n_first"]), float(s["n_second"]), int(ok), int(capped),
                    int(steady), int(s["box_fits_flight"])) for u, s, ok, capped, steady in runs]
    out["n_runs"] = len(runs)
    out["wall_time"] = time.perf_counter() - t0
    return out


_COLUMNS = {
    "ustar_ft": ("m s-1", "fluid threshold of the preset's onset law"),
    "ustar_ft_shao_lu": ("m s-1", "fluid threshold, Shao & Lu 2000 (Eq. 1.3)"),
    "ustar_ft_iversen_white": ("m s-1", "fluid threshold, Iversen & White 1982"),
    "ustar_it_lo": ("m s-1", "impact threshold bracket, lower end (does not sustain saltation)"),
    "ustar_it_hi": ("m s-1", "impact threshold bracket, upper end (sustains saltation)"),
    "ustar_it_fit": ("m s-1", "impact threshold u*_0 of N = c (u*^2 - u*_0^2) fitted to the sustaining runs"),
    "ustar_it_bisect": ("m s-1", "impact threshold bisected to tol (at bisect_d only)"),
    "n_runs": ("1", "Algorithm 1 runs at this diameter"),
    "wall_time": ("s", "wall-clock time of this diameter's runs"),
}


def _task(config, d, bisect, tol, n_min, seed, overrides):
    return impact_ladder(config, d, bisect=bisect, tol=tol, n_min=n_min, seed=seed, overrides=overrides)


def planet_table(planet: str, diameters: Sequence[float] = DIAMETERS, *, bisect_d: float | None = 200e-6,
                 tol: float = 0.02, n_min: float = 20.0, seed: int = 0,
                 overrides: Mapping[str, Any] | None = None, workers: int = 1) -> xr.Dataset:
    """The thresholds of ``planet`` over ``diameter`` (one :func:`impact_ladder` per diameter, ``workers`` processes)."""
    config = planet_preset(planet)
    d = np.asarray(diameters, float)
    if d.ndim != 1 or d.size == 0:
        raise ValueError(f"diameters: need a non-empty list of diameters [m], got {diameters!r}")
    for x in d:
        check_scalar("diameter", x, 0.0, 0.01, lo_open=True, units="m")
    check_scalar("tol", tol, 0.0, 1.0, lo_open=True, units="1 (fraction of u*_ft)")
    check_scalar("n_min", n_min, 0.0, math.inf, lo_open=True, units="1")
    over = dict(RUN_OVERRIDES if overrides is None else overrides)
    cfg = load_saltation_config(config, {**over, **SPLASH_ONLY})  # a bad setup fails before any run
    t = time.perf_counter()
    args = [(config, float(x), bisect_d is not None and math.isclose(x, bisect_d, rel_tol=1e-6), tol, n_min, seed,
             over) for x in d]
    rows = [_task(*a) for a in args] if workers <= 1 or d.size == 1 else map_processes(_task, args, min(workers,
                                                                                                          d.size))
    data = {k: ("diameter", np.array([r[k] for r in rows], float), {"units": u, "long_name": ln})
            for k, (u, ln) in _COLUMNS.items()}
    data["note"] = ("diameter", np.array([r["note"] for r in rows], dtype=object).astype(str), {"long_name": "note"})
    allruns = [(i, *x) for i, r in enumerate(rows) for x in r["runs"]]
    data["run_diameter"] = ("run", d[[a[0] for a in allruns]], {"units": "m", "long_name": "diameter of the run"})
    for j, (k, u, ln) in enumerate((("run_ustar", "m s-1", "u* of the run"),
                                    ("run_n_airborne", "1", "mean airborne grains over the sampling window"),
                                    ("run_n_first", "1", "mean airborne grains, first half of the window"),
                                    ("run_n_second", "1", "mean airborne grains, second half of the window"),
                                    ("run_sustains", "1", "1 if the run sustains saltation"),
                                    ("run_capped", "1", "1 if the run stopped at the particle cap"),
                                    ("run_steady", "1", "1 if it sustains a steady layer (used in the u*_0 fit)"),
                                    ("run_box_fits", "1", "1 if the run's box fit its flights (box_fits_flight)")),
                                   start=1):
        data[k] = ("run", np.array([a[j] for a in allruns], float), {"units": u, "long_name": ln})
    ds = xr.Dataset(data, coords={"diameter": ("diameter", d, {"units": "m", "long_name": "grain diameter"})})
    ds.attrs.update({"planet": planet, "preset": config, "setup_name": cfg.name, "setup_toml": cfg.toml,
                     "fluid_law": fluid_law(cfg), **cfg.physics.to_attrs(), "seed": int(seed), "n_min": float(n_min),
                     "tol": float(tol), "bisect_d": float("nan") if bisect_d is None else float(bisect_d),
                     "run_overrides": json.dumps(over, sort_keys=True), "workers": int(workers),
                     "study_wall_time_s": time.perf_counter() - t,
                     "protocol": PROTOCOL})
    return ds


def _key(ds_or_attrs: Mapping[str, Any]) -> tuple:
    a = ds_or_attrs
    return (a.get("protocol"), a.get("setup_toml"), a.get("seed"), a.get("n_min"), a.get("tol"), str(a.get("bisect_d")),
            a.get("run_overrides"), tuple(np.round(np.asarray(a.get("diameters", ())), 9)))


def planet_thresholds(planet: str, cache: str | Path | None = None, **kw) -> tuple[xr.Dataset, bool]:
    """:func:`planet_table` of ``planet``, read from ``cache/thresholds_<planet>.nc`` when that file was made by the
    same preset TOML and settings (else computed and written there).  Returns (table, reused)."""
    diameters = kw.get("diameters", DIAMETERS)
    cfg = load_saltation_config(planet_preset(planet), {**dict(kw.get("overrides") or RUN_OVERRIDES), **SPLASH_ONLY})
    bisect_d = kw.get("bisect_d", 200e-6)
    want = {"protocol": PROTOCOL, "setup_toml": cfg.toml, "seed": int(kw.get("seed", 0)), "n_min": float(kw.get("n_min", 20.0)),
            "tol": float(kw.get("tol", 0.02)), "bisect_d": float("nan") if bisect_d is None else float(bisect_d),
            "run_overrides": json.dumps(dict(kw.get("overrides") or RUN_OVERRIDES), sort_keys=True),
            "diameters": np.asarray(diameters, float)}
    path = None if cache is None else Path(cache) / f"thresholds_{planet}.nc"
    if path is not None and path.exists():
        with xr.open_dataset(path) as old:
            old = old.load()
        if _key({**old.attrs, "diameters": old.diameter.values}) == _key(want):
            return old, True
    ds = planet_table(planet, **kw)
    if path is not None:
        write_netcdf(ds, path, title=f"trajdb thresholds on {planet}: fluid law and emergent impact threshold")
    return ds, False


def measured_planet_thresholds(path: str | Path | None = None) -> list[dict[str, Any]]:
    """The measured thresholds of ``path`` (default :data:`MEASURED_PATH`), one dict per entry, each with its
    source; ``ustar_law`` added: the preset's fluid law of that planet evaluated at the measurement's own
    conditions (``law_*`` and ``g`` of the entry).  A missing or unknown field is an error naming it."""
    import tomllib

    path = Path(path) if path is not None else MEASURED_PATH
    rows = tomllib.loads(path.read_text()).get("threshold", [])
    out = []
    for i, r in enumerate(rows):
        missing, extra = sorted(set(_MEASURED_KEYS) - set(r)), sorted(set(r) - set(_MEASURED_KEYS))
        if missing or extra:
            raise ValueError(f"{path}: threshold[{i}]: missing {missing}, unknown {extra}; fields: {list(_MEASURED_KEYS)}")
        row = {k: f(r[k]) for k, f in _MEASURED_KEYS.items()}
        if row["kind"] not in ("fluid", "impact"):
            raise ValueError(f"{path}: threshold[{i}].kind = {row['kind']!r}; allowed: ['fluid', 'impact']")
        cfg = load_saltation_config(planet_preset(row["planet"]))
        phys = cfg.physics.replace(rho_air=row["law_rho_air"], nu_air=row["law_nu_air"], rho_sand=row["law_rho_sand"],
                                   g=row["g"])
        row["law"] = fluid_law(cfg)
        row["ustar_law"] = float(fluid_threshold(row["law"], row["d"], phys))
        out.append(row)
    return out
