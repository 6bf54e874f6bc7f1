"""Figures 2.4-2.22 of the reference thesis (Chapter 2: trajectories, energy gain, vector field).

The ``fig_*`` functions take a trajectory database (the :class:`xarray.Dataset`
of :func:`trajdb.database.open_database`) or plain parameters where a figure
needs direct integration (Figs. 2.4-2.7), and return a
:class:`matplotlib.figure.Figure` built without pyplot (no global state, no
display, no I/O).  :func:`make_chapter2` opens a database, draws every figure
and writes them into a folder.

Conventions shared by every figure:

* one colour map (:data:`CMAP`, viridis) for every colour scale, with a
  logarithmic norm for energies, lengths, times and the energy gain;
* energies on logarithmic axes;
* the thesis's red lines: the 1 cm displacement, the ``z_max = d`` height and
  the ``e0/e1 = 1`` edge of the energy-gain region (:data:`RED`); the
  energy-loss region (``e0/e1 < 1``) is stippled and its contour lines dotted;
* sized for print: a single panel fits a paper column (:data:`COLUMN_WIDTH`),
  a grid of small multiples the page width (:data:`PAGE_WIDTH`), with 7-8 pt
  text.

Where a database lacks a value a figure asks for (a ``d`` or ``u*`` not on
its grid), the nearest value on the grid is used, a warning is logged and the
title says "nearest to ...".  A figure that cannot be drawn at all from the
database (fewer than two ``e1`` or ``theta1`` values, say) raises
:class:`InsufficientData`; :func:`make_chapter2` logs it and skips that figure.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr
from matplotlib import colormaps
from matplotlib import colors as mcolors
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, LogLocator, MultipleLocator

from trajdb.integrators.newmark import THESIS_RULE, TimeStepRule
from trajdb.physics import Physics
from trajdb.trajectory import Integrator, trajectory_path

__all__ = [
    "CMAP",
    "RED",
    "COLUMN_WIDTH",
    "PAGE_WIDTH",
    "InsufficientData",
    "auto_levels",
    "default_levels",
    "FIG_2_5_7_E1",
    "FIG_2_5_7_THETA1",
    "FIG_2_5_7_PHI1",
    "fig_timestep_rule",
    "fig_trajectories",
    "fig_contours",
    "fig_energy_gain",
    "fig_inputs",
    "fig_outputs",
    "fig_vector_field",
    "make_chapter2",
]

log = logging.getLogger(__name__)

#: The one colour map of every Chapter 2 figure.
CMAP = "viridis"
#: Colour of the thesis's reference lines (1 cm, z_max = d, e0/e1 = 1).
RED = "red"
#: Width of a paper column and of a full page [inch].
COLUMN_WIDTH = 3.5
PAGE_WIDTH = 7.2
_FONT = 8.0
_SMALL = 7.0

#: Ejection energies [J] and angles [degree] of Figs. 2.5-2.7 (from the captions:
#: six energies and "five equally spaced values of angles theta1 in [10, 80] and
#: phi1 in [0, 175]").
FIG_2_5_7_E1 = (1e-9, 5e-9, 1e-8, 5e-8, 1e-7, 5e-7)
FIG_2_5_7_THETA1 = tuple(float(v) for v in np.linspace(10.0, 80.0, 5))
FIG_2_5_7_PHI1 = tuple(float(v) for v in np.linspace(0.0, 175.0, 5))

#: Thesis roughness length [m] (Table 2.1).
_THESIS_Z0 = 1e-3

_LABELS = {
    "e1": r"$e_1$ [J]",
    "theta1": r"$\theta_1$ [deg]",
    "phi1": r"$\varphi_1$ [deg]",
    "e0": r"$e_0$ [J]",
    "theta0": r"$\theta_0$ [deg]",
    "phi0": r"$\varphi_0$ [deg]",
    "hop_length": "displacement [m]",
    "x_impact": r"$x$ at impact [m]",
    "y_impact": r"$y$ at impact [m]",
    "z_max": r"maximum height $z_{max}$ [m]",
    "t_impact": "impact time [s]",
    "energy_gain": r"energy gain $e_0/e_1$ [1]",
    "d": r"$d$ [m]",
    "ustar": r"$u_*$ [m/s]",
}
_TITLES = {
    "hop_length": "Displacement",
    "z_max": "Maximum height",
    "t_impact": "Impact time",
    "energy_gain": r"Energy gain $e_0/e_1$",
}
#: Default red line of each contour variable: a value in the variable's units,
#: "d" (the panel's grain diameter) or None.
_RED_LINE: dict[str, Any] = {"hop_length": 0.01, "z_max": "d", "energy_gain": 1.0}
_RED_LINE_TEXT = {"hop_length": "red: 1 cm", "z_max": r"red: $z_{max} = d$",
                  "energy_gain": r"red: $e_0/e_1 = 1$, dotted: loss region"}
_LOG_AXES = ("e1", "d", "z0")  # nearest-value search in log10 along these


class InsufficientData(ValueError):
    """The dataset lacks what a figure needs (too few grid values, no landed grains)."""


# --------------------------------------------------------------------------
# Small helpers: formatting, selection, levels, axes style
# --------------------------------------------------------------------------

def _fmt(name: str, value: float) -> str:
    """'d = 5.0e-04 m' style text for a coordinate value."""
    if name == "d":
        return rf"$d$ = {value:.1e} m"
    if name == "ustar":
        return rf"$u_*$ = {value:.2g} m/s"
    if name == "phi1":
        return rf"$\varphi_1$ = {value:g}°"
    if name == "theta1":
        return rf"$\theta_1$ = {value:g}°"
    if name == "z0":
        return rf"$z_0$ = {value:.0e} m"
    if name == "e1":
        return rf"$e_1$ = {value:.0e} J"
    return f"{name} = {value:g}"


def _nearest(ds: xr.Dataset, name: str, value: float | None) -> tuple[float, str]:
    """The grid value of ``name`` nearest to ``value``, and a title note if it differs.

    ``value=None`` takes the only value of the axis (the first, with a
    warning, if there are several).
    """
    axis = np.asarray(ds[name].values, dtype=float)
    if axis.size == 0:
        raise InsufficientData(f"the database has no {name} values")
    if value is None:
        if axis.size > 1:
            log.warning("%s not given and the database has %d values; using the first, %g",
                        name, axis.size, axis[0])
        return float(axis[0]), ""
    value = float(value)
    if name in _LOG_AXES and value > 0 and np.all(axis > 0):
        i = int(np.argmin(np.abs(np.log10(axis) - math.log10(value))))
    else:
        i = int(np.argmin(np.abs(axis - value)))
    chosen = float(axis[i])
    if math.isclose(chosen, value, rel_tol=1e-6, abs_tol=1e-12):
        return chosen, ""
    log.warning("%s = %g is not in the database; using the nearest value %g", name, value, chosen)
    return chosen, f"nearest to {value:g}"


def _nearest_many(ds: xr.Dataset, name: str, values: Sequence[float] | None) -> list[tuple[float, str]]:
    """Grid values for each of ``values`` (all grid values if None), duplicates dropped."""
    if values is None:
        return [(float(v), "") for v in np.asarray(ds[name].values, dtype=float)]
    out: list[tuple[float, str]] = []
    for v in values:
        chosen, note = _nearest(ds, name, v)
        if all(chosen != c for c, _ in out):
            out.append((chosen, note))
        else:
            log.warning("%s = %g maps onto %g, already shown; panel dropped", name, v, chosen)
    return out


def _with_note(text: str, note: str) -> str:
    return f"{text} ({note})" if note else text


def _landed(ds: xr.Dataset, variable: str) -> xr.DataArray:
    """``ds[variable]`` with NaN wherever the grain did not land (status != 0)."""
    da = ds[variable]
    if "status" in ds:
        da = da.where(ds["status"] == 0)
    return da


def _log_levels(vmin: float, vmax: float, mantissas=(1.0, 2.0, 5.0)) -> np.ndarray:
    """Levels m * 10**k covering [vmin, vmax] (vmin > 0): one at or below vmin, one at or above vmax."""
    if not (vmin > 0 and np.isfinite(vmin) and np.isfinite(vmax)):
        raise InsufficientData("no positive finite values to draw")
    if vmax <= vmin:
        vmax = vmin * 1.01
    lo, hi = math.floor(math.log10(vmin)), math.ceil(math.log10(vmax))
    cand = np.array(sorted(m * 10.0 ** k for k in range(lo - 1, hi + 1) for m in mantissas))
    i0 = max(int(np.searchsorted(cand, vmin * (1 + 1e-12), side="right")) - 1, 0)
    i1 = min(int(np.searchsorted(cand, vmax * (1 - 1e-12), side="left")), cand.size - 1)
    levels = cand[i0:i1 + 1]
    return levels if levels.size >= 2 else np.array([cand[i0], cand[i0 + 1]])


def auto_levels(values, mantissas=(1.0, 2.0, 5.0)) -> np.ndarray:
    """Logarithmic contour levels (1-2-5 per decade) covering the finite positive ``values``."""
    a = np.asarray(values, dtype=float)
    a = a[np.isfinite(a) & (a > 0)]
    if a.size == 0:
        raise InsufficientData("no positive finite values to draw")
    return _log_levels(float(a.min()), float(a.max()), mantissas)


#: Mantissas of the energy-gain levels: the R10 series (10 per decade), fine
#: enough to show the structure between e0/e1 = 0.5 and 3.
_R10 = (1.0, 1.25, 1.6, 2.0, 2.5, 3.2, 4.0, 5.0, 6.3, 8.0)
#: Lowest energy-gain level drawn by default [1]; smaller gains share the lowest colour.
_GAIN_FLOOR = 0.1


def default_levels(variable: str, values) -> np.ndarray:
    """Default filled-contour levels of ``variable`` covering ``values``.

    The energy gain gets 10 levels per decade from 0.1 up (lower gains are
    drawn in the lowest colour); every other variable 1-2-5 per decade.
    """
    if variable == "energy_gain":
        a = np.asarray(values, dtype=float)
        a = a[np.isfinite(a) & (a > 0)]
        if a.size == 0:
            raise InsufficientData("no positive finite values to draw")
        return auto_levels(np.clip(a, _GAIN_FLOOR, None), mantissas=_R10)
    return auto_levels(values)


def _line_levels(levels: np.ndarray) -> np.ndarray:
    """The 1-2-5 members of ``levels`` (all of them when it has few): where lines are drawn."""
    if levels.size <= 16:
        return levels
    mant = levels / 10.0 ** np.floor(np.log10(levels) + 1e-12)
    keep = np.isclose(mant, 1.0) | np.isclose(mant, 2.0) | np.isclose(mant, 5.0)
    return levels[keep] if keep.sum() >= 2 else levels


def _style(ax) -> None:
    ax.tick_params(labelsize=_SMALL, which="both")


def _log10_ticks(axis) -> None:
    """Label a log10-valued axis as powers of ten (a log axis drawn in log10 coordinates)."""
    axis.set_major_locator(MultipleLocator(1.0))
    axis.set_major_formatter(FuncFormatter(lambda v, _: rf"$10^{{{v:.0f}}}$" if abs(v - round(v)) < 1e-9 else ""))


def _grid_shape(n: int) -> tuple[int, int]:
    ncols = {1: 1, 2: 2, 3: 3, 4: 2, 5: 3, 6: 3, 9: 3}.get(n, 4)
    return math.ceil(n / ncols), ncols


def _panel_grid(n: int, panel_height: float, *, sharex=True, sharey=True, subplot_kw=None,
                width: float = PAGE_WIDTH):
    """A constrained-layout Figure with ``n`` panels; extra grid cells are removed."""
    nrows, ncols = _grid_shape(n)
    fig = Figure(figsize=(width if ncols > 1 else COLUMN_WIDTH + 0.6, panel_height * nrows + 0.5),
                 layout="constrained")
    axes = fig.subplots(nrows, ncols, sharex=sharex, sharey=sharey, squeeze=False,
                        subplot_kw=subplot_kw)
    flat = list(axes.ravel())
    for ax in flat[n:]:
        ax.remove()
    return fig, flat[:n], nrows, ncols


def _require_axes(ds: xr.Dataset, *names: str) -> None:
    for name in names:
        if name not in ds.dims or ds.sizes[name] < 2:
            raise InsufficientData(f"the figure needs at least two {name} values; "
                                   f"the database has {ds.sizes.get(name, 0)}")


def _fixed_selection(ds: xr.Dataset, fixed: dict[str, float | None]) -> tuple[dict[str, float], list[str]]:
    """Nearest grid values of the fixed coordinates, and their title texts."""
    sel, texts = {}, []
    for name, value in fixed.items():
        chosen, note = _nearest(ds, name, value)
        sel[name] = chosen
        texts.append(_with_note(_fmt(name, chosen), note))
    return sel, texts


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
    mesh = ax_map.pcolormesh(E, D * 1e3, dt, cmap=CMAP, norm=norm, shading="auto", rasterized=True)
    levels = _log_levels(float(dt.min()), float(dt.max()))
    levels = levels[(levels > dt.min()) & (levels < dt.max())]
    if levels.size:
        cs = ax_map.contour(E, D * 1e3, dt, levels=levels, colors="white", linewidths=0.6)
        ax_map.clabel(cs, fmt=lambda v: f"{v:.0e}", fontsize=6)
    ax_map.set_xscale("log")
    ax_map.set_xlabel(_LABELS["e1"], fontsize=_FONT)
    ax_map.set_ylabel(r"$d$ [mm]", fontsize=_FONT)
    ax_map.set_title("(a) time step over the rule's rectangle", fontsize=_FONT)
    cb = fig.colorbar(mesh, ax=ax_map)
    cb.set_label(r"$\Delta t$ [s]", fontsize=_FONT)
    cb.ax.tick_params(labelsize=_SMALL)
    _style(ax_map)

    line_colors = _colors(len(d_lines))
    for dd, c in zip(d_lines, line_colors):
        ax_lines.plot(e_axis, rule(dd, e_axis), color=c, lw=1.2, label=f"{dd * 1e3:.1f}")
    ax_lines.set_xscale("log")
    ax_lines.set_yscale("log")
    ax_lines.set_xlabel(_LABELS["e1"], fontsize=_FONT)
    ax_lines.set_ylabel(r"$\Delta t$ [s]", fontsize=_FONT)
    ax_lines.set_title(f"(b) per diameter (e-axis: {rule.e_axis})", fontsize=_FONT)
    ax_lines.legend(title="d [mm]", fontsize=6, title_fontsize=6, ncols=2, frameon=False)
    ax_lines.grid(True, which="major", lw=0.3, alpha=0.5)
    _style(ax_lines)
    return fig


def _colors(n: int):
    """``n`` colours spread over :data:`CMAP` (its yellow end left out, for contrast)."""
    cmap = colormaps[CMAP]
    return [cmap(x) for x in (np.linspace(0.0, 0.9, n) if n > 1 else [0.4])]


# --------------------------------------------------------------------------
# Figs. 2.5-2.7: trajectories in the x-z plane and impact points in the x-y plane
# --------------------------------------------------------------------------

def _symlog_label(every: int):
    """Tick labels of a symlog axis as plain numbers; only every ``every``-th decade labelled."""
    def label(v, _pos):
        if v == 0:
            return "0"
        k = math.log10(abs(v))
        if abs(k - round(k)) > 1e-9 or round(k) % every:
            return ""
        return f"{v:g}"
    return label


def _decimate(n: int, max_points: int) -> np.ndarray:
    if n <= max_points:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, max_points).round().astype(int))


def fig_trajectories(d: float, ustars: Sequence[float] = (0.3, 0.5, 0.7), *,
                     e1: Sequence[float] = FIG_2_5_7_E1,
                     theta1: Sequence[float] = FIG_2_5_7_THETA1,
                     phi1: Sequence[float] = FIG_2_5_7_PHI1,
                     z0: float = _THESIS_Z0, method: str | Integrator = "newmark",
                     physics: Physics | None = None, max_points: int = 300,
                     scale: str = "symlog", linthresh: float = 1e-3,
                     **method_params) -> Figure:
    """Figs. 2.5-2.7: trajectories of one grain size for several shear velocities.

    One column per ``u*``: the upper panel shows the paths projected on the
    x-z plane, the lower one the impact points on the x-y plane.  Every
    combination of ``e1``, ``theta1`` and ``phi1`` is integrated with
    :func:`trajdb.trajectory_path` (a direct integration, not the database),
    coloured by e1.  The hops span several decades of length over the
    captions' energies, so by default the axes are symmetric-logarithmic
    (linear within ``linthresh`` of zero, logarithmic beyond), which keeps
    the short low-energy hops visible next to the long ones at the cost of
    distorting the path shapes; ``scale="linear"`` draws them true to shape
    (as in the thesis), with the short hops collapsed near the origin.

    Parameters
    ----------
    d : float [m]
        Grain diameter (thesis: 3e-4, 5e-4, 8e-4 for Figs. 2.5, 2.6, 2.7).
    ustars : sequence of float [m s-1]
        Shear velocities, one column each.
    e1 : sequence of float [J]
        Ejection energies (default: the captions' six).
    theta1, phi1 : sequence of float [degree]
        Ejection angles (default: five equally spaced in [10, 80] and [0, 175]).
    z0 : float [m]
        Roughness length.
    method : {"newmark", "adaptive"} or Integrator
        Integration method.  The default, "newmark" with the Table 2.2
        time-step rule, follows the thesis; "adaptive" is faster and as
        accurate (its paths are drawn through its accepted steps, so they
        look coarser).
    physics : Physics, optional
        Air and sand properties (thesis defaults).
    max_points : int
        Points kept per drawn path (paths are decimated for drawing; the
        impact point is always kept).
    scale : {"symlog", "linear"}
        Scale of the x, y and z axes.
    linthresh : float [m]
        Half-width of the linear zone around zero of the "symlog" scale.
    **method_params
        Parameters of :class:`~trajdb.trajectory.Integrator` (``t_max``, ``rule`` ...).

    Returns
    -------
    matplotlib.figure.Figure
    """
    if scale not in ("symlog", "linear"):
        raise ValueError(f"scale = {scale!r}; allowed: 'symlog', 'linear'")
    ustars = [float(u) for u in ustars]
    e1 = np.asarray(e1, dtype=float)
    if not ustars or e1.size == 0 or len(theta1) == 0 or len(phi1) == 0:
        raise InsufficientData("fig_trajectories needs at least one u*, e1, theta1 and phi1")
    norm = mcolors.LogNorm(vmin=float(e1.min()), vmax=float(e1.max()) * (1.0001 if e1.size == 1 else 1))
    cmap = colormaps[CMAP]

    ncols = len(ustars)
    fig = Figure(figsize=(min(PAGE_WIDTH, 2.4 * ncols + 1.0), 4.6), layout="constrained")
    axes = fig.subplots(2, ncols, squeeze=False, sharex="col", gridspec_kw={"height_ratios": (1, 1.25)})
    for j, u in enumerate(ustars):
        ax_xz, ax_xy = axes[0, j], axes[1, j]
        segments, seg_colors, impacts = [], [], []
        for e in e1:
            for th in theta1:
                for ph in phi1:
                    p = trajectory_path(float(e), float(th), float(ph), float(d), u, float(z0),
                                        method=method, physics=physics, **method_params)
                    x, y, z = p["x"].values, p["y"].values, p["z"].values
                    keep = _decimate(x.size, max_points)
                    segments.append(np.column_stack([x[keep], z[keep]]))
                    seg_colors.append(cmap(norm(e)))
                    impacts.append((x[-1], y[-1], e))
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
        ax_xz.set_title(rf"$d$ = {d:.1e} m, $u_*$ = {u:.2g} m/s", fontsize=_FONT)
        ax_xy.set_xlabel(r"$x$ [m]", fontsize=_FONT)
        if j == 0:
            ax_xz.set_ylabel(r"$z$ [m]", fontsize=_FONT)
            ax_xy.set_ylabel(r"$y$ [m] (impact)", fontsize=_FONT)
        for ax in (ax_xz, ax_xy):
            if scale == "symlog":
                ax.set_xscale("symlog", linthresh=linthresh, linscale=0.5)
                ax.set_yscale("symlog", linthresh=linthresh, linscale=0.5)
                ax.xaxis.set_major_formatter(FuncFormatter(_symlog_label(every=2)))
                ax.yaxis.set_major_formatter(FuncFormatter(_symlog_label(every=1)))
            ax.grid(True, lw=0.3, alpha=0.5)
            _style(ax)
    cb = fig.colorbar(sc, ax=list(axes.ravel()), aspect=30)
    cb.set_label(_LABELS["e1"], fontsize=_FONT)
    cb.ax.tick_params(labelsize=_SMALL)
    name = method.method if isinstance(method, Integrator) else method
    axes_text = f"; symlog axes, linear for |x| < {linthresh:g} m" if scale == "symlog" else ""
    fig.suptitle(f"Paths (top) and impact points (bottom), {_fmt('z0', float(z0))}, {name}{axes_text}",
                 fontsize=_FONT)
    return fig


# --------------------------------------------------------------------------
# Figs. 2.8-2.16: contour maps over (e1, theta1)
# --------------------------------------------------------------------------

def fig_contours(ds: xr.Dataset, variable: str, *, vary: str = "ustar",
                 values: Sequence[float] | None = None, d: float | None = 5e-4,
                 ustar: float | None = 0.5, phi1: float | None = 0.0,
                 z0: float | None = _THESIS_Z0, levels: Sequence[float] | None = None,
                 red_line: float | str | None = "default", label: str | None = None) -> Figure:
    """Figs. 2.8-2.16: contour maps of a database variable over (e1, theta1).

    One panel per value of ``vary``; the other coordinates are fixed (nearest
    grid value).  Filled log-spaced contours share one colour scale across the
    panels; a red line marks the thesis's reference value: 1 cm for the
    displacement (Figs. 2.8, 2.9), ``z_max = d`` for the maximum height
    (2.10, 2.11, ``d`` of each panel), ``e0/e1 = 1`` for the energy gain
    (2.14-2.16; the loss region e0/e1 < 1 is stippled and its contour lines
    are dotted).  Grains that
    did not land (status != 0) are left blank.

    Parameters
    ----------
    ds : xarray.Dataset
        A trajectory database (dims e1, theta1, phi1, d, ustar, z0).
    variable : str
        A positive database variable: ``"hop_length"`` (displacement [m]),
        ``"z_max"`` [m], ``"t_impact"`` [s], ``"energy_gain"`` [1], ``"e0"`` [J] ...
    vary : {"ustar", "d", "phi1", "z0"}
        The coordinate that changes from panel to panel.
    values : sequence of float, optional
        Its values (nearest grid values; default: all values in ``ds``).
    d : float [m], optional
        Grain diameter when ``vary != "d"`` (thesis: 5e-4 or 7e-4).
    ustar : float [m s-1], optional
        Shear velocity when ``vary != "ustar"`` (thesis: 0.5 or 0.7).
    phi1 : float [degree], optional
        Ejection azimuth when ``vary != "phi1"`` (thesis: 0, along the wind).
    z0 : float [m], optional
        Roughness length (None: the database's only value).
    levels : sequence of float, optional
        Filled-contour levels in the variable's units (default:
        :func:`default_levels` of the values shown; values outside take the
        end colours).  Contour lines are drawn at the 1-2-5 members.  Pass the same levels to several calls
        to compare figures.
    red_line : float, "d", None or "default"
        The red reference contour: a value in the variable's units, ``"d"``
        (the panel's diameter, for z_max), None (none), or "default" (the
        thesis's line for ``variable``, if any).
    label : str, optional
        Colour-bar label (default: the variable's name and units).

    Returns
    -------
    matplotlib.figure.Figure
    """
    if variable not in ds:
        raise InsufficientData(f"the database has no variable {variable!r}")
    if vary not in ("ustar", "d", "phi1", "z0"):
        raise ValueError(f"vary = {vary!r}; allowed: 'ustar', 'd', 'phi1', 'z0'")
    _require_axes(ds, "e1", "theta1")
    if red_line == "default":
        red_line = _RED_LINE.get(variable)
    fixed = {k: v for k, v in (("d", d), ("ustar", ustar), ("phi1", phi1), ("z0", z0)) if k != vary}
    sel, fixed_texts = _fixed_selection(ds, fixed)
    panels = _nearest_many(ds, vary, values)
    if not panels:
        raise InsufficientData(f"no {vary} values to draw")

    sub = _landed(ds, variable).sel(sel)
    planes = [sub.sel({vary: v}).transpose("theta1", "e1").values for v, _ in panels]
    if levels is None:
        levels = default_levels(variable, np.concatenate([p.ravel() for p in planes]))
    levels = np.asarray(levels, dtype=float)
    if levels.size < 2 or np.any(levels <= 0) or np.any(np.diff(levels) <= 0):
        raise ValueError(f"levels must be at least two increasing positive values, got {levels!r}")
    lines = _line_levels(levels)
    norm = mcolors.LogNorm(vmin=float(levels[0]), vmax=float(levels[-1]))
    e1v = ds["e1"].values
    th1v = ds["theta1"].values

    fig, axes, nrows, ncols = _panel_grid(len(panels), 1.75)
    filled = None
    for k, (ax, (v, note), Z) in enumerate(zip(axes, panels, planes)):
        Zm = np.ma.masked_invalid(Z)
        _style(ax)
        ax.set_xscale("log")
        ax.set_title(_with_note(_fmt(vary, v), note), fontsize=_FONT, pad=2)
        if Zm.count() == 0:
            ax.text(0.5, 0.5, "no landed grains", transform=ax.transAxes, ha="center",
                    va="center", fontsize=_SMALL)
        else:
            filled = ax.contourf(e1v, th1v, Zm, levels=levels, norm=norm, cmap=CMAP, extend="both")
            zmin, zmax = float(Zm.min()), float(Zm.max())
            inner = lines[(lines > zmin) & (lines < zmax)]
            if variable == "energy_gain":
                loss, gain = inner[inner < 1.0], inner[inner > 1.0]
                if zmin < 1.0:  # the loss region, stippled
                    stipple = ax.contourf(e1v, th1v, Zm, levels=[0.0, 1.0], colors="none",
                                          hatches=[".."])
                    if hasattr(stipple, "set_hatch_linewidth"):  # matplotlib >= 3.10
                        stipple.set_hatch_linewidth(0.3)
                        stipple.set_hatchcolor((0.0, 0.0, 0.0, 0.55))
                if loss.size:
                    ax.contour(e1v, th1v, Zm, levels=loss, colors="k", linewidths=0.6,
                               linestyles=":")
                if gain.size:
                    ax.contour(e1v, th1v, Zm, levels=gain, colors="k", linewidths=0.4,
                               linestyles="-")
            elif inner.size:
                ax.contour(e1v, th1v, Zm, levels=inner, colors="k", linewidths=0.3, alpha=0.6)
            red = v if red_line == "d" and vary == "d" else sel.get("d") if red_line == "d" else red_line
            if red is not None and zmin < red < zmax:
                ax.contour(e1v, th1v, Zm, levels=[float(red)], colors=RED, linewidths=1.3)
        if k % ncols == 0:
            ax.set_ylabel(_LABELS["theta1"], fontsize=_FONT)
        if k >= len(axes) - ncols:
            ax.set_xlabel(_LABELS["e1"], fontsize=_FONT)
            ax.xaxis.set_tick_params(labelbottom=True)
        ax.xaxis.set_major_locator(LogLocator(base=10.0, numticks=10))
    # Bottom-row labels for panels above a removed cell.
    for k, ax in enumerate(axes):
        if k + ncols >= len(axes) and not ax.get_xlabel():
            ax.set_xlabel(_LABELS["e1"], fontsize=_FONT)
            ax.xaxis.set_tick_params(labelbottom=True)
    if filled is None:
        raise InsufficientData(f"no landed grains to draw {variable} for these values")
    cb = fig.colorbar(filled, ax=axes, aspect=30, shrink=0.95)
    cb.set_label(label or _LABELS.get(variable, variable), fontsize=_FONT)
    cb.ax.tick_params(labelsize=_SMALL)
    cb.set_ticks(lines)
    cb.ax.yaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x:g}"))
    title = f"{_TITLES.get(variable, variable)}: " + ", ".join(fixed_texts)
    if red_line is not None and variable in _RED_LINE_TEXT:
        title += f"  ({_RED_LINE_TEXT[variable]})"
    fig.suptitle(title, fontsize=_FONT)
    return fig


def fig_energy_gain(ds: xr.Dataset, *, vary: str = "phi1", values: Sequence[float] | None = None,
                    d: float | None = 5e-4, ustar: float | None = 0.5, phi1: float | None = 0.0,
                    z0: float | None = _THESIS_Z0, levels: Sequence[float] | None = None) -> Figure:
    """Figs. 2.14-2.16: the energy gain e0/e1 over (e1, theta1).

    ``vary="phi1"`` (Fig. 2.14: one panel per ejection azimuth, fixed d and
    u*), ``vary="ustar"`` (Fig. 2.15, phi1 = 0, fixed d) or ``vary="d"``
    (Fig. 2.16, phi1 = 0, fixed u*).  The gain region (e0/e1 > 1) is enclosed
    in red; the loss region is stippled and its contour lines are dotted.  See
    :func:`fig_contours` for the parameters (units: d [m], ustar [m s-1],
    phi1 [degree], z0 [m], levels [1]).

    Returns
    -------
    matplotlib.figure.Figure
    """
    return fig_contours(ds, "energy_gain", vary=vary, values=values, d=d, ustar=ustar,
                        phi1=phi1, z0=z0, levels=levels)


# --------------------------------------------------------------------------
# Figs. 2.18-2.20: inputs and outputs of the trajectory function
# --------------------------------------------------------------------------

def _scatter3d(ax, e, theta, phi, color_e1, norm, names=("e1", "theta1", "phi1"), elim=None):
    ok = np.isfinite(e) & (e > 0) & np.isfinite(theta) & np.isfinite(phi)
    sc = ax.scatter(np.log10(e[ok]), theta[ok], phi[ok], c=color_e1[ok], cmap=CMAP, norm=norm,
                    s=2.5, depthshade=False, edgecolors="none")
    if elim is None:
        le = np.log10(e[ok]) if ok.any() else np.array([-9.0, -5.0])
        elim = (float(le.min()) - 0.2, float(le.max()) + 0.2)
    if elim[1] - elim[0] < 1.0:
        mid = 0.5 * (elim[0] + elim[1])
        elim = (mid - 0.5, mid + 0.5)
    ax.set_xlim(*elim)
    _log10_ticks(ax.xaxis)
    ax.xaxis.set_major_locator(MultipleLocator(1.0 if elim[1] - elim[0] <= 4.5 else 2.0))
    ax.set_xlabel(_LABELS[names[0]], fontsize=_SMALL, labelpad=-4)
    ax.set_ylabel(_LABELS[names[1]], fontsize=_SMALL, labelpad=-4)
    ax.set_zlabel(_LABELS[names[2]], fontsize=_SMALL, labelpad=-4)
    ax.set_ylim(0, 90)
    ax.set_zlim(0, 180)
    ax.yaxis.set_major_locator(MultipleLocator(30))
    ax.zaxis.set_major_locator(MultipleLocator(60))
    ax.tick_params(labelsize=6, pad=-2)
    ax.view_init(elev=22, azim=-58)
    ax.set_box_aspect(None, zoom=0.85)  # room for the z label inside the panel
    return sc


def _input_grid(ds: xr.Dataset):
    e1, th, ph = np.meshgrid(ds["e1"].values, ds["theta1"].values, ds["phi1"].values, indexing="ij")
    return e1, th, ph


def fig_inputs(ds: xr.Dataset) -> Figure:
    """Fig. 2.18: the ejection conditions (e1, theta1, phi1) of the database.

    A 3-D scatter of the grid nodes (e1 on a log axis), coloured by e1 like
    the outputs of :func:`fig_outputs`.

    Parameters
    ----------
    ds : xarray.Dataset
        A trajectory database (only its e1 [J], theta1 and phi1 [degree] axes are used).

    Returns
    -------
    matplotlib.figure.Figure
    """
    e1, th, ph = (a.ravel() for a in _input_grid(ds))
    norm = mcolors.LogNorm(vmin=float(e1.min()), vmax=float(e1.max()) * (1.0001 if e1.min() == e1.max() else 1))
    fig = Figure(figsize=(COLUMN_WIDTH + 0.6, 3.3), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    sc = _scatter3d(ax, e1, th, ph, e1, norm)
    cb = fig.colorbar(sc, ax=ax, shrink=0.6, pad=0.08)
    cb.set_label(_LABELS["e1"], fontsize=_FONT)
    cb.ax.tick_params(labelsize=_SMALL)
    fig.suptitle(f"Ejection conditions of the database ({e1.size} per d, u*, z0)", fontsize=_FONT)
    return fig


def fig_outputs(ds: xr.Dataset, *, ustar: float | None = 0.5, d: Sequence[float] | None = None,
                z0: float | None = _THESIS_Z0) -> Figure:
    """Figs. 2.19, 2.20: impact conditions (e0, theta0, phi0) for each grain diameter.

    One 3-D scatter per diameter (e0 on a log axis), every point coloured by
    the ejection energy e1 of its grain (as in :func:`fig_inputs`), so each
    output can be traced back to its input.

    Parameters
    ----------
    ds : xarray.Dataset
        A trajectory database.
    ustar : float [m s-1], optional
        Shear velocity (thesis: 0.5 for Fig. 2.19, 0.7 for Fig. 2.20; nearest grid value).
    d : sequence of float [m], optional
        Diameters, one panel each (default: all in ``ds``).
    z0 : float [m], optional
        Roughness length (None: the database's only value).

    Returns
    -------
    matplotlib.figure.Figure
    """
    sel, fixed_texts = _fixed_selection(ds, {"ustar": ustar, "z0": z0})
    panels = _nearest_many(ds, "d", d)
    e1_grid = _input_grid(ds)[0]
    norm = mcolors.LogNorm(vmin=float(e1_grid.min()),
                           vmax=float(e1_grid.max()) * (1.0001 if e1_grid.min() == e1_grid.max() else 1))
    fig, axes, nrows, ncols = _panel_grid(len(panels), 2.2, sharex=False, sharey=False,
                                          subplot_kw={"projection": "3d"})
    fig.get_layout_engine().set(wspace=0.12, hspace=0.02)
    sub = ds.sel(sel)
    le0 = np.log10(_landed(sub.sel(d=[v for v, _ in panels]), "e0").values)
    le0 = le0[np.isfinite(le0)]
    elim = (float(le0.min()) - 0.2, float(le0.max()) + 0.2) if le0.size else None
    sc = None
    for ax, (dv, note) in zip(axes, panels):
        p = sub.sel(d=dv)
        vals = [_landed(p, v).transpose("e1", "theta1", "phi1").values.ravel()
                for v in ("e0", "theta0", "phi0")]
        sc = _scatter3d(ax, *vals, e1_grid.ravel(), norm, names=("e0", "theta0", "phi0"), elim=elim)
        ax.set_title(_with_note(_fmt("d", dv), note), fontsize=_FONT, pad=0)
    cb = fig.colorbar(sc, ax=axes, shrink=0.5, aspect=30)
    cb.set_label(r"ejection energy " + _LABELS["e1"], fontsize=_FONT)
    cb.ax.tick_params(labelsize=_SMALL)
    fig.suptitle("Impact conditions: " + ", ".join(fixed_texts), fontsize=_FONT)
    return fig


# --------------------------------------------------------------------------
# Figs. 2.21, 2.22: the trajectory function as a vector field
# --------------------------------------------------------------------------

def fig_vector_field(ds: xr.Dataset, *, vary: str = "ustar", values: Sequence[float] | None = None,
                     d: float | None = 5e-4, ustar: float | None = 0.5, phi1: float | None = 0.0,
                     z0: float | None = _THESIS_Z0, e1: Sequence[float] | None = None,
                     gain_range: tuple[float, float] | None = None) -> Figure:
    """Figs. 2.21, 2.22: the trajectory function T as a vector field in the e-theta plane.

    Each arrow goes from an ejection state (e1, theta1) to the impact state
    (e0, theta0) of the same grain (phi1 = 0, so phi0 = 0 and the field lives
    in this plane).  The energy axis is logarithmic (the arrows are drawn in
    log10 e, labelled in J); arrows are coloured by the energy gain e0/e1.
    One panel per value of ``vary``.

    Parameters
    ----------
    ds : xarray.Dataset
        A trajectory database.
    vary : {"ustar", "d"}
        Coordinate changing from panel to panel (Fig. 2.21: u*, Fig. 2.22: d).
    values : sequence of float, optional
        Its values (default: all in ``ds``).
    d : float [m], optional
        Grain diameter when ``vary="ustar"``.
    ustar : float [m s-1], optional
        Shear velocity when ``vary="d"``.
    phi1 : float [degree], optional
        Ejection azimuth (thesis: 0).
    z0 : float [m], optional
        Roughness length (None: the database's only value).
    e1 : sequence of float [J], optional
        Ejection energies to draw arrows from (nearest grid values; default:
        all) - fewer arrows read better.
    gain_range : (float, float), optional
        Colour range of e0/e1 [1] (default: symmetric about 1 in log, covering
        the values shown up to 0.1-10); pass the same range to several calls
        to compare figures.

    Returns
    -------
    matplotlib.figure.Figure
    """
    if vary not in ("ustar", "d"):
        raise ValueError(f"vary = {vary!r}; allowed: 'ustar', 'd'")
    _require_axes(ds, "e1")
    fixed = {k: v for k, v in (("d", d), ("ustar", ustar), ("phi1", phi1), ("z0", z0)) if k != vary}
    sel, fixed_texts = _fixed_selection(ds, fixed)
    panels = _nearest_many(ds, vary, values)
    e1_sel = [v for v, _ in _nearest_many(ds, "e1", e1)] if e1 is not None else None
    sub = ds.sel(sel)
    if e1_sel is not None:
        sub = sub.sel(e1=e1_sel)
    E1, TH1 = np.meshgrid(sub["e1"].values, sub["theta1"].values, indexing="ij")
    data = []
    for v, _ in panels:
        p = sub.sel({vary: v})
        e0 = _landed(p, "e0").transpose("e1", "theta1").values
        th0 = _landed(p, "theta0").transpose("e1", "theta1").values
        data.append((e0, th0))
    gains = np.concatenate([(e0 / E1).ravel() for e0, _ in data])
    gains = gains[np.isfinite(gains) & (gains > 0)]
    if gains.size == 0:
        raise InsufficientData("no landed grains to draw the vector field")
    if gain_range is None:
        gain_range = _gain_range(gains)
    lo, hi = (float(g) for g in gain_range)
    if not (0 < lo < hi):
        raise ValueError(f"gain_range must be two increasing positive values, got {gain_range!r}")
    norm = mcolors.LogNorm(vmin=lo, vmax=hi)
    ends = np.concatenate([np.log10(e0[np.isfinite(e0) & (e0 > 0)]) for e0, _ in data] + [np.log10(E1.ravel())])
    xlim = (math.floor(ends.min() * 2) / 2, math.ceil(ends.max() * 2) / 2)

    fig, axes, nrows, ncols = _panel_grid(len(panels), 1.9)
    q = None
    for k, (ax, (v, note), (e0, th0)) in enumerate(zip(axes, panels, data)):
        _style(ax)
        X, Y = np.log10(E1), TH1
        U = np.log10(np.where(e0 > 0, e0, np.nan)) - X
        V = th0 - TH1
        ok = np.isfinite(U) & np.isfinite(V)
        ax.plot(X.ravel(), Y.ravel(), ".", ms=1.2, color="0.6", zorder=1)
        if ok.any():
            q = ax.quiver(X[ok], Y[ok], U[ok], V[ok], (e0 / E1)[ok], cmap=CMAP, norm=norm,
                          angles="xy", scale_units="xy", scale=1.0, width=0.006,
                          headwidth=3.5, headlength=4.5, headaxislength=4.0, zorder=2)
        else:
            ax.text(0.5, 0.5, "no landed grains", transform=ax.transAxes, ha="center",
                    va="center", fontsize=_SMALL)
        ax.set_xlim(*xlim)
        ax.set_ylim(0, 90)
        _log10_ticks(ax.xaxis)
        ax.yaxis.set_major_locator(MultipleLocator(30))
        ax.set_title(_with_note(_fmt(vary, v), note), fontsize=_FONT, pad=2)
        if k % ncols == 0:
            ax.set_ylabel(r"$\theta$ [deg]", fontsize=_FONT)
        if k + ncols >= len(axes):
            ax.set_xlabel(r"$e$ [J]", fontsize=_FONT)
            ax.xaxis.set_tick_params(labelbottom=True)
        ax.grid(True, lw=0.3, alpha=0.5)
    if q is None:
        raise InsufficientData("no landed grains to draw the vector field")
    cb = fig.colorbar(q, ax=axes, aspect=30, shrink=0.95)
    cb.set_label(r"energy gain $e_0/e_1$ [1]", fontsize=_FONT)
    cb.ax.tick_params(labelsize=_SMALL)
    ticks = _log_levels(lo, hi)
    cb.set_ticks(ticks[(ticks >= lo * (1 - 1e-9)) & (ticks <= hi * (1 + 1e-9))])
    cb.ax.yaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x:g}"))
    cb.ax.yaxis.set_minor_formatter(FuncFormatter(lambda x, _: ""))
    fig.suptitle(r"Trajectory function $(e_1, \theta_1) \to (e_0, \theta_0)$: "
                 + ", ".join(fixed_texts), fontsize=_FONT)
    return fig


# --------------------------------------------------------------------------
# Everything: make_chapter2
# --------------------------------------------------------------------------

def _physics_from_attrs(attrs: dict[str, Any]) -> Physics | None:
    values = {k[len("physics_"):]: float(v) for k, v in attrs.items() if k.startswith("physics_")}
    if not values:
        return None
    try:
        return Physics.from_mapping(values)
    except ValueError as exc:
        log.warning("database physics attributes not understood (%s); using the thesis defaults", exc)
        return None


def _integrator_from_attrs(attrs: dict[str, Any]) -> Integrator:
    """The integration method a database was built with (newmark with the thesis rule if unknown)."""
    method = str(attrs.get("method", "newmark"))
    try:
        if method == "adaptive":
            kw = {}
            if "adaptive_rtol" in attrs:
                kw["rtol"] = float(attrs["adaptive_rtol"])
            if "adaptive_atol" in attrs:
                kw["atol"] = float(attrs["adaptive_atol"])
            return Integrator(method="adaptive", **kw)
        if "newmark_dt_s" in attrs:
            return Integrator(method="newmark", dt=float(attrs["newmark_dt_s"]))
        return Integrator(method="newmark", rule=_rule_from_attrs(attrs))
    except (TypeError, ValueError) as exc:
        log.warning("database integrator attributes not understood (%s); using newmark", exc)
        return Integrator(method="newmark")


def _rule_from_attrs(attrs: dict[str, Any]) -> TimeStepRule:
    prefix = "timestep_rule_"
    values = {k[len(prefix):]: attrs[k] for k in attrs if k.startswith(prefix)}
    if not values:
        return THESIS_RULE
    fields = TimeStepRule.__dataclass_fields__
    kw = {k: (str(v) if k == "e_axis" else float(v)) for k, v in values.items() if k in fields}
    try:
        return TimeStepRule(**kw)
    except (TypeError, ValueError) as exc:
        log.warning("database time-step rule not understood (%s); using the thesis rule", exc)
        return THESIS_RULE


def _gain_range(gains) -> tuple[float, float]:
    """Colour range of e0/e1, symmetric about 1 in log: (1/b, b), 1.25 <= b <= 10."""
    g = np.asarray(gains, dtype=float)
    g = g[np.isfinite(g) & (g > 0)]
    if g.size == 0:
        return (0.1, 10.0)
    b = float(np.clip(max(g.max(), 1.0 / g.min()), 1.25, 10.0))
    return (1.0 / b, b)


def _gallery_e1(ds: xr.Dataset) -> list[float]:
    """e1 nodes 1, 3 x 10^k of the grid (a readable arrow density), or all if few."""
    e = np.asarray(ds["e1"].values, dtype=float)
    if e.size <= 12:
        return [float(v) for v in e]
    mant = e / 10.0 ** np.floor(np.log10(e) + 1e-12)
    keep = np.isclose(mant, 1.0) | np.isclose(mant, 3.0)
    return [float(v) for v in e[keep]] if keep.sum() >= 2 else [float(v) for v in e[::3]]


_FORMATS = ("png", "pdf", "svg")


#: PNGs larger than this [bytes] are written with a 256-colour palette instead.
PNG_BUDGET = 300_000


def _save_png(fig: Figure, path: Path, dpi: int, meta: dict[str, str]) -> None:
    """Write ``fig`` as PNG with ``meta`` in its text chunks.

    A full-colour image over :data:`PNG_BUDGET` (the dense 3-D scatters) is
    re-encoded with a 256-colour palette, about a third of the size with the
    same look (colour bars get faintly stepped).  Written to a temporary name
    and renamed, so ``path`` only ever holds a whole image.
    """
    import io

    from PIL import Image, PngImagePlugin

    tmp = path.with_name(path.name + ".tmp")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata=meta)
    if buf.tell() <= PNG_BUDGET:
        tmp.write_bytes(buf.getvalue())
    else:
        buf.seek(0)
        with Image.open(buf) as im:
            pal = im.convert("RGB").quantize(colors=256, method=Image.Quantize.MAXCOVERAGE)
        info = PngImagePlugin.PngInfo()
        for k, v in meta.items():
            info.add_text(k, v)
        pal.save(tmp, format="png", optimize=True, pnginfo=info)
    tmp.replace(path)


def make_chapter2(database_path, outdir, formats: Sequence[str] = ("png",), *, dpi: int = 110,
                  trajectory_method: str | Integrator | None = None) -> list[Path]:
    """Draw Figs. 2.4-2.22 of the thesis from a trajectory database into ``outdir``.

    Parameters
    ----------
    database_path : str or Path
        A trajectory database (e.g. ``data/table21.nc``).
    outdir : str or Path
        Folder for the figures (created if missing).
    formats : sequence of {"png", "pdf", "svg"}
        File formats; every figure is written in each.
    dpi : int
        Resolution of raster output [dots per inch].
    trajectory_method : {"newmark", "adaptive"} or Integrator, optional
        Integrator of the trajectory figures 2.5-2.7 (default: the one the
        database was built with, read from its attributes).

    Files (``<stem>.<format>``; (a)/(b) are the thesis's sub-figures):
    ``fig2_04_timestep_rule``; ``fig2_05/06/07_trajectories_d3e-04/5e-04/8e-04``;
    ``fig2_08a/b_displacement_vs_ustar_d5e-04/7e-04``,
    ``fig2_09a/b_displacement_vs_d_ustar0.5/0.7`` and likewise ``max_height``
    (2.10, 2.11) and ``impact_time`` (2.12, 2.13);
    ``fig2_14a/b_energy_gain_vs_phi1_ustar0.5/0.7``,
    ``fig2_15a/b_energy_gain_vs_ustar_d5e-04/7e-04``,
    ``fig2_16a/b_energy_gain_vs_d_ustar0.5/0.7``; ``fig2_18_inputs``;
    ``fig2_19/20_outputs_ustar0.5/0.7``;
    ``fig2_21a/b_vector_field_vs_ustar_d5e-04/7e-04``,
    ``fig2_22a/b_vector_field_vs_d_ustar0.5/0.7``.  Figs. 2.1-2.3 and 2.17
    are schemes, not data, and are not drawn.  Each variable keeps one
    colour scale across all of its figures.

    Returns
    -------
    list of Path
        The files written, in figure order.  A figure the database cannot
        support (see :class:`InsufficientData`) is skipped with a logged
        warning.
    """
    from trajdb import __version__
    from trajdb.database import open_database

    formats = tuple(str(f).lower() for f in formats)
    bad = [f for f in formats if f not in _FORMATS]
    if bad or not formats:
        raise ValueError(f"formats {list(formats)!r}: allowed {list(_FORMATS)}")
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    database_path = Path(database_path)
    with open_database(database_path) as ds_file:
        ds = ds_file.load()
    attrs = dict(ds.attrs)
    physics = _physics_from_attrs(attrs)
    integrator = _integrator_from_attrs(attrs)
    traj_method = trajectory_method if trajectory_method is not None else integrator
    rule = _rule_from_attrs(attrs) if integrator.method == "newmark" else THESIS_RULE
    z0 = _nearest(ds, "z0", _THESIS_Z0)[0]

    # One colour scale per variable across all of its figures.
    levels: dict[str, np.ndarray] = {}
    phi_0 = _nearest(ds, "phi1", 0.0)[0]
    for var in ("hop_length", "z_max", "t_impact", "energy_gain"):
        values = _landed(ds, var)
        if var != "energy_gain":  # Figs. 2.8-2.13 show phi1 = 0 only
            values = values.sel(phi1=phi_0)
        try:
            levels[var] = default_levels(var, values.values)
        except InsufficientData:
            levels[var] = None
    try:
        g = _landed(ds, "energy_gain").sel(phi1=_nearest(ds, "phi1", 0.0)[0]).values
        g = g[np.isfinite(g) & (g > 0)]
        gain_range = _gain_range(g)
    except InsufficientData:
        gain_range = None
    e1_arrows = _gallery_e1(ds)

    jobs: list[tuple[str, Callable[[], Figure]]] = [
        ("fig2_04_timestep_rule", lambda: fig_timestep_rule(rule)),
    ]
    for num, dd in (("05", 3e-4), ("06", 5e-4), ("07", 8e-4)):
        jobs.append((f"fig2_{num}_trajectories_d{dd:.0e}",
                     lambda dd=dd: fig_trajectories(dd, (0.3, 0.5, 0.7), z0=z0, method=traj_method,
                                                    physics=physics)))
    for var, (n_u, n_d) in (("hop_length", ("08", "09")), ("z_max", ("10", "11")),
                            ("t_impact", ("12", "13"))):
        stem = {"hop_length": "displacement", "z_max": "max_height", "t_impact": "impact_time"}[var]
        for sub, dd in (("a", 5e-4), ("b", 7e-4)):
            jobs.append((f"fig2_{n_u}{sub}_{stem}_vs_ustar_d{dd:.0e}",
                         lambda var=var, dd=dd: fig_contours(ds, var, vary="ustar", d=dd, phi1=0.0,
                                                             z0=z0, levels=levels[var])))
        for sub, uu in (("a", 0.5), ("b", 0.7)):
            jobs.append((f"fig2_{n_d}{sub}_{stem}_vs_d_ustar{uu:.1f}",
                         lambda var=var, uu=uu: fig_contours(ds, var, vary="d", ustar=uu, phi1=0.0,
                                                             z0=z0, levels=levels[var])))
    lg = levels["energy_gain"]
    for sub, uu in (("a", 0.5), ("b", 0.7)):
        jobs.append((f"fig2_14{sub}_energy_gain_vs_phi1_ustar{uu:.1f}",
                     lambda uu=uu: fig_energy_gain(ds, vary="phi1", d=5e-4, ustar=uu, z0=z0, levels=lg)))
    for sub, dd in (("a", 5e-4), ("b", 7e-4)):
        jobs.append((f"fig2_15{sub}_energy_gain_vs_ustar_d{dd:.0e}",
                     lambda dd=dd: fig_energy_gain(ds, vary="ustar", d=dd, phi1=0.0, z0=z0, levels=lg)))
    for sub, uu in (("a", 0.5), ("b", 0.7)):
        jobs.append((f"fig2_16{sub}_energy_gain_vs_d_ustar{uu:.1f}",
                     lambda uu=uu: fig_energy_gain(ds, vary="d", ustar=uu, phi1=0.0, z0=z0, levels=lg)))
    jobs.append(("fig2_18_inputs", lambda: fig_inputs(ds)))
    for num, uu in (("19", 0.5), ("20", 0.7)):
        jobs.append((f"fig2_{num}_outputs_ustar{uu:.1f}", lambda uu=uu: fig_outputs(ds, ustar=uu, z0=z0)))
    for sub, dd in (("a", 5e-4), ("b", 7e-4)):
        jobs.append((f"fig2_21{sub}_vector_field_vs_ustar_d{dd:.0e}",
                     lambda dd=dd: fig_vector_field(ds, vary="ustar", d=dd, z0=z0, e1=e1_arrows,
                                                    gain_range=gain_range)))
    for sub, uu in (("a", 0.5), ("b", 0.7)):
        jobs.append((f"fig2_22{sub}_vector_field_vs_d_ustar{uu:.1f}",
                     lambda uu=uu: fig_vector_field(ds, vary="d", ustar=uu, z0=z0, e1=e1_arrows,
                                                    gain_range=gain_range)))

    source = (f"{database_path.name} ({attrs.get('title', 'trajectory database')}; method "
              f"{attrs.get('method', '?')}; trajdb {attrs.get('trajdb_version', '?')}, commit "
              f"{attrs.get('trajdb_git_commit', '?')})")
    written: list[Path] = []
    for stem, make in jobs:
        try:
            fig = make()
        except InsufficientData as exc:
            log.warning("skipping %s: %s", stem, exc)
            continue
        for fmt in formats:
            path = outdir / f"{stem}.{fmt}"
            title = f"{stem}, reference thesis Chapter 2"
            if fmt == "png":
                meta = {"Title": title, "Software": f"trajdb {__version__} (trajdb.plots.chapter2)",
                        "Source": source}
                _save_png(fig, path, dpi, meta)
                written.append(path)
                log.info("wrote %s", path)
                continue
            if fmt == "pdf":
                meta = {"Title": title, "Creator": f"trajdb {__version__} (trajdb.plots.chapter2)",
                        "Subject": source}
            else:
                meta = {"Title": title, "Description": source}
            fig.savefig(path, format=fmt, dpi=dpi, metadata=meta)
            written.append(path)
            log.info("wrote %s", path)
    return written
