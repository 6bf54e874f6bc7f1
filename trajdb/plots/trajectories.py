"""Figs. 2.4-2.7 of the reference thesis: the time-step rule and trajectories by direct integration.

Fig. 2.4 evaluates the time-step rule; Figs. 2.5-2.7 draw paths integrated
beforehand (:func:`trajdb.reports.chapter2.trajectory_gallery`), not read
from a database.  Each function returns a :class:`matplotlib.figure.Figure`
built without pyplot.  Shared style: :mod:`trajdb.plots.style`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import xarray as xr
from matplotlib import colormaps
from matplotlib import colors as mcolors
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, Locator, NullFormatter

from trajdb.integrators.newmark import THESIS_RULE, TimeStepRule
from trajdb.plots.style import (
    CMAP,
    FONT,
    LABELS,
    PAGE_WIDTH,
    SMALL,
    InsufficientData,
    format_coord,
    label_contours_inside,
    log_levels,
    style_axes,
)

__all__ = ["FIG_2_5_7_E1", "FIG_2_5_7_THETA1", "FIG_2_5_7_PHI1", "fig_timestep_rule", "fig_trajectories"]

#: Ejection energies [J] and angles [degree] of Figs. 2.5-2.7 (from the captions:
#: six energies and "five equally spaced values of angles theta1 in [10, 80] and
#: phi1 in [0, 175]").
FIG_2_5_7_E1 = (1e-9, 5e-9, 1e-8, 5e-8, 1e-7, 5e-7)
FIG_2_5_7_THETA1 = tuple(float(v) for v in np.linspace(10.0, 80.0, 5))
FIG_2_5_7_PHI1 = tuple(float(v) for v in np.linspace(0.0, 175.0, 5))


# --------------------------------------------------------------------------
# Fig. 2.4: the time-step rule
# --------------------------------------------------------------------------

def fig_timestep_rule(rule: TimeStepRule = THESIS_RULE, *, d: Sequence[float] | None = None,
                      e1: Sequence[float] | None = None) -> Figure:
    """Fig. 2.4: the Newmark time step over (d, e1), Table 2.2 of the thesis.

    Left, dt as a colour map over the rectangle of the rule (log e1 axis,
    linear d axis) with labelled contours; right, dt against e1 for each
    diameter in ``d``.

    Parameters
    ----------
    rule : TimeStepRule
        The bilinear rule (default: the thesis's, Table 2.2).
    d : sequence of float [m], optional
        Diameters of the line plot (default: the Table 2.1 diameters 2e-4 ... 1e-3).
    e1 : sequence of float [J], optional
        Energies of the map's e-axis (default: 200 log-spaced values over the rule's range).

    Returns
    -------
    matplotlib.figure.Figure
    """
    e_axis = (np.logspace(math.log10(rule.e_min), math.log10(rule.e_max), 200)
              if e1 is None else np.asarray(e1, dtype=float))
    d_lines = np.linspace(rule.d_min, rule.d_max, 9) if d is None else np.asarray(d, dtype=float)
    d_axis = np.linspace(rule.d_min, rule.d_max, 100)
    E, D = np.meshgrid(e_axis, d_axis)
    dt = rule(D, E)

    fig = Figure(figsize=(PAGE_WIDTH, 2.9), layout="constrained")
    ax_map, ax_lines = fig.subplots(1, 2)
    norm = mcolors.LogNorm(vmin=float(dt.min()), vmax=float(dt.max()))
    ax_map.set_xscale("log")  # before the contour labels are placed in axes fractions
    mesh = ax_map.pcolormesh(E, D * 1e3, dt, cmap=CMAP, norm=norm, shading="auto", rasterized=True)
    levels = log_levels(float(dt.min()), float(dt.max()))
    levels = levels[(levels > dt.min()) & (levels < dt.max())]
    if levels.size:
        cs = ax_map.contour(E, D * 1e3, dt, levels=levels, colors="white", linewidths=0.6)
        label_contours_inside(ax_map, cs, fmt=lambda v: f"{v:.0e}", fontsize=6)
    ax_map.set_xlabel(LABELS["e1"], fontsize=FONT)
    ax_map.set_ylabel(r"$d$ [mm]", fontsize=FONT)
    ax_map.set_title("(a) time step over the rule's rectangle", fontsize=FONT)
    cb = fig.colorbar(mesh, ax=ax_map)
    cb.set_label(r"$\Delta t$ [s]", fontsize=FONT)
    cb.ax.tick_params(labelsize=SMALL)
    style_axes(ax_map)

    line_colors = _colors(len(d_lines))
    for dd, c in zip(d_lines, line_colors):
        ax_lines.plot(e_axis, rule(dd, e_axis), color=c, lw=1.2, label=f"{dd * 1e3:.1f}")
    ax_lines.set_xscale("log")
    ax_lines.set_yscale("log")
    ax_lines.set_xlabel(LABELS["e1"], fontsize=FONT)
    ax_lines.set_ylabel(r"$\Delta t$ [s]", fontsize=FONT)
    ax_lines.set_title(f"(b) per diameter (e-axis: {rule.e_axis})", fontsize=FONT)
    ax_lines.legend(title="d [mm]", fontsize=6, title_fontsize=6, ncols=2, frameon=False)
    ax_lines.grid(True, which="major", lw=0.3, alpha=0.5)
    style_axes(ax_lines)
    return fig


def _colors(n: int):
    """``n`` colours spread over :data:`CMAP` (its yellow end left out, for contrast)."""
    cmap = colormaps[CMAP]
    return [cmap(x) for x in (np.linspace(0.0, 0.9, n) if n > 1 else [0.4])]


# --------------------------------------------------------------------------
# Figs. 2.5-2.7: trajectories in the x-z plane and impact points in the x-y plane
# --------------------------------------------------------------------------

class SymlogDecades(Locator):
    """Ticks of a symlog axis: 0 and +-10^k for every decade k from ``smallest`` up, within the view.

    Every decade of both signs gets its tick (matplotlib's symlog locator
    thins them out when they are many); the plain-number labels of
    :func:`symlog_ticks` go with it.
    """

    def __init__(self, smallest: float):
        self.smallest = float(smallest)

    def __call__(self):
        return self.tick_values(*self.axis.get_view_interval())

    def tick_values(self, vmin, vmax):
        lo, hi = sorted((float(vmin), float(vmax)))
        top = max(abs(lo), abs(hi))
        ticks = [0.0] if lo <= 0.0 <= hi else []
        if top >= self.smallest:
            for k in range(round(math.log10(self.smallest)), math.floor(math.log10(top) + 1e-9) + 1):
                ticks += [v for v in (10.0 ** k, -(10.0 ** k)) if lo <= v <= hi]
        return np.array(sorted(ticks))


def symlog_ticks(axis, linthresh: float, label_from: float) -> None:
    """Label 0 and every decade from ``label_from`` up (both signs); unlabelled ticks at the decades
    from ``linthresh`` to ``label_from`` (there, next to 0, labels would run into each other)."""
    axis.set_major_locator(SymlogDecades(label_from))
    axis.set_minor_locator(SymlogDecades(linthresh))
    axis.set_major_formatter(FuncFormatter(lambda v, _pos: "0" if v == 0 else f"{v:g}".replace("-", "\u2212")))
    axis.set_minor_formatter(NullFormatter())


def fig_trajectories(paths: xr.Dataset, *, scale: str = "symlog", linthresh: float = 1e-3) -> Figure:
    """Figs. 2.5-2.7: trajectories of one grain size for several shear velocities.

    One column per ``u*``: the upper panel shows the paths projected on the
    x-z plane, the lower one the impact points on the x-y plane, coloured by
    e1.  The hops span several decades of length over the captions'
    energies, so by default the axes are symmetric-logarithmic (linear within
    ``linthresh`` of zero, logarithmic beyond), which keeps the short
    low-energy hops visible next to the long ones at the cost of distorting
    the path shapes; ``scale="linear"`` draws them true to shape (as in the
    thesis), with the short hops collapsed near the origin.

    Parameters
    ----------
    paths : xarray.Dataset
        The integrated paths (:func:`trajdb.reports.chapter2.trajectory_gallery`):
        ``x``, ``z`` [m] over (ustar, e1, theta1, phi1, point), NaN past each
        path's end, ``x_impact``, ``y_impact`` [m] over (ustar, e1, theta1,
        phi1); attributes ``d`` [m], ``z0`` [m] and ``method``.
    scale : {"symlog", "linear"}
        Scale of the x, y and z axes.
    linthresh : float [m]
        Half-width of the linear zone around zero of the "symlog" scale.

    Returns
    -------
    matplotlib.figure.Figure
    """
    if scale not in ("symlog", "linear"):
        raise ValueError(f"scale = {scale!r}; allowed: 'symlog', 'linear'")
    if any(paths.sizes.get(k, 0) == 0 for k in ("ustar", "e1", "theta1", "phi1")):
        raise InsufficientData("fig_trajectories needs at least one u*, e1, theta1 and phi1")
    ustars = [float(u) for u in paths["ustar"].values]
    e1 = np.asarray(paths["e1"].values, dtype=float)
    d, z0 = float(paths.attrs["d"]), float(paths.attrs["z0"])
    norm = mcolors.LogNorm(vmin=float(e1.min()), vmax=float(e1.max()) * (1.0001 if e1.size == 1 else 1))
    cmap = colormaps[CMAP]
    px = paths["x"].transpose("ustar", "e1", "theta1", "phi1", "point").values
    pz = paths["z"].transpose("ustar", "e1", "theta1", "phi1", "point").values
    ix = paths["x_impact"].transpose("ustar", "e1", "theta1", "phi1").values
    iy = paths["y_impact"].transpose("ustar", "e1", "theta1", "phi1").values

    ncols = len(ustars)
    fig = Figure(figsize=(min(PAGE_WIDTH, 2.4 * ncols + 0.4), 5.0), layout="constrained")
    axes = fig.subplots(2, ncols, squeeze=False, sharex="col", gridspec_kw={"height_ratios": (1, 1.25)})
    for j, u in enumerate(ustars):
        ax_xz, ax_xy = axes[0, j], axes[1, j]
        segments, seg_colors, impacts = [], [], []
        for a, e in enumerate(e1):
            for b in range(paths.sizes["theta1"]):
                for c in range(paths.sizes["phi1"]):
                    x, z = px[j, a, b, c], pz[j, a, b, c]
                    keep = np.isfinite(x)
                    segments.append(np.column_stack([x[keep], z[keep]]))
                    seg_colors.append(cmap(norm(e)))
                    impacts.append((ix[j, a, b, c], iy[j, a, b, c], e))
        # Draw the high energies first so the short low-energy paths stay on top.
        order = np.argsort([-imp[2] for imp in impacts], kind="stable")
        lc = LineCollection([segments[i] for i in order], colors=[seg_colors[i] for i in order],
                            linewidths=0.6, alpha=0.85)
        ax_xz.add_collection(lc)
        ax_xz.autoscale_view()
        ax_xz.set_ylim(bottom=0.0)
        imp = np.array(impacts)[order]
        sc = ax_xy.scatter(imp[:, 0], imp[:, 1], c=imp[:, 2], cmap=CMAP, norm=norm, s=6,
                           edgecolors="none")
        ax_xy.scatter([0.0], [0.0], marker="+", color="black", s=30, lw=0.8)
        ax_xz.set_title(rf"$d$ = {d:.1e} m, $u_*$ = {u:.2g} m/s", fontsize=FONT)
        ax_xy.set_xlabel(r"$x$ [m]", fontsize=FONT)
        if j == 0:
            ax_xz.set_ylabel(r"$z$ [m]", fontsize=FONT)
            ax_xy.set_ylabel(r"$y$ [m] (impact)", fontsize=FONT)
        for ax in (ax_xz, ax_xy):
            if scale == "symlog":
                ax.set_xscale("symlog", linthresh=linthresh, linscale=0.5)
                ax.set_yscale("symlog", linthresh=linthresh, linscale=0.5)
                # every decade labelled; on the narrow x axes not the +-linthresh pair flanking 0
                symlog_ticks(ax.xaxis, linthresh, label_from=10 * linthresh)
                symlog_ticks(ax.yaxis, linthresh, label_from=linthresh)
            ax.grid(True, lw=0.3, alpha=0.5)
            style_axes(ax)
            if scale == "symlog":
                ax.tick_params(axis="x", labelsize=SMALL - 1)  # six decades on a 2-inch axis
    # below the panels, leaving their symlog x axes the page width for a label at every decade
    cb = fig.colorbar(sc, ax=list(axes.ravel()), location="bottom", aspect=50, shrink=0.6)
    cb.set_label(LABELS["e1"], fontsize=FONT)
    cb.ax.tick_params(labelsize=SMALL)
    axes_text = f"; symlog axes, linear for |x| < {linthresh:g} m" if scale == "symlog" else ""
    fig.suptitle(f"Paths (top) and impact points (bottom), {format_coord('z0', z0)}, "
                 f"{paths.attrs['method']}{axes_text}", fontsize=FONT)
    return fig
