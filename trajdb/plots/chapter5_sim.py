"""Figures 5.18-5.22 of the reference thesis (Algorithms 2 and 3).

The ``fig_*`` functions take Datasets from :func:`trajdb.simulate.run_genealogy`
and :func:`trajdb.simulate.run_des` and return a
:class:`matplotlib.figure.Figure` (built without pyplot); they do no I/O.
:func:`trajdb.reports.chapter5.make_chapter5_sim` runs the sweeps of
``pipelines/sweeps/fig5_*.toml`` on the trajectory lookup and writes the
figures and Table 5.4 (Markdown and CSV, the thesis's values beside ours).

The thesis shows a single genealogy per panel; a single tree is mostly luck
(the standard setup's trees die out after 3 to 8 generations), so the top
row here shows the mean N(g) over many trees with its standard error and the
first few trees, and the bottom row pools the grains of the first trees.
"""

from __future__ import annotations

import math
from typing import Mapping, Sequence

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

__all__ = [
    "FATHER_COLOUR",
    "CHILDLESS_COLOUR",
    "fig_genealogy",
    "fig_5_18",
    "fig_5_19",
    "fig_5_20",
    "fig_5_21",
    "fig_5_22",
    "FIGURE_TITLES",
]

FATHER_COLOUR = "#e6a700"  # yellow dots of Figs. 5.18-5.21
CHILDLESS_COLOUR = "#8c8c8c"  # grey dots
_MAX_POINTS = 20_000  # grains drawn per panel (a deterministic subsample beyond)
#: Titles of Figs. 5.18-5.21 by file stem.
FIGURE_TITLES = {
    "fig5_18": "Fig. 5.18 (Algorithm 2): energy dissipation",
    "fig5_19": "Fig. 5.19 (Algorithm 2): ejection model and e_min",
    "fig5_20": "Fig. 5.20 (Algorithm 2): shear velocity u*",
    "fig5_21": "Fig. 5.21 (Algorithm 2): grain diameter",
}


def _as_2d(v):
    v = np.asarray(v, float)
    return v[None, :] if v.ndim == 1 else v


def fig_genealogy(runs: Sequence[tuple[str, xr.Dataset]], title: str = "", n_trees: int = 5) -> Figure:
    """Genealogy trees, one column per case (the layout of Figs. 5.18-5.21).

    Parameters
    ----------
    runs : sequence of (label, Dataset)
        Outputs of :func:`trajdb.simulate.run_genealogy` (one or several seeds;
        grains recorded for at least some).
    title : str
    n_trees : int
        Individual trees drawn in the top row.

    Returns
    -------
    matplotlib.figure.Figure
        Top row: N(g), mean over the trees (black, standard error shaded) and
        the first trees (thin).  Middle row: mean total ejection energy per
        generation [J] and, on the right axis, the share of it held by
        childless grains (red dots, pooled over trees).  Bottom row: the
        ejection energy of every grain of the pooled trees per generation,
        fathers (yellow) and childless (grey).
    """
    ncol = len(runs)
    fig = Figure(figsize=(3.0 * ncol + 0.8, 8.2), layout="constrained")
    axes = fig.subplots(3, ncol, squeeze=False, sharex=True)
    rng = np.random.default_rng(0)  # only for the jitter and the subsample of the drawing
    for c, (label, ds) in enumerate(runs):
        g = ds.generation.values
        N = _as_2d(ds.N.values)
        n_seeds = N.shape[0]
        ax = axes[0, c]
        for s in range(min(n_trees, n_seeds)):
            y = np.where(N[s] > 0, N[s], np.nan)
            ax.plot(g, y, "-", color="0.6", lw=0.7, alpha=0.8)
        mean = np.nanmean(N, axis=0)
        se = np.nanstd(N, axis=0, ddof=1) / np.sqrt(np.isfinite(N).sum(axis=0)) if n_seeds > 1 else 0 * mean
        ym = np.where(mean > 0, mean, np.nan)
        positive = np.concatenate([ym[np.isfinite(ym)], N[:n_trees][N[:n_trees] > 0]])
        floor = 0.5 * positive.min() if positive.size else 0.1
        ax.fill_between(g, np.maximum(mean - se, floor), ym + se, where=np.isfinite(ym), color="k", alpha=0.15,
                        lw=0)
        ax.plot(g, ym, "o-", color="k", ms=3, lw=1.2, label=f"mean of {n_seeds} (± se)")
        ax.set_yscale("log")
        ax.set_ylim(bottom=floor)
        ax.set_title(label, fontsize=9)
        if c == 0:
            ax.set_ylabel("N(g)")
        ax.legend(fontsize=7, loc="best")
        # energy
        ax = axes[1, c]
        E = _as_2d(ds.energy.values)
        Em = np.nanmean(E, axis=0)
        ax.plot(g, np.where(Em > 0, Em, np.nan), "s-", color="tab:blue", ms=3, lw=1)
        ax.set_yscale("log")
        if c == 0:
            ax.set_ylabel("mean energy of the generation [J]", color="tab:blue", fontsize=8)
        ax2 = ax.twinx()
        CE = _as_2d(ds.childless_energy.values)
        with np.errstate(invalid="ignore", divide="ignore"):
            frac = np.nansum(CE, axis=0) / np.nansum(E, axis=0)
        ax2.plot(g, frac, "o", color="tab:red", ms=3.5)
        ax2.set_ylim(-0.02, 1.02)
        if c == ncol - 1:
            ax2.set_ylabel("energy share of childless grains", color="tab:red", fontsize=8)
        # grains
        ax = axes[2, c]
        if "grain_e1" in ds:
            ge = ds.grain_e1.values
            gg = ds.grain_generation.values.astype(float)
            fa = ds.grain_father.values.astype(bool)
            n_tr = int(ds.grain_seed.values.max()) + 1 if "grain_seed" in ds and ds.sizes["grain"] else 1
            idx = np.arange(ge.size)
            if ge.size > _MAX_POINTS:
                idx = np.sort(rng.choice(ge.size, _MAX_POINTS, replace=False))
            jit = rng.uniform(-0.3, 0.3, idx.size)
            for mask, col, lab in ((~fa[idx], CHILDLESS_COLOUR, "childless"), (fa[idx], FATHER_COLOUR, "father")):
                ax.scatter(gg[idx][mask] + jit[mask], ge[idx][mask], s=3, color=col, label=lab, lw=0, alpha=0.7)
            ax.set_yscale("log")
            ax.legend(fontsize=7, loc="best", markerscale=3,
                      title=f"{n_tr} tree(s)" + (f", {idx.size} of {ge.size}" if idx.size < ge.size else ""),
                      title_fontsize=7)
        if c == 0:
            ax.set_ylabel("grain energy e1 [J]")
        ax.set_xlabel("generation g")
    if title:
        fig.suptitle(title, fontsize=11)
    return fig


def fig_5_18(runs):
    """Fig. 5.18: dissipation models (see :func:`fig_genealogy`)."""
    return fig_genealogy(runs, FIGURE_TITLES["fig5_18"])


def fig_5_19(runs):
    """Fig. 5.19: ejection models and e_min (see :func:`fig_genealogy`)."""
    return fig_genealogy(runs, FIGURE_TITLES["fig5_19"])


def fig_5_20(runs):
    """Fig. 5.20: shear velocity (see :func:`fig_genealogy`)."""
    return fig_genealogy(runs, FIGURE_TITLES["fig5_20"])


def fig_5_21(runs):
    """Fig. 5.21: grain diameter (see :func:`fig_genealogy`)."""
    return fig_genealogy(runs, FIGURE_TITLES["fig5_21"])


def fig_5_22(panels: Mapping[str, tuple[str, Sequence[tuple[str, xr.Dataset]]]]) -> Figure:
    """Fig. 5.22: N(t) of the discrete-event simulation, one panel per parameter changed.

    Parameters
    ----------
    panels : mapping id -> (title, [(label, Dataset), ...])
        Outputs of :func:`trajdb.simulate.run_des`; the first seed of each is
        drawn.  A run that stopped at the particle cap ends early and is
        labelled "no steady state".

    Returns
    -------
    matplotlib.figure.Figure
    """
    n = len(panels)
    ncol = 3 if n > 2 else n
    nrow = math.ceil(n / ncol)
    fig = Figure(figsize=(4.3 * ncol, 3.4 * nrow), layout="constrained")
    axes = np.atleast_1d(fig.subplots(nrow, ncol, squeeze=False)).ravel()
    for ax, (pid, (title, runs)) in zip(axes, panels.items()):
        t_tr = None
        for label, ds in runs:
            N = _as_2d(ds.N.values)[0]
            steady = int(np.atleast_1d(ds["steady_state"].values)[0]) if "steady_state" in ds else \
                int(ds.attrs["steady_state"])
            lab = label if steady else f"{label} (no steady state)"
            ax.plot(ds.time.values, N, lw=0.9, label=lab)
            t_tr = ds.attrs.get("t_transient", t_tr)
        if t_tr is not None:
            ax.axvline(t_tr, color="0.5", ls=":", lw=0.8)
        ax.set_yscale("log")
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("N(t)")
        ax.legend(fontsize=7, loc="best")
    for ax in axes[n:]:
        ax.set_visible(False)
    fig.suptitle("Fig. 5.22 (Algorithm 3): number of grains N(t); dotted line: start of the statistics",
                 fontsize=11)
    return fig
