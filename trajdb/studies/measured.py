"""The model against measured Q(u*) and zq: one Algorithm 1 run per measured point, ratios per point and per set.

For every data set of the measurements file with a known grain size
(:func:`trajdb.measurements.load_flux_datasets`), the preset is moved to that
grain size (:func:`~trajdb.studies.flux.preset_for_diameter`: nothing
refitted) and run at each measured u*.  The model's Q is its total flux,
sum of m vx over every airborne grain per bed area (``Q_total`` of a run:
all heights, as a trap profile integrated to the top measures it).  The
table has, per point, the measured and modelled Q and their ratio, the model's zq beside the measured
one, and the set's role: wind-tunnel sets are the calibration data, field
sets are validation only (reported, never fitted to).
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np
import xarray as xr

from trajdb.measurements import load_flux_datasets
from trajdb.studies.flux import run_cases, preset_for_diameter

__all__ = ["compare_with_measurements", "ratio_summary", "comparison_markdown"]

logger = logging.getLogger(__name__)


def compare_with_measurements(config, measurements=None, *, seed: int = 0, workers: int = 1,
                              overrides: dict[str, Any] | None = None, max_points: int | None = None,
                              progress: bool = True, sets: tuple[str, ...] | None = None) -> xr.Dataset:
    """Run the preset ``config`` at every measured point; returns a Dataset over ``point``.

    Parameters
    ----------
    config : path or SaltationConfig
        The Algorithm 1 preset (with feedback), e.g. ``pipelines/feedback/quartz242.toml``.
    measurements : path, optional
        ``experiments.json`` (default: beside the checkout).
    max_points : int, optional
        At most this many points per set (evenly spread), for a quick look.
    sets : tuple of str, optional
        Labels of the sets to use (default: all with a grain size).
    """
    data_sets = [s for s in load_flux_datasets(measurements) if s.d is not None and s.ustar.size]
    skipped = [s.label for s in load_flux_datasets(measurements) if s.d is None]
    if sets is not None:
        data_sets = [s for s in data_sets if s.label in sets or s.name in sets]
    rows, cases = [], []
    for s in data_sets:
        idx = np.arange(s.ustar.size)
        if max_points is not None and idx.size > max_points:
            idx = np.unique(np.linspace(0, idx.size - 1, max_points).round().astype(int))
        size = preset_for_diameter(config, s.d)
        for i in idx:
            rows.append((s, int(i)))
            cases.append({**dict(overrides or {}), **size, "flow.ustar": float(s.ustar[i])})
    logger.info("%d Algorithm 1 runs over %d data sets (skipped, no grain size: %s)", len(cases), len(data_sets),
                ", ".join(skipped) or "none")
    runs = run_cases(config, cases, seed, workers, progress)

    def col(f, dtype=float):
        return np.array([f(s, i, r) for (s, i), r in zip(rows, runs)], dtype=dtype)

    zq_meas = col(lambda s, i, r: s.zq_points[i] if s.zq_points is not None else (s.zq if s.zq else np.nan))
    data = {
        "dataset": ("point", col(lambda s, i, r: s.label, object).astype(str), {"long_name": "data set"}),
        "role": ("point", col(lambda s, i, r: s.role, object).astype(str),
                 {"long_name": "calibration (wind tunnel: may be fitted to) or validation (field: never fitted)"}),
        "d": ("point", col(lambda s, i, r: s.d), {"units": "m", "long_name": "grain diameter of the set"}),
        "ustar": ("point", col(lambda s, i, r: s.ustar[i]), {"units": "m s-1", "long_name": "shear velocity"}),
        "Q_measured": ("point", col(lambda s, i, r: s.Q[i]), {"units": "kg m-1 s-1", "long_name": "measured Q"}),
        "Q_model": ("point", col(lambda s, i, r: r["Q"]), {"units": "kg m-1 s-1", "long_name": "model Q"}),
        "zq_measured": ("point", zq_meas, {"units": "m", "long_name": "measured e-folding height of q(z)"}),
        "zq_model": ("point", col(lambda s, i, r: r["zq"]), {"units": "m", "long_name": "model zq"}),
        "ustar_surface": ("point", col(lambda s, i, r: r["ustar_surface"]),
                          {"units": "m s-1", "long_name": "model surface friction velocity"}),
        "steady_state": ("point", col(lambda s, i, r: r["steady_state"], np.int8),
                         {"units": "1", "long_name": "1 if the model run reached a steady state"}),
        "wall_time": ("point", col(lambda s, i, r: r["wall_time"]), {"units": "s", "long_name": "wall time"}),
    }
    ds = xr.Dataset(data)
    ds["Q_ratio"] = ds.Q_model / ds.Q_measured
    ds.Q_ratio.attrs.update(units="1", long_name="model Q / measured Q")
    ds["zq_ratio"] = ds.zq_model / ds.zq_measured
    ds.zq_ratio.attrs.update(units="1", long_name="model zq / measured zq")
    ds.attrs.update({"sets_without_grain_size": ", ".join(skipped) or "none", "seed": int(seed),
                     "preset": str(config)})
    return ds


def ratio_summary(ds: xr.Dataset) -> list[dict[str, Any]]:
    """Per data set: role, points, median and range of Q_model/Q_measured and of zq_model/zq_measured."""
    out = []
    for name in dict.fromkeys(ds.dataset.values):
        sel = ds.where(ds.dataset == name, drop=True)
        r = sel.Q_ratio.values
        z = sel.zq_ratio.values
        z = z[np.isfinite(z)]
        out.append({"dataset": str(name), "role": str(sel.role.values[0]), "d_um": float(sel.d.values[0]) * 1e6,
                    "points": int(r.size), "Q_ratio_median": float(np.median(r)), "Q_ratio_min": float(r.min()),
                    "Q_ratio_max": float(r.max()),
                    "within_1.5": int(np.sum((r >= 1 / 1.5) & (r <= 1.5))),
                    "zq_ratio_median": float(np.median(z)) if z.size else float("nan"),
                    "steady": int(sel.steady_state.values.sum())})
    return out


def comparison_markdown(ds: xr.Dataset) -> str:
    """The per-point table and the per-set summary as Markdown."""
    L = ["| data set | role | d [um] | u* [m/s] | Q measured | Q model | model/measured | zq measured [mm] | "
         "zq model [mm] | steady |", "|---|---|---|---|---|---|---|---|---|---|"]
    for i in range(ds.sizes["point"]):
        r = ds.isel(point=i)
        zm = float(r.zq_measured)
        L.append(f"| {r.dataset.item()} | {r.role.item()} | {float(r.d) * 1e6:.0f} | {float(r.ustar):.3f} | "
                 f"{float(r.Q_measured):.4g} | {float(r.Q_model):.4g} | {float(r.Q_ratio):.2f} | "
                 f"{zm * 1e3:.1f} | {float(r.zq_model) * 1e3:.1f} | {'yes' if int(r.steady_state) else 'NO'} |"
                 .replace("| nan |", "| - |"))
    L += ["", "| data set | role | points | Q ratio median | Q ratio range | within x1.5 | zq ratio median |",
          "|---|---|---|---|---|---|---|"]
    for s in ratio_summary(ds):
        L.append(f"| {s['dataset']} | {s['role']} | {s['points']} | {s['Q_ratio_median']:.2f} | "
                 f"{s['Q_ratio_min']:.2f}-{s['Q_ratio_max']:.2f} | {s['within_1.5']}/{s['points']} | "
                 f"{s['zq_ratio_median']:.2f} |")
    return "\n".join(L) + "\n"
