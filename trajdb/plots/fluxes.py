"""Figures and tables of saltation with wind feedback: Q(u*), zq(u*), u*_s, the wind, against measurements.

* :func:`fig_q_measured`: Q(u*) of the model beside each measured data set
  and the published flux laws (:mod:`trajdb.fluxlaws`) for its grain size;
* :func:`fig_zq_measured`: the model's e-folding height zq against the measured;
* :func:`fig_sweep`: a u* sweep of the feedback model (Q with the
  u*^2 - u*_it^2 and u*^3 forms, zq, u*_s / u*_it, the near-bed grain speed);
* :func:`fig_profiles`: wind u(z) and grain-borne stress tau_p(z) of a sweep;
* :func:`make_validation`, :func:`make_feedback`: run the studies and write
  the figures, tables (Markdown, CSV) and NetCDF (``trajdb figures validation|feedback``).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

from trajdb.fluxlaws import IMPACT_FLUID_RATIO, flux_law_table
from trajdb.physics import threshold_bagnold

__all__ = ["fig_q_measured", "fig_zq_measured", "fig_sweep", "fig_profiles", "fig_des_vs_saltation",
           "make_validation", "make_feedback", "sweep_markdown", "des_markdown"]

logger = logging.getLogger(__name__)
_LAW_STYLES = {"Bagnold 1941": ":", "Kawamura 1951": "--", "Lettau & Lettau 1978": "-.", "White 1979": (0, (5, 1)),
               "Kok et al. 2012": (0, (3, 1, 1, 1))}


def _laws(ax, d, u, ustar_it=None):
    t = float(threshold_bagnold(d))
    it = ustar_it if ustar_it is not None else IMPACT_FLUID_RATIO * t
    for name, q in flux_law_table(u, d, ustar_t=t, ustar_it=it).items():
        ax.plot(u, q, color="0.45", lw=0.9, ls=_LAW_STYLES[name], label=name)


def fig_q_measured(comp: xr.Dataset, sets: Sequence, ustar_it: Mapping[str, float] | None = None) -> Figure:
    """Q(u*) per data set: measured (filled), model (open), flux laws (grey) for the set's grain size.

    ``comp`` is :func:`trajdb.studies.measured.compare_with_measurements`;
    ``sets`` the :class:`~trajdb.measurements.FluxDataset` records (all
    measured points are drawn, also those the model was not run at).
    """
    names = list(dict.fromkeys(comp.dataset.values))
    ncol = min(4, len(names))
    nrow = int(np.ceil(len(names) / ncol))
    fig = Figure(figsize=(3.2 * ncol, 2.8 * nrow), layout="constrained")
    axes = np.atleast_1d(fig.subplots(nrow, ncol, squeeze=False)).ravel()
    by_label = {s.label: s for s in sets}
    for ax, name in zip(axes, names):
        sel = comp.where(comp.dataset == name, drop=True)
        s = by_label.get(str(name))
        d = float(sel.d.values[0])
        u = np.linspace(0.15, max(0.9, float(sel.ustar.max()) + 0.05), 200)
        _laws(ax, d, u, (ustar_it or {}).get(str(name)))
        if s is not None:
            ax.plot(s.ustar, s.Q, "o", color="C0", ms=4, label="measured")
        ax.plot(sel.ustar, sel.Q_model, "o", mfc="none", color="C3", ms=5, label="model")
        ax.set_title(f"{name} ({sel.role.values[0]}), d = {d * 1e6:.0f} um", fontsize=8)
        ax.set_xlabel("u* [m s-1]")
        ax.set_ylabel("Q [kg m-1 s-1]")
        ax.set_ylim(0, 1.3 * max(float(np.nanmax(sel.Q_model)), float(np.nanmax(s.Q)) if s is not None else 0))
        ax.grid(alpha=0.3)
    for ax in axes[len(names):]:
        ax.set_axis_off()
    axes[0].legend(fontsize=6)
    fig.suptitle("Q(u*): Algorithm 1 with wind feedback against measurements and flux laws "
                 "(wind tunnel: calibration data; field: validation only)", fontsize=9)
    return fig


def fig_zq_measured(comp: xr.Dataset) -> Figure:
    """zq of the model against the measured value, per point (log axes, 1:1 and x1.5 lines)."""
    fig = Figure(figsize=(5, 4.5), layout="constrained")
    ax = fig.subplots()
    for k, name in enumerate(dict.fromkeys(comp.dataset.values)):
        sel = comp.where(comp.dataset == name, drop=True)
        ok = np.isfinite(sel.zq_measured.values)
        if ok.any():
            marker = "s" if sel.role.values[0] == "calibration" else "o"
            ax.plot(sel.zq_measured.values[ok] * 1e3, sel.zq_model.values[ok] * 1e3, marker, color=f"C{k}",
                    label=str(name), ms=4)
    lim = np.array([3.0, 300.0])
    ax.plot(lim, lim, "k-", lw=0.8)
    ax.plot(lim, 1.5 * lim, "k:", lw=0.8)
    ax.plot(lim, lim / 1.5, "k:", lw=0.8)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("measured zq [mm]")
    ax.set_ylabel("model zq [mm]")
    ax.legend(fontsize=6)
    ax.set_title("e-folding height of q(z) (squares: wind tunnel, circles: field)", fontsize=8)
    return fig


def fig_sweep(sweeps: Mapping[str, xr.Dataset], ustar_it: Mapping[str, float]) -> Figure:
    """Four panels over u*: Q (with A (u*^2 - u*_it^2) and B u*^3 fitted), zq, u*_s / u*_it, near-bed grain speed."""
    fig = Figure(figsize=(10, 7), layout="constrained")
    (a, b), (c, e) = fig.subplots(2, 2)
    for k, (label, ds) in enumerate(sweeps.items()):
        u = ds.ustar.values
        col = f"C{k}"
        it = ustar_it[label]
        a.plot(u, ds.Q, "o", color=col, label=f"{label} (u*_it = {it:.3f} m/s)")
        x = u * u - it * it
        A = float(np.sum(x * ds.Q.values) / np.sum(x * x))
        B = float(np.sum(u ** 3 * ds.Q.values) / np.sum(u ** 6))
        uu = np.linspace(it, u.max(), 100)
        a.plot(uu, A * (uu ** 2 - it ** 2), "-", color=col, lw=0.8)
        a.plot(uu, B * uu ** 3, ":", color=col, lw=0.8)
        b.plot(u, ds.zq * 1e3, "o-", color=col, label=label)
        c.plot(u, ds.ustar_surface / it, "o-", color=col, label=label)
        e.plot(u, ds.grain_speed_near_bed, "o-", color=col, label=label)
    a.set_ylabel("Q [kg m-1 s-1]")
    a.set_title("Q (lines: A (u*^2 - u*_it^2), dotted: B u*^3, least squares)", fontsize=8)
    b.set_ylabel("zq [mm]")
    b.set_title("e-folding height of q(z)", fontsize=8)
    c.set_ylabel("u*_s / u*_it [1]")
    c.axhline(1.0, color="k", lw=0.6)
    c.set_title("surface friction velocity (Owen: 1)", fontsize=8)
    e.set_ylabel("grain speed near the bed [m s-1]")
    e.set_title("mean vx in the lowest 2 mm", fontsize=8)
    for ax in (a, b, c, e):
        ax.set_xlabel("u* [m s-1]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    return fig


def fig_profiles(ds: xr.Dataset, label: str, every: int = 3) -> Figure:
    """Wind u(z) (left; dashed: the log law of the same u*) and tau_p(z) / (rho u*^2) (right), every few u*."""
    fig = Figure(figsize=(9, 4.2), layout="constrained")
    a, b = fig.subplots(1, 2, sharey=True)
    z = ds.level.values
    dl = np.log(z[2] / z[1] - 1.0)  # levels z_k = z0 (exp(k dl) - 1)
    z0 = z[1] / np.expm1(dl)
    rho = 1.225
    for k, i in enumerate(range(0, ds.sizes["ustar"], every)):
        u = float(ds.ustar[i])
        col = f"C{k}"
        a.plot(ds.wind_level[i], z * 1e3, "-", color=col, label=f"u* = {u:.2f}")
        a.plot(u / 0.4 * np.log((z + z0) / z0), z * 1e3, "--", color=col, lw=0.7)
        b.plot(ds.tau_p[i] / (rho * u * u), z * 1e3, "-", color=col)
    a.set_yscale("log")
    a.set_ylim(z[1] * 1e3, z[-1] * 1e3)
    a.set_xlabel("u(z) [m s-1]")
    a.set_ylabel("z [mm]")
    b.set_xlabel("tau_p / (rho u*^2) [1]")
    a.legend(fontsize=7)
    a.set_title(f"{label}: wind with feedback (dashed: log law)", fontsize=8)
    b.set_title("share of the stress carried by the grains", fontsize=8)
    for ax in (a, b):
        ax.grid(alpha=0.3)
    return fig


def fig_des_vs_saltation(comps: Mapping[str, xr.Dataset]) -> Figure:
    """DES with feedback on a wind family over Algorithm 1: ratios of Q, mean N and u*_s, and the speed-up."""
    fig = Figure(figsize=(10, 4), layout="constrained")
    a, b = fig.subplots(1, 2)
    for k, (label, c) in enumerate(comps.items()):
        u = c.ustar.values
        a.plot(u, c.Q_ratio, "o-", color=f"C{k}", label=f"{label}: Q")
        a.plot(u, c.N_ratio, "s--", color=f"C{k}", label=f"{label}: mean N", mfc="none")
        a.plot(u, c.ustar_surface_ratio, "^:", color=f"C{k}", label=f"{label}: u*_s")
        b.plot(u, c.speedup, "o-", color=f"C{k}", label=label)
    for y, ls in ((1.0, "-"), (1.1, ":"), (0.9, ":")):
        a.axhline(y, color="k", lw=0.6, ls=ls)
    a.set_ylabel("DES / Algorithm 1 [1]")
    a.set_title("DES + wind-family lookup against Algorithm 1 (dotted: +-10 %)", fontsize=8)
    b.axhline(20.0, color="k", lw=0.6, ls=":")
    b.set_ylabel("wall time Algorithm 1 / DES [1]")
    b.set_title("speed-up for the same simulated time (dotted: 20x)", fontsize=8)
    for ax in (a, b):
        ax.set_xlabel("u* [m s-1]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
    return fig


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


def _rows(ds: xr.Dataset, dim: str) -> list[dict]:
    keys = [k for k in ds.data_vars if ds[k].dims == (dim,)]
    return [{dim: i, **{k: ds[k].values[i].item() for k in keys}} for i in range(ds.sizes[dim])]


def make_validation(outdir, measurements=None, config=None, *, workers: int = 1, quick: bool = False,
                    progress: bool = True) -> list[Path]:
    """Run the preset at every measured point and write fig_q_measured, fig_zq_measured, the table and NetCDF."""
    from trajdb.io import provenance_attrs, write_netcdf, write_table
    from trajdb.measurements import load_flux_datasets, measurements_path
    from trajdb.paths import preset_path
    from trajdb.plots.writer import save_figure
    from trajdb.setup import load_saltation_config
    from trajdb.studies.measured import comparison_markdown, compare_with_measurements, ratio_summary

    config = config or preset_path("feedback/quartz242.toml")
    # the inputs read before any folder is made: a bad path or file leaves nothing behind
    mpath = measurements_path(measurements)
    sets = load_flux_datasets(mpath)
    load_saltation_config(config)
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    over = {"time.t_final": 3.0, "sampling.t_start": 1.5, "sampling.n_samples": 40} if quick else None
    comp = compare_with_measurements(config, mpath, workers=workers, overrides=over,
                                     max_points=2 if quick else None, progress=progress)
    prov = provenance_attrs("Algorithm 1 with wind feedback against measured Q(u*) and zq",
                            {"preset": str(config), "measurements": str(mpath), "quick": int(quick),
                             "rule": "wind-tunnel sets: calibration data; field sets: validation only, never fitted"})
    written = [save_figure(fig_q_measured(comp, sets), outdir / "fig_q_measured.png",
                           title="Q(u*): model, measurements, flux laws", provenance=prov),
               save_figure(fig_zq_measured(comp), outdir / "fig_zq_measured.png",
                           title="zq: model against measurements", provenance=prov)]
    header = [f"<!-- {k}: {v} -->" for k, v in prov.items()]
    md = "\n".join(header) + "\n\n" + comparison_markdown(comp)
    written += write_table(outdir, "q_measured", md, _rows(comp, "point"), prov)
    written += write_table(outdir, "q_measured_summary", "\n".join(header) + "\n\n" + comparison_markdown(comp)
                           .split("\n\n")[-1], ratio_summary(comp), prov)
    written.append(write_netcdf(comp, outdir / "q_measured.nc", title="trajdb: model against measured Q(u*)",
                                extra_attrs={"measurements": str(mpath)}))
    return written


def make_feedback(outdir, *, workers: int = 1, quick: bool = False, progress: bool = True,
                  presets: Mapping[str, str] | None = None, des: bool = True, family_root=None) -> list[Path]:
    """The u* sweeps (quartz 242 and 500 um, from the model's threshold to 0.8 m/s in steps of 0.05), their
    figures and tables, and (``des``) the discrete-event simulation with feedback on wind families against them."""
    from trajdb.io import provenance_attrs, write_netcdf, write_table
    from trajdb.paths import preset_path
    from trajdb.physics import threshold_shao_lu
    from trajdb.plots.writer import save_figure
    from trajdb.setup import load_saltation_config
    from trajdb.studies.flux import impact_threshold, ustar_sweep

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
    header = [f"<!-- {k}: {v} -->" for k, v in prov.items()]
    rows = [{"sand": label, **r} for label, ds in sweeps.items() for r in _rows(ds, "ustar")]
    written += write_table(outdir, "feedback_sweep", "\n".join(header) + "\n\n" + sweep_markdown(sweeps, u_it, u_ft),
                           rows, prov)
    if des:  # the lookup path with feedback against Algorithm 1 (the validation path of item 4)
        from trajdb.studies.lookup_feedback import compare_des_with_saltation

        families = Path(family_root) if family_root is not None else outdir / "families"
        comps = {label: compare_des_with_saltation(presets[label], ds, families, progress=progress, workers=workers)
                 for label, ds in sweeps.items()}
        written.append(save_figure(fig_des_vs_saltation(comps), outdir / "fig_des_vs_saltation.png",
                                   title="DES with feedback against Algorithm 1", provenance=prov))
        drows = [{"sand": label, **r} for label, c in comps.items() for r in _rows(c, "ustar")]
        written += write_table(outdir, "des_vs_saltation", "\n".join(header) + "\n\n" + des_markdown(comps), drows,
                               prov)
    return written
