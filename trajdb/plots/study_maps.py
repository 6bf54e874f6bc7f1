"""The regime map of Algorithm 3 over (alpha_sup, e_min) (``trajdb figures map``, issue 15 item 2).

:func:`fig_des_regime_map` draws (a) the regime of every cell — steady,
runaway, not steady — with contours of the mean number of grains, and (b)
the Eq. (5.1) balance (N_in f_in - f_out) / f_out of every cell, the
steady-state tolerance band outlined; the thesis's standard setup (Table 5.3)
and the Fig. 5.22 (b, c) cases are marked.  :func:`make_map` runs the map on
a local cluster and writes the figure, a table (Markdown, CSV) with the wall
time and the measured tasks/s, and the NetCDF of the map.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import xarray as xr
from matplotlib.colors import BoundaryNorm, ListedColormap, SymLogNorm
from matplotlib.figure import Figure

__all__ = ["fig_des_regime_map", "map_markdown", "make_map"]

logger = logging.getLogger(__name__)

_REGIME_COLOURS = ("#4c9a5b", "#c4453c", "#d9c27a")  # steady, runaway, not steady
_REGIME_LABELS = ("steady", "runaway", "not steady")


def _edges(v, log=False):
    v = np.log10(v) if log else np.asarray(v, float)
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


def map_markdown(ds: xr.Dataset, cluster_note: str) -> str:
    """Counts of each regime, the wall time and tasks/s, and one row per alpha_sup."""
    reg = ds["regime"].values
    L = [f"Algorithm 3 over {ds.sizes['alpha_sup']} alpha_sup x {ds.sizes['e_min']} e_min = {reg.size} cells, "
         f"{ds.attrs.get('n_seeds', 1)} run(s) each: {int((reg == 0).sum())} steady, {int((reg == 1).sum())} runaway, "
         f"{int((reg == 2).sum())} not steady.", "",
         f"Wall time {ds.attrs['wall_seconds']:.1f} s for {ds.attrs['tasks_run']} runs: "
         f"**{ds.attrs['tasks_per_second']:.3g} tasks/s** ({cluster_note}). A finer map of n cells on a cluster "
         f"of w such workers takes about n / ({ds.attrs['tasks_per_second']:.3g} x w / 2) s.", "",
         "Regime per cell (S steady, R runaway, . not steady); columns: e_min [J], rows: alpha_sup.", "",
         "| alpha_sup | " + " | ".join(f"{v:.2g}" for v in ds["e_min"].values) + " |",
         "|---|" + "---|" * ds.sizes["e_min"]]
    sym = {0: "S", 1: "R", 2: "."}
    for i, a in enumerate(ds["alpha_sup"].values):
        L.append(f"| {a:.3g} | " + " | ".join(sym[int(r)] for r in reg[i]) + " |")
    return "\n".join(L) + "\n"


def _rows(ds: xr.Dataset) -> list[dict]:
    rows = []
    for i, a in enumerate(ds["alpha_sup"].values):
        for j, e in enumerate(ds["e_min"].values):
            rows.append({"alpha_sup": float(a), "e_min_J": float(e), "regime": int(ds["regime"].values[i, j]),
                         "steady_fraction": float(ds["steady"].values[i, j]),
                         "mean_N": float(ds["mean_N"].values[i, j]),
                         "N_in_f_in_Hz": float(ds["balance"].values[i, j]),
                         "f_out_Hz": float(ds["f_out"].values[i, j]),
                         "imbalance": float(ds["imbalance"].values[i, j])})
    return rows


def make_map(outdir, *, database=None, workers: int = 2, quick: bool = False, progress: bool = True,
             seeds: int = 1) -> list[Path]:
    """Run the (alpha_sup, e_min) map of Algorithm 3 and write fig_des_regime_map.png, des_regime_map.{md,csv,nc}.

    ``workers >= 2`` runs it on a local cluster of that many worker processes
    (the tasks/s reported are that cluster's); 1 runs it here.  ``quick``: a
    6 x 6 map with T_final = 1 s (a smoke test, not the figure).
    """
    from trajdb.io import provenance_attrs, write_netcdf, write_table
    from trajdb.paths import DEFAULT_DATABASE, resolve_database
    from trajdb.plots.writer import save_figure
    from trajdb.studies.maps import DEFAULT_ALPHA_SUP, DEFAULT_E_MIN, des_regime_map

    database = resolve_database(database or DEFAULT_DATABASE, "--database")  # checked before any folder is made
    alpha, emin = DEFAULT_ALPHA_SUP, DEFAULT_E_MIN
    over = None
    if quick:
        alpha, emin = alpha[::4] + alpha[-1:], emin[::4] + emin[-1:]
        over = {"des.t_final": 1.0, "des.t_transient": 0.5}
    kw = dict(database=database, progress=progress, seeds=seeds, overrides=over)
    if workers >= 2:
        from distributed import LocalCluster

        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                          dashboard_address=None,
                          scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"}) as cl:
            ds = des_regime_map(alpha_sup=alpha, e_min=emin, scheduler=cl.scheduler_address, **kw)
        note = f"a LocalCluster of {workers} worker processes reached by its tcp address, on this machine"
    else:
        ds = des_regime_map(alpha_sup=alpha, e_min=emin, scheduler="synchronous", **kw)
        note = "one process, no cluster"
    import os
    import platform

    machine = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores"
    ds.attrs["cluster"] = note
    ds.attrs["machine"] = machine
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    prov = provenance_attrs("Algorithm 3 regime map over (alpha_sup, e_min)",
                            {"database": str(database), "quick": int(quick), "cluster": note, "machine": machine,
                             "wall_seconds": ds.attrs["wall_seconds"],
                             "tasks_per_second": ds.attrs["tasks_per_second"]})
    written = [save_figure(fig_des_regime_map(ds), outdir / "fig_des_regime_map.png",
                           title="Algorithm 3 over (alpha_sup, e_min): steady or runaway", provenance=prov)]
    header = "\n".join(f"<!-- {k}: {v} -->" for k, v in prov.items())
    written += write_table(outdir, "des_regime_map", header + "\n\n" + map_markdown(ds, f"{note}; {machine}"),
                           _rows(ds), prov)
    written.append(write_netcdf(ds, outdir / "des_regime_map.nc", title="trajdb: Algorithm 3 regime map"))
    return written
