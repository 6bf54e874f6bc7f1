"""Figs. 2.21, 2.22 of the reference thesis: the trajectory function as a vector field.

:func:`fig_vector_field` takes a trajectory database
(:func:`trajdb.database.open_database`) and returns a
:class:`matplotlib.figure.Figure` built without pyplot.  Shared style:
:mod:`trajdb.plots.style`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import xarray as xr
from matplotlib import colors as mcolors
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, MultipleLocator

from trajdb.plots.style import (
    CMAP,
    FONT,
    SMALL,
    THESIS_Z0,
    InsufficientData,
    fixed_selection,
    format_coord,
    landed,
    log10_ticks,
    log_levels,
    nearest_values,
    panel_grid,
    require_axes,
    style_axes,
    with_note,
)

__all__ = ["fig_vector_field", "default_gain_range"]


def default_gain_range(gains) -> tuple[float, float]:
    """Colour range of e0/e1, symmetric about 1 in log: (1/b, b), 1.25 <= b <= 10."""
    g = np.asarray(gains, dtype=float)
    g = g[np.isfinite(g) & (g > 0)]
    if g.size == 0:
        return (0.1, 10.0)
    b = float(np.clip(max(g.max(), 1.0 / g.min()), 1.25, 10.0))
    return (1.0 / b, b)


def fig_vector_field(ds: xr.Dataset, *, vary: str = "ustar", values: Sequence[float] | None = None,
                     d: float | None = 5e-4, ustar: float | None = 0.5, phi1: float | None = 0.0,
                     z0: float | None = THESIS_Z0, e1: Sequence[float] | None = None,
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
    require_axes(ds, "e1")
    fixed = {k: v for k, v in (("d", d), ("ustar", ustar), ("phi1", phi1), ("z0", z0)) if k != vary}
    sel, fixed_texts = fixed_selection(ds, fixed)
    panels = nearest_values(ds, vary, values)
    e1_sel = [v for v, _ in nearest_values(ds, "e1", e1)] if e1 is not None else None
    sub = ds.sel(sel)
    if e1_sel is not None:
        sub = sub.sel(e1=e1_sel)
    E1, TH1 = np.meshgrid(sub["e1"].values, sub["theta1"].values, indexing="ij")
    data = []
    for v, _ in panels:
        p = sub.sel({vary: v})
        e0 = landed(p, "e0").transpose("e1", "theta1").values
        th0 = landed(p, "theta0").transpose("e1", "theta1").values
        data.append((e0, th0))
    gains = np.concatenate([(e0 / E1).ravel() for e0, _ in data])
    gains = gains[np.isfinite(gains) & (gains > 0)]
    if gains.size == 0:
        raise InsufficientData("no landed grains to draw the vector field")
    if gain_range is None:
        gain_range = default_gain_range(gains)
    lo, hi = (float(g) for g in gain_range)
    if not (0 < lo < hi):
        raise ValueError(f"gain_range must be two increasing positive values, got {gain_range!r}")
    norm = mcolors.LogNorm(vmin=lo, vmax=hi)
    ends = np.concatenate([np.log10(e0[np.isfinite(e0) & (e0 > 0)]) for e0, _ in data] + [np.log10(E1.ravel())])
    xlim = (math.floor(ends.min() * 2) / 2, math.ceil(ends.max() * 2) / 2)

    fig, axes, nrows, ncols = panel_grid(len(panels), 1.9)
    q = None
    for k, (ax, (v, note), (e0, th0)) in enumerate(zip(axes, panels, data)):
        style_axes(ax)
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
                    va="center", fontsize=SMALL)
        ax.set_xlim(*xlim)
        ax.set_ylim(0, 90)
        log10_ticks(ax.xaxis)
        ax.yaxis.set_major_locator(MultipleLocator(30))
        ax.set_title(with_note(format_coord(vary, v), note), fontsize=FONT, pad=2)
        if k % ncols == 0:
            ax.set_ylabel(r"$\theta$ [deg]", fontsize=FONT)
        if k + ncols >= len(axes):
            ax.set_xlabel(r"$e$ [J]", fontsize=FONT)
            ax.xaxis.set_tick_params(labelbottom=True)
        ax.grid(True, lw=0.3, alpha=0.5)
    if q is None:
        raise InsufficientData("no landed grains to draw the vector field")
    cb = fig.colorbar(q, ax=axes, aspect=30, shrink=0.95)
    cb.set_label(r"energy gain $e_0/e_1$ [1]", fontsize=FONT)
    cb.ax.tick_params(labelsize=SMALL)
    ticks = log_levels(lo, hi)
    cb.set_ticks(ticks[(ticks >= lo * (1 - 1e-9)) & (ticks <= hi * (1 + 1e-9))])
    cb.ax.yaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x:g}"))
    cb.ax.yaxis.set_minor_formatter(FuncFormatter(lambda x, _: ""))
    fig.suptitle(r"Trajectory function $(e_1, \theta_1) \to (e_0, \theta_0)$: "
                 + ", ".join(fixed_texts), fontsize=FONT)
    return fig
