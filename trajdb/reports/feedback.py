"""Saltation with wind feedback over u* (``trajdb figures feedback``): the sweeps, their figures and tables.

:func:`make_feedback` finds each preset's impact threshold, sweeps u* with
Algorithm 1 and wind feedback (:mod:`trajdb.studies.flux`), optionally runs
the discrete-event simulation with feedback on wind families against it
(:mod:`trajdb.studies.lookup_feedback`), draws the figures of
:mod:`trajdb.plots.fluxes` and writes them with the tables
(:func:`sweep_markdown`, :func:`des_markdown`; CSV) and the sweeps' NetCDF.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Mapping

import numpy as np
import xarray as xr

from trajdb.io import provenance_attrs, write_netcdf, write_table
from trajdb.paths import preset_path
from trajdb.physics import threshold_shao_lu
from trajdb.plots.fluxes import fig_des_vs_saltation, fig_profiles, fig_sweep
from trajdb.reports.tables import dataset_rows, provenance_lines
from trajdb.reports.writer import save_figure
from trajdb.setup import load_saltation_config
from trajdb.studies.flux import impact_threshold, ustar_sweep

__all__ = ["make_feedback", "sweep_markdown", "des_markdown"]

logger = logging.getLogger(__name__)


def des_markdown(comps: Mapping[str, xr.Dataset]) -> str:
    """Per u*: Q, mean N, u*_s of both paths, their ratios, wall times and speed-up."""
    L = ["| sand | u* | Q Alg. 1 | Q DES | ratio | N Alg. 1 | N DES | ratio | u*_s Alg. 1 | u*_s DES | ratio | "
         "wall Alg. 1 [s] | wall DES [s] | speed-up |", "|---|" * 14]
    for label, c in comps.items():
        for i in range(c.sizes["ustar"]):
            r = c.isel(ustar=i)
            L.append(f"| {label} | {float(r.ustar):.2f} | {float(r.Q_alg1):.4g} | {float(r.Q_des):.4g} | "
                     f"{float(r.Q_ratio):.3f} | {float(r.N_alg1):.0f} | {float(r.N_des):.0f} | {float(r.N_ratio):.3f} | "
                     f"{float(r.ustar_surface_alg1):.3f} | {float(r.ustar_surface_des):.3f} | "
                     f"{float(r.ustar_surface_ratio):.3f} | {float(r.wall_alg1):.2f} | {float(r.wall_des):.2f} | "
                     f"{float(r.speedup):.1f} |")
    L[1] = "|" + "---|" * 14
    return "\n".join(L) + "\n"


def sweep_markdown(sweeps: Mapping[str, xr.Dataset], ustar_it: Mapping[str, float],
                   ustar_ft: Mapping[str, float]) -> str:
    """Per run: Q, zq, u*_s / u*_it, near-bed grain speed, steady state, wall time."""
    L = ["| sand | u* [m/s] | Q [kg/m/s] | zq [mm] | u*_s [m/s] | u*_s / u*_it | grain speed near bed [m/s] | "
         "steady | stop | wall [s] |", "|---|---|---|---|---|---|---|---|---|---|"]
    for label, ds in sweeps.items():
        it = ustar_it[label]
        for i in range(ds.sizes["ustar"]):
            r = ds.isel(ustar=i)
            L.append(f"| {label} | {float(r.ustar):.2f} | {float(r.Q):.4g} | {float(r.zq) * 1e3:.1f} | "
                     f"{float(r.ustar_surface):.3f} | {float(r.ustar_surface) / it:.2f} | "
                     f"{float(r.grain_speed_near_bed):.2f} | {'yes' if int(r.steady_state) else 'NO'} | "
                     f"{r.stop_reason.item()} | {float(r.wall_time):.1f} |")
    L += ["", "| sand | model impact threshold u*_it [m/s] | fluid threshold u*_ft, Eq. (1.3) [m/s] | ratio |",
          "|---|---|---|---|"]
    for label in sweeps:
        L.append(f"| {label} | {ustar_it[label]:.3f} | {ustar_ft[label]:.3f} | "
                 f"{ustar_it[label] / ustar_ft[label]:.2f} |")
    return "\n".join(L) + "\n"


def make_feedback(outdir, *, workers: int = 1, quick: bool = False, progress: bool = True,
                  presets: Mapping[str, str] | None = None, des: bool = True, family_root=None) -> list[Path]:
    """The u* sweeps (quartz 242 and 500 um, from the model's threshold to 0.8 m/s in steps of 0.05), their
    figures and tables, and (``des``) the discrete-event simulation with feedback on wind families against them."""
    presets = presets or {"quartz 242 um": str(preset_path("feedback/quartz242.toml")),
                          "quartz 500 um": str(preset_path("feedback/quartz500.toml"))}
    over = {"time.t_final": 3.0, "sampling.t_start": 1.5, "sampling.n_samples": 40} if quick else {}
    # every preset loaded before any folder is made: a bad path leaves nothing behind
    configs = {label: load_saltation_config(cfg_path, over or None) for label, cfg_path in presets.items()}
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    sweeps, u_it, u_ft, written = {}, {}, {}, []
    for label, cfg_path in presets.items():
        cfg = configs[label]
        u_ft[label] = float(threshold_shao_lu(cfg.bed.bounds()[0], physics=cfg.physics))
        u_it[label], _ = impact_threshold(cfg_path, 0.08, 0.45, tol=0.04 if quick else 0.01, overrides=over,
                                          workers=workers)
        start = np.ceil(u_it[label] / 0.05 - 1e-9) * 0.05
        ustars = np.round(np.arange(start, 0.8 + 1e-9, 0.2 if quick else 0.05), 3)
        sweeps[label] = ustar_sweep(cfg_path, ustars, workers=workers, overrides=over, progress=progress)
        sweeps[label].attrs["ustar_it"] = u_it[label]
        logger.info("%s: u*_it = %.3f m/s; %d runs", label, u_it[label], ustars.size)
    prov = provenance_attrs("Algorithm 1 with wind feedback: steady states over u*",
                            {"presets": ", ".join(presets.values()), "quick": int(quick),
                             **{f"ustar_it {k}": v for k, v in u_it.items()}})
    written.append(save_figure(fig_sweep(sweeps, u_it), outdir / "fig_feedback_sweep.png",
                               title="Q, zq, u*_s, grain speed over u*", provenance=prov))
    for k, (label, ds) in enumerate(sweeps.items()):
        written.append(save_figure(fig_profiles(ds, label), outdir / f"fig_feedback_profiles_{k}.png",
                                   title=f"wind and grain stress profiles, {label}", provenance=prov))
        written.append(write_netcdf(ds, outdir / f"feedback_sweep_{k}.nc", title=f"trajdb u* sweep: {label}"))
    header = provenance_lines(prov)
    rows = [{"sand": label, **r} for label, ds in sweeps.items() for r in dataset_rows(ds, "ustar")]
    written += write_table(outdir, "feedback_sweep", "\n".join(header) + "\n\n" + sweep_markdown(sweeps, u_it, u_ft),
                           rows, prov)
    if des:  # the lookup path with feedback against Algorithm 1 (its validation path)
        from trajdb.studies.lookup_feedback import compare_des_with_saltation

        families = Path(family_root) if family_root is not None else outdir / "families"
        comps = {label: compare_des_with_saltation(presets[label], ds, families, progress=progress, workers=workers)
                 for label, ds in sweeps.items()}
        written.append(save_figure(fig_des_vs_saltation(comps), outdir / "fig_des_vs_saltation.png",
                                   title="DES with feedback against Algorithm 1", provenance=prov))
        drows = [{"sand": label, **r} for label, c in comps.items() for r in dataset_rows(c, "ustar")]
        written += write_table(outdir, "des_vs_saltation", "\n".join(header) + "\n\n" + des_markdown(comps), drows,
                               prov)
    return written
