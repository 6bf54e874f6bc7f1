"""Figures of saltation with wind feedback: Q(u*), zq(u*), u*_s, the wind, against measurements.

* :func:`fig_q_measured`: Q(u*) of the model beside each measured data set
  and the published flux laws (:mod:`trajdb.fluxlaws`) for its grain size;
* :func:`fig_zq_measured`: the model's e-folding height zq against the measured
  (through each set's measurement operator where given, else the run's single fit);
* :func:`fig_q_profiles`: q(z) of the model and of the data per set, log-linear,
  with the span each experiment sampled marked;
* :func:`fig_zq_operators`: zq(u*) through the operators beside the measured zq;
* :func:`fig_sweep`: a u* sweep of the feedback model (Q with the
  u*^2 - u*_it^2 and u*^3 forms, zq, u*_s / u*_it, the near-bed grain speed);
* :func:`fig_profiles`: wind u(z) and grain-borne stress tau_p(z) of a sweep;
* :func:`fig_des_vs_saltation`: the discrete-event simulation with feedback
  against Algorithm 1.

:func:`trajdb.reports.validation.make_validation` and
:func:`trajdb.reports.feedback.make_feedback` run the studies and write the
figures, tables (Markdown, CSV) and NetCDF (``trajdb figures validation|feedback``).
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
import xarray as xr
from matplotlib import colormaps
from matplotlib.figure import Figure

from trajdb.fluxlaws import IMPACT_FLUID_RATIO, flux_law_table
from trajdb.physics import threshold_bagnold

__all__ = ["fig_q_measured", "fig_zq_measured", "fig_q_profiles", "fig_zq_operators", "fig_sweep", "fig_profiles",
           "fig_des_vs_saltation"]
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


def fig_zq_measured(comp: xr.Dataset, views: xr.Dataset | None = None) -> Figure:
    """zq of the model against the measured value, per point (log axes, 1:1 and x1.5 lines).

    With ``views`` (:func:`trajdb.studies.measured.operator_views`) the model's
    zq is the one through each set's operator (its views of kind
    "operator"); without, the run's own single fit (ln q below 10 cm), and the
    axis says so.
    """
    fig = Figure(figsize=(5, 4.5), layout="constrained")
    ax = fig.subplots()
    src = comp
    if views is not None and views.sizes.get("view", 0):
        src = views.where(views.kind == "operator", drop=True)
    for k, name in enumerate(dict.fromkeys(src.dataset.values)):
        sel = src.where(src.dataset == name, drop=True)
        ok = np.isfinite(sel.zq_measured.values) & np.isfinite(sel.zq_model.values)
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
    ax.set_ylabel("model zq through the set's operator [mm]" if src is not comp else
                  "model zq, single fit of ln q below 10 cm [mm]")
    ax.legend(fontsize=6)
    ax.set_title("e-folding height of q(z) (squares: wind tunnel, circles: field)", fontsize=8)
    return fig


def _label(ax, xlabel: str, ylabel: str, title: str) -> None:
    """One panel of a per-data-set grid: axis labels, title, grid and legend."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=8)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=5)


def _finish(fig: Figure, axes, used: int, title: str) -> Figure:
    """Hide the panels of ``axes`` past the ``used`` first ones and give ``fig`` its title."""
    for ax in axes[used:]:
        ax.set_axis_off()
    fig.suptitle(title, fontsize=9)
    return fig


def _grid(n):
    ncol = min(4, n)
    nrow = int(np.ceil(n / ncol))
    fig = Figure(figsize=(3.2 * ncol, 3.0 * nrow), layout="constrained")
    return fig, np.atleast_1d(fig.subplots(nrow, ncol, squeeze=False)).ravel()


def fig_q_profiles(comp: xr.Dataset, spans: Mapping[str, tuple], measured: Mapping[str, Sequence]) -> Figure:
    """q(z) per data set on log-linear axes: the model at each u* run, the data, the sampled span shaded.

    ``comp`` holds ``mass_flux`` (point, z); ``spans`` maps a set's label to
    (bottom, top [m], text, sensor heights [m] or ()) of its operator; ``measured`` maps a label to
    ``[(legend, z [m], q [kg m-2 s-1], style), ...]`` (a measured profile, or
    the exponential of the measured Q and zq where the file has no profile).
    """
    names = [n for n in dict.fromkeys(comp.dataset.values) if str(n) in spans]
    fig, axes = _grid(max(len(names), 1))
    z = comp.z.values * 100
    for ax, name in zip(axes, names):
        idx = np.flatnonzero(comp.dataset.values == name)
        u = comp.ustar.values[idx]
        cmap = colormaps["viridis"]
        for j, k in enumerate(idx):
            q = comp.mass_flux.values[k]
            c = cmap(j / max(len(idx) - 1, 1))
            ax.semilogx(np.where(q > 0, q, np.nan), z, "-", color=c, lw=1.0,
                        label=f"model u* = {u[j]:.2f}" if j in (0, len(idx) - 1) else None)
        for leg, zm, qm, style in measured.get(str(name), []):
            ax.semilogx(qm, np.asarray(zm) * 100, style, color="k", ms=3, lw=0.8, label=leg)
        lo, hi, text, sensors = spans[str(name)]
        ax.axhspan(lo * 100, hi * 100, color="tab:orange", alpha=0.15, label=f"sampled: {text}")
        for h in sensors:
            ax.axhline(h * 100, color="tab:orange", lw=0.8)
        ax.set_ylim(0, max(hi * 100 * 1.15, 10.0))
        _label(ax, "q [kg m-2 s-1]", "z [cm]", str(name))
    return _finish(fig, axes, len(names), "q(z): Algorithm 1 (lines, one per measured u*) and the data;\nshaded: "
                   "the heights the experiment sampled")


def fig_zq_operators(views: xr.Dataset) -> Figure:
    """zq(u*) per data set: the model through the set's operator (thick, with the fit's standard error), other
    readings and the single fit (thin), the measured zq (black)."""
    names = list(dict.fromkeys(views.dataset.values))
    fig, axes = _grid(max(len(names), 1))
    styles = {"operator": dict(ls="-", marker="o", lw=1.4), "sensitivity": dict(ls="--", marker=".", lw=0.8),
              "single fit": dict(ls=":", marker="x", lw=0.8, color="0.4")}
    for ax, name in zip(axes, names):
        sel = views.dataset.values == name
        for j, op in enumerate(dict.fromkeys(views.operator.values[sel])):
            m = np.flatnonzero(sel & (views.operator.values == op))
            m = m[np.argsort(views.ustar.values[m], kind="stable")]
            kind = str(views.kind.values[m][0])
            st = {"color": f"C{j}", **styles[kind]}
            err = views.zq_model_se.values[m] * 1e3 if kind == "operator" and "zq_model_se" in views else None
            ax.errorbar(views.ustar.values[m], views.zq_model.values[m] * 1e3, yerr=err, ms=4, capsize=2,
                        label=f"model: {op}", **st)
        m = sel & (views.kind.values == "operator")
        ax.plot(views.ustar.values[m], views.zq_measured.values[m] * 1e3, "s", color="k", ms=4, label="measured")
        ax.set_ylim(bottom=0)
        _label(ax, "u* [m s-1]", "zq [mm]", f"{name} ({views.role.values[sel][0]})")
    return _finish(fig, axes, len(names), "zq(u*) as each experiment measured it:\nmodel through the set's "
                   "measurement operator, measured (black)")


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
    b.set_ylabel("zq, single fit [mm]")
    b.set_title("e-folding height of q(z), single fit of ln q below 10 cm", fontsize=8)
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
