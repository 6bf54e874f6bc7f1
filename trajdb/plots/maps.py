"""Figs. 2.8-2.20 of the reference thesis: maps of a trajectory database.

Contour maps over (e1, theta1) of the displacement, maximum height, impact
time and energy gain (Figs. 2.8-2.16), and 3-D scatters of the inputs and
outputs of the trajectory function (Figs. 2.18-2.20).  Each function takes a
database (:func:`trajdb.database.open_database`) and returns a
:class:`matplotlib.figure.Figure` built without pyplot.  Shared style:
:mod:`trajdb.plots.style`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import xarray as xr
from matplotlib import colors as mcolors
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, LogLocator, MaxNLocator, MultipleLocator

from trajdb.plots.style import (
    CMAP,
    COLUMN_WIDTH,
    FONT,
    LABELS,
    PAGE_WIDTH,
    RED,
    SMALL,
    THESIS_Z0,
    InsufficientData,
    _grid_shape,
    default_levels,
    fixed_selection,
    format_coord,
    landed,
    log10_ticks,
    nearest_values,
    panel_grid,
    require_axes,
    style_axes,
    with_note,
)

__all__ = ["fig_contours", "fig_energy_gain", "fig_inputs", "fig_outputs"]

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


def _line_levels(levels: np.ndarray) -> np.ndarray:
    """The 1-2-5 members of ``levels`` (all of them when it has few): where lines are drawn."""
    if levels.size <= 16:
        return levels
    mant = levels / 10.0 ** np.floor(np.log10(levels) + 1e-12)
    keep = np.isclose(mant, 1.0) | np.isclose(mant, 2.0) | np.isclose(mant, 5.0)
    return levels[keep] if keep.sum() >= 2 else levels


# --------------------------------------------------------------------------
# Figs. 2.8-2.16: contour maps over (e1, theta1)
# --------------------------------------------------------------------------

def fig_contours(ds: xr.Dataset, variable: str, *, vary: str = "ustar",
                 values: Sequence[float] | None = None, d: float | None = 5e-4,
                 ustar: float | None = 0.5, phi1: float | None = 0.0,
                 z0: float | None = THESIS_Z0, levels: Sequence[float] | None = None,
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
    require_axes(ds, "e1", "theta1")
    if red_line == "default":
        red_line = _RED_LINE.get(variable)
    fixed = {k: v for k, v in (("d", d), ("ustar", ustar), ("phi1", phi1), ("z0", z0)) if k != vary}
    sel, fixed_texts = fixed_selection(ds, fixed)
    panels = nearest_values(ds, vary, values)
    if not panels:
        raise InsufficientData(f"no {vary} values to draw")

    sub = landed(ds, variable).sel(sel)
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

    fig, axes, nrows, ncols = panel_grid(len(panels), 1.75)
    filled = None
    for k, (ax, (v, note), Z) in enumerate(zip(axes, panels, planes)):
        Zm = np.ma.masked_invalid(Z)
        style_axes(ax)
        ax.set_xscale("log")
        ax.set_title(with_note(format_coord(vary, v), note), fontsize=FONT, pad=2)
        if Zm.count() == 0:
            ax.text(0.5, 0.5, "no landed grains", transform=ax.transAxes, ha="center",
                    va="center", fontsize=SMALL)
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
            ax.set_ylabel(LABELS["theta1"], fontsize=FONT)
        if k >= len(axes) - ncols:
            ax.set_xlabel(LABELS["e1"], fontsize=FONT)
            ax.xaxis.set_tick_params(labelbottom=True)
        ax.xaxis.set_major_locator(LogLocator(base=10.0, numticks=10))
    # Bottom-row labels for panels above a removed cell.
    for k, ax in enumerate(axes):
        if k + ncols >= len(axes) and not ax.get_xlabel():
            ax.set_xlabel(LABELS["e1"], fontsize=FONT)
            ax.xaxis.set_tick_params(labelbottom=True)
    if filled is None:
        raise InsufficientData(f"no landed grains to draw {variable} for these values")
    cb = fig.colorbar(filled, ax=axes, aspect=30, shrink=0.95)
    cb.set_label(label or LABELS.get(variable, variable), fontsize=FONT)
    cb.ax.tick_params(labelsize=SMALL)
    cb.set_ticks(lines)
    cb.ax.yaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x:g}"))
    title = f"{_TITLES.get(variable, variable)}: " + ", ".join(fixed_texts)
    if red_line is not None and variable in _RED_LINE_TEXT:
        title += f"  ({_RED_LINE_TEXT[variable]})"
    fig.suptitle(title, fontsize=FONT)
    return fig


def fig_energy_gain(ds: xr.Dataset, *, vary: str = "phi1", values: Sequence[float] | None = None,
                    d: float | None = 5e-4, ustar: float | None = 0.5, phi1: float | None = 0.0,
                    z0: float | None = THESIS_Z0, levels: Sequence[float] | None = None) -> Figure:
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
    log10_ticks(ax.xaxis)
    # few ticks on the short axes of a small 3-D box, so that no two labels of an axis touch
    ax.xaxis.set_major_locator(MaxNLocator(nbins=3, integer=True))
    ax.set_xlabel(LABELS[names[0]], fontsize=SMALL, labelpad=-2)
    ax.set_ylabel(LABELS[names[1]], fontsize=SMALL, labelpad=-2)
    ax.set_zlabel(LABELS[names[2]], fontsize=SMALL, labelpad=-3)
    ax.set_ylim(0, 90)
    ax.set_zlim(0, 180)
    ax.yaxis.set_major_locator(MultipleLocator(45))
    ax.zaxis.set_major_locator(MultipleLocator(90))
    ax.tick_params(labelsize=6, pad=-1)
    ax.view_init(elev=22, azim=-58)
    ax.set_box_aspect((4, 4, 3.4), zoom=0.9)
    ax.set_facecolor("none")  # a neighbour's labels are not hidden behind this panel's background
    return sc


#: Width of a column and height of a row of 3-D scatters [inch] (three to the page width), and the margins
#: of the figure above (suptitle) and below (colour bar) [inch].
_SCATTER_COLUMN, _SCATTER_ROW, _SCATTER_TOP, _SCATTER_BOTTOM = 2.4, 2.45, 0.3, 0.75


def _scatter3d_grid(n: int):
    """A Figure of ``n`` 3-D panels on a fixed grid, and a colour bar axes below them.

    Laid out by hand: constrained layout does not see the labels of 3-D axes (they stick out of
    the panels' boxes), so it lets them run into the neighbours and off the page.
    """
    nrows, ncols = _grid_shape(n)
    width = min(PAGE_WIDTH, max(COLUMN_WIDTH, _SCATTER_COLUMN * ncols))
    height = _SCATTER_ROW * nrows + _SCATTER_TOP + _SCATTER_BOTTOM
    fig = Figure(figsize=(width, height))
    gs = fig.add_gridspec(nrows, ncols, left=0.0, right=1.0 - 0.35 / width, top=1.0 - _SCATTER_TOP / height,
                          bottom=_SCATTER_BOTTOM / height, wspace=0.0, hspace=0.0)
    axes = [fig.add_subplot(gs[k // ncols, k % ncols], projection="3d") for k in range(n)]
    cax = fig.add_axes((0.25, 0.42 / height, 0.5, 0.1 / height), label="<colorbar>")
    return fig, axes, cax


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
    cb.set_label(LABELS["e1"], fontsize=FONT)
    cb.ax.tick_params(labelsize=SMALL)
    fig.suptitle(f"Ejection conditions of the database ({e1.size} per d, u*, z0)", fontsize=FONT)
    return fig


def fig_outputs(ds: xr.Dataset, *, ustar: float | None = 0.5, d: Sequence[float] | None = None,
                z0: float | None = THESIS_Z0) -> Figure:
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
    sel, fixed_texts = fixed_selection(ds, {"ustar": ustar, "z0": z0})
    panels = nearest_values(ds, "d", d)
    e1_grid = _input_grid(ds)[0]
    norm = mcolors.LogNorm(vmin=float(e1_grid.min()),
                           vmax=float(e1_grid.max()) * (1.0001 if e1_grid.min() == e1_grid.max() else 1))
    fig, axes, cax = _scatter3d_grid(len(panels))
    sub = ds.sel(sel)
    le0 = np.log10(landed(sub.sel(d=[v for v, _ in panels]), "e0").values)
    le0 = le0[np.isfinite(le0)]
    elim = (float(le0.min()) - 0.2, float(le0.max()) + 0.2) if le0.size else None
    sc = None
    for ax, (dv, note) in zip(axes, panels):
        p = sub.sel(d=dv)
        vals = [landed(p, v).transpose("e1", "theta1", "phi1").values.ravel()
                for v in ("e0", "theta0", "phi0")]
        sc = _scatter3d(ax, *vals, e1_grid.ravel(), norm, names=("e0", "theta0", "phi0"), elim=elim)
        ax.set_title(with_note(format_coord("d", dv), note), fontsize=FONT, pad=0)
    cb = fig.colorbar(sc, cax=cax, orientation="horizontal")
    cb.set_label(r"ejection energy " + LABELS["e1"], fontsize=FONT)
    cb.ax.tick_params(labelsize=SMALL)
    fig.suptitle("Impact conditions: " + ", ".join(fixed_texts), fontsize=FONT, y=1.0 - 0.06 / fig.get_figheight(),
                 va="top")
    return fig
