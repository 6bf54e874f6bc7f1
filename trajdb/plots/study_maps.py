"""Maps of studies: the regime of Algorithm 3 over (alpha_sup, e_min) and Q over (u*, d).

:func:`fig_des_regime_map` draws (a) the regime of every cell — steady,
runaway, not steady — with contours of the mean number of grains, and (b)
the Eq. (5.1) balance (N_in f_in - f_out) / f_out of every cell, the
steady-state tolerance band outlined; the thesis's standard setup (Table 5.3)
and the Fig. 5.22 (b, c) cases are marked.  :func:`fig_des_flux_map` draws Q
of the DES with feedback over (u*, d) against Algorithm 1.  Both take the
map's Dataset; :mod:`trajdb.reports.maps` runs the maps and writes them
(``trajdb figures map|fluxmap``).
"""

from __future__ import annotations

import numpy as np
import xarray as xr
from matplotlib.colors import BoundaryNorm, ListedColormap, SymLogNorm
from matplotlib.figure import Figure

__all__ = ["fig_des_regime_map", "fig_des_flux_map"]

_REGIME_COLOURS = ("#4c9a5b", "#c4453c", "#d9c27a")  # steady, runaway, not steady
_REGIME_LABELS = ("steady", "runaway", "not steady")


def _edges(v, log=False):
    """Cell edges around the centres ``v`` (half-way between them; one centre: a cell of 10 % around it, or
    0.05 decades on a log axis)."""
    v = np.log10(v) if log else np.asarray(v, float)
    if v.size == 1:
        h = 0.05 if log else 0.1 * max(abs(float(v[0])), 1e-12)
        e = np.array([v[0] - h, v[0] + h])
        return 10 ** e if log else e
    mid = 0.5 * (v[1:] + v[:-1])
    e = np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])
    return 10 ** e if log else e


def fig_des_regime_map(ds: xr.Dataset) -> Figure:
    """Regime and mean N (a), Eq. (5.1) imbalance (b) over (e_min, alpha_sup)."""
    fig = Figure(figsize=(11.0, 4.6), layout="constrained")
    axs = fig.subplots(1, 2)
    e, a = ds["e_min"].values, ds["alpha_sup"].values
    ex, ay = _edges(e, log=True), _edges(a)
    cmap = ListedColormap(_REGIME_COLOURS)
    ax = axs[0]
    ax.pcolormesh(ex, ay, ds["regime"].values, cmap=cmap, norm=BoundaryNorm([-0.5, 0.5, 1.5, 2.5], 3),
                  shading="flat")
    n = ds["mean_N"].values
    if np.isfinite(n).sum() >= 4 and len(e) > 1 and len(a) > 1:
        levels = [lv for lv in (100, 200, 500, 1000, 2000, 5000, 10000, 20000, 50000)
                  if np.nanmin(n) < lv < np.nanmax(n)]
        if levels:
            cs = ax.contour(e, a, n, levels=levels, colors="k", linewidths=0.8)
            ax.clabel(cs, fmt="N=%g", fontsize=7, inline=True)
    handles = [ax.scatter([], [], marker="s", s=60, color=c, label=lab)
               for c, lab in zip(_REGIME_COLOURS, _REGIME_LABELS)]
    ax.legend(handles=handles, loc="upper right", fontsize=8, framealpha=0.9)
    ax.set_title("(a) regime of Algorithm 3; contours: mean N")
    ax = axs[1]
    imb = ds["imbalance"].values
    lim = max(float(np.nanmax(np.abs(imb))) if np.isfinite(imb).any() else 1.0, 0.1)
    m = ax.pcolormesh(ex, ay, imb, cmap="RdBu_r", norm=SymLogNorm(0.05, vmin=-lim, vmax=lim), shading="flat")
    cb = fig.colorbar(m, ax=ax, label="(N_in f_in - f_out) / f_out  [1]")
    cb.ax.tick_params(labelsize=7)
    if len(e) > 1 and len(a) > 1:
        tol = 0.05
        ax.contour(e, a, np.abs(imb), levels=[tol], colors="k", linewidths=0.8, linestyles="--")
    ax.set_title("(b) Eq. (5.1) balance; dashed: |imbalance| = 0.05")
    for ax in axs:
        ax.set_xscale("log")
        ax.set_xlabel("e_min [J]")
        ax.set_ylabel(f"alpha_sup [1] (alpha_inf = alpha_sup - {ds.attrs.get('alpha_width', 0.4):g})")
        ax.plot([5e-9], [0.6], marker="*", ms=13, color="w", mec="k", ls="none", label="Table 5.3")
        ax.plot([5e-9] * 3 + [1e-9, 1e-8, 5e-8], [0.4, 0.8, 0.9] + [0.6] * 3, marker="o", ms=5, color="w",
                mec="k", ls="none", label="Fig. 5.22 (b, c) cases")
    axs[1].legend(loc="upper right", fontsize=8, framealpha=0.9)
    return fig


# --------------------------------------------------------------------------
# Q over (u*, d) on the DES path with feedback
# --------------------------------------------------------------------------

def fig_des_flux_map(ds: xr.Dataset) -> Figure:
    """(a) Q of the DES with feedback over (u*, d); (b) Q(u*) per d with Algorithm 1's runs; (c) their ratio."""
    from matplotlib.colors import LogNorm

    fig = Figure(figsize=(15.5, 4.6), layout="constrained")
    fig.get_layout_engine().set(wspace=0.06)
    axs = fig.subplots(1, 3)
    u, d_um = ds["ustar"].values, ds["d"].values * 1e6
    q = ds["Q"].values
    ax = axs[0]
    pos = q[np.isfinite(q) & (q > 0)]
    lo = max(float(pos.min()) if pos.size else 1e-4, float(pos.max()) * 1e-3 if pos.size else 1e-4)
    hi = float(pos.max()) if pos.size else 1.0
    m = ax.pcolormesh(_edges(u), _edges(d_um, log=True), np.clip(q, lo, None), norm=LogNorm(lo, hi),
                      cmap="viridis", shading="flat")
    fig.colorbar(m, ax=ax, label="Q [kg m-1 s-1]")
    if len(u) > 1 and len(d_um) > 1:
        levels = [lv for lv in (0.003, 0.01, 0.03, 0.1, 0.3) if lo < lv < hi]
        if levels:
            cs = ax.contour(u, d_um, q, levels=levels, colors="w", linewidths=0.8)
            ax.clabel(cs, fmt="%g", fontsize=7, inline=True)
    ns = ds["steady"].values == 0
    uu, dd = np.meshgrid(u, d_um)
    ax.plot(uu[ns], dd[ns], "x", color="r", ms=5, ls="none", label="DES not steady")
    ax.plot(ds["ustar_ft"].values, d_um, "--", color="orange", lw=1.5, label="fluid threshold (Shao & Lu)")
    ax.set_yscale("log")
    ax.set_yticks(d_um, [f"{v:.0f}" for v in d_um])
    ax.minorticks_off()
    ax.set_xlabel("u* [m s-1]")
    ax.set_ylabel("d [um]")
    ax.set_title("(a) Q, DES with feedback on wind families")
    ax.legend(loc="upper left", fontsize=7, framealpha=0.9)
    ua = ds["ustar_alg1"].values
    role = ds["role_alg1"].values
    colours = [f"C{k}" for k in range(len(d_um))]
    ax = axs[1]
    for i, c in enumerate(colours):
        ax.plot(u, q[i], "-", color=c, lw=1.3, label=f"DES, d = {d_um[i]:.0f} um")
        for r, face in ((0, c), (1, "none")):
            k = role == r
            ax.plot(ua[k], ds["Q_alg1"].values[i, k], "o", mfc=face, mec=c, ms=6, ls="none")
    ax.plot([], [], "o", color="0.4", ls="none", label="Algorithm 1 (shape reference)")
    ax.plot([], [], "o", mfc="none", mec="0.4", ls="none", label="Algorithm 1 (held out)")
    ax.set_yscale("log")
    ax.set_xlabel("u* [m s-1]")
    ax.set_ylabel("Q [kg m-1 s-1]")
    ax.set_title("(b) Q(u*) per grain size")
    ax.legend(fontsize=7, framealpha=0.9, loc="lower right")
    ax = axs[2]
    ratio = ds["Q_ratio"].values
    for i, c in enumerate(colours):
        for r, face in ((0, c), (1, "none")):
            k = role == r
            ax.plot(ua[k], ratio[i, k], "o", mfc=face, mec=c, ms=6, ls="none",
                    label=f"d = {d_um[i]:.0f} um" if r == 0 else None)
    ax.axhline(1.0, color="k", lw=0.8)
    for y in (0.9, 1.1):
        ax.axhline(y, color="k", lw=0.6, ls=":")
    ax.set_xlabel("u* [m s-1]")
    ax.set_ylabel("Q DES / Q Algorithm 1 [1]")
    ax.plot([], [], "o", color="0.4", ls="none", label="shape reference")
    ax.plot([], [], "o", mfc="none", mec="0.4", ls="none", label="held out")
    ax.set_title("(c) DES against Algorithm 1 (dotted: +-10 %)")
    ax.legend(fontsize=7, framealpha=0.9)
    return fig
