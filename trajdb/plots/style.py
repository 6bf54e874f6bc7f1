"""Shared look and helpers of the Chapter 2 figures (:mod:`trajdb.plots.chapter2`).

Conventions shared by every figure:

* one colour map (:data:`CMAP`, viridis) for every colour scale, with a
  logarithmic norm for energies, lengths, times and the energy gain;
* energies on logarithmic axes;
* the thesis's red lines: the 1 cm displacement, the ``z_max = d`` height and
  the ``e0/e1 = 1`` edge of the energy-gain region (:data:`RED`); the
  energy-loss region (``e0/e1 < 1``) is stippled and its contour lines dotted;
* sized for print: a single panel fits a paper column (:data:`COLUMN_WIDTH`),
  a grid of small multiples the page width (:data:`PAGE_WIDTH`), with 7-8 pt
  text (:data:`FONT`, :data:`SMALL`).

Where a database lacks a value a figure asks for (a ``d`` or ``u*`` not on
its grid), :func:`nearest_value` takes the nearest value on the grid, logs a
warning and returns a "nearest to ..." note for the title.  A figure that
cannot be drawn at all from the database raises :class:`InsufficientData`.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence

import numpy as np
import xarray as xr
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, MultipleLocator

__all__ = [
    "CMAP",
    "RED",
    "COLUMN_WIDTH",
    "PAGE_WIDTH",
    "FONT",
    "SMALL",
    "THESIS_Z0",
    "LABELS",
    "InsufficientData",
    "format_coord",
    "nearest_value",
    "nearest_values",
    "with_note",
    "landed",
    "log_levels",
    "auto_levels",
    "default_levels",
    "style_axes",
    "log10_ticks",
    "label_contours_inside",
    "panel_grid",
    "require_axes",
    "fixed_selection",
]

log = logging.getLogger(__name__)

#: The one colour map of every Chapter 2 figure.
CMAP = "viridis"
#: Colour of the thesis's reference lines (1 cm, z_max = d, e0/e1 = 1).
RED = "red"
#: Width of a paper column and of a full page [inch].
COLUMN_WIDTH = 3.5
PAGE_WIDTH = 7.2
#: Font sizes [pt] of labels and titles, and of tick labels.
FONT = 8.0
SMALL = 7.0

#: Thesis roughness length [m] (Table 2.1).
THESIS_Z0 = 1e-3

#: Axis labels of the database coordinates and variables, with their units.
LABELS = {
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
_LOG_AXES = ("e1", "d", "z0")  # nearest-value search in log10 along these


class InsufficientData(ValueError):
    """The dataset lacks what a figure needs (too few grid values, no landed grains)."""


# --------------------------------------------------------------------------
# Formatting and selection
# --------------------------------------------------------------------------

def format_coord(name: str, value: float) -> str:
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


def nearest_value(ds: xr.Dataset, name: str, value: float | None) -> tuple[float, str]:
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


def nearest_values(ds: xr.Dataset, name: str, values: Sequence[float] | None) -> list[tuple[float, str]]:
    """Grid values for each of ``values`` (all grid values if None), duplicates dropped."""
    if values is None:
        return [(float(v), "") for v in np.asarray(ds[name].values, dtype=float)]
    out: list[tuple[float, str]] = []
    for v in values:
        chosen, note = nearest_value(ds, name, v)
        if all(chosen != c for c, _ in out):
            out.append((chosen, note))
        else:
            log.warning("%s = %g maps onto %g, already shown; panel dropped", name, v, chosen)
    return out


def with_note(text: str, note: str) -> str:
    """``text`` followed by ``(note)`` if there is a note."""
    return f"{text} ({note})" if note else text


def landed(ds: xr.Dataset, variable: str) -> xr.DataArray:
    """``ds[variable]`` with NaN wherever the grain did not land (status != 0)."""
    da = ds[variable]
    if "status" in ds:
        da = da.where(ds["status"] == 0)
    return da


def require_axes(ds: xr.Dataset, *names: str) -> None:
    """Raise :class:`InsufficientData` unless each of ``names`` is a dimension with two values or more."""
    for name in names:
        if name not in ds.dims or ds.sizes[name] < 2:
            raise InsufficientData(f"the figure needs at least two {name} values; "
                                   f"the database has {ds.sizes.get(name, 0)}")


def fixed_selection(ds: xr.Dataset, fixed: dict[str, float | None]) -> tuple[dict[str, float], list[str]]:
    """Nearest grid values of the fixed coordinates, and their title texts."""
    sel, texts = {}, []
    for name, value in fixed.items():
        chosen, note = nearest_value(ds, name, value)
        sel[name] = chosen
        texts.append(with_note(format_coord(name, chosen), note))
    return sel, texts


# --------------------------------------------------------------------------
# Levels
# --------------------------------------------------------------------------

def log_levels(vmin: float, vmax: float, mantissas=(1.0, 2.0, 5.0)) -> np.ndarray:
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
    return log_levels(float(a.min()), float(a.max()), mantissas)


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


# --------------------------------------------------------------------------
# Axes and panel grids
# --------------------------------------------------------------------------

def style_axes(ax) -> None:
    """The common tick style of every Chapter 2 axes."""
    ax.tick_params(labelsize=SMALL, which="both")


def log10_ticks(axis) -> None:
    """Label a log10-valued axis as powers of ten (a log axis drawn in log10 coordinates)."""
    axis.set_major_locator(MultipleLocator(1.0))
    axis.set_major_formatter(FuncFormatter(lambda v, _: rf"$10^{{{v:.0f}}}$" if abs(v - round(v)) < 1e-9 else ""))


def label_contours_inside(ax, cs, fmt, fontsize: float) -> list:
    """Label every level of the contour set ``cs`` once, inline, where its line runs deepest inside ``ax``.

    Matplotlib's automatic placement can put a label where a line leaves the
    axes, so that the frame cuts it (Fig. 2.4); here each label sits at the
    point of its level's lines farthest from the nearest edge of the axes
    (measured in axes fractions, so a log axis counts as drawn).  Levels with
    no line inside the axes get no label.  Returns the label texts.
    """
    ax.get_xlim(), ax.get_ylim()  # settle autoscaled limits before measuring in axes fractions
    to_axes = ax.transData + ax.transAxes.inverted()
    positions = []
    for path in cs.get_paths():
        xy = path.vertices
        if len(xy) == 0:
            continue
        f = to_axes.transform(xy)
        depth = np.min(np.column_stack([f, 1.0 - f]), axis=1)
        i = int(np.argmax(depth))
        if depth[i] > 0:
            positions.append((float(xy[i, 0]), float(xy[i, 1])))
    if not positions:
        return []
    return ax.clabel(cs, manual=positions, inline=True, fmt=fmt, fontsize=fontsize)


def _grid_shape(n: int) -> tuple[int, int]:
    ncols = {1: 1, 2: 2, 3: 3, 4: 2, 5: 3, 6: 3, 9: 3}.get(n, 4)
    return math.ceil(n / ncols), ncols


def panel_grid(n: int, panel_height: float, *, sharex=True, sharey=True, subplot_kw=None,
               width: float = PAGE_WIDTH):
    """A constrained-layout Figure with ``n`` panels; extra grid cells are removed.

    Returns ``(fig, axes, nrows, ncols)`` with ``axes`` the ``n`` panels in row order.
    """
    nrows, ncols = _grid_shape(n)
    fig = Figure(figsize=(width if ncols > 1 else COLUMN_WIDTH + 0.6, panel_height * nrows + 0.5),
                 layout="constrained")
    axes = fig.subplots(nrows, ncols, sharex=sharex, sharey=sharey, squeeze=False,
                        subplot_kw=subplot_kw)
    flat = list(axes.ravel())
    for ax in flat[n:]:
        ax.remove()
    return fig, flat[:n], nrows, ncols
