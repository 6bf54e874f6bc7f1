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

__all__ = ["fig_des_regime_map", "map_markdown", "make_map", "fig_des_flux_map", "flux_map_markdown",
           "make_flux_map"]

logger = logging.getLogger(__name__)

_REGIME_COLOURS = ("#4c9a5b", "#c4453c", "#d9c27a")  # steady, runaway, not steady
_REGIME_LABELS = ("steady", "runaway", "not steady")


def _machine() -> str:
    import os
    import platform

    return f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores"


def _on_cluster(workers: int, run):
    """``run(scheduler)`` on a local cluster of ``workers`` processes (>= 2; reached by its tcp address) or
    here (1): (its result, a line saying which)."""
    if workers >= 2:
        from trajdb.cluster import local_cluster

        with local_cluster(workers) as (address, note):
            return run(address), note
    return run("synchronous"), "one process, no cluster"


def _grid_rows(ds: xr.Dataset, coords: dict, columns: dict) -> list[dict]:
    """One table row per cell of a map over two dimensions: ``coords`` {column: dimension} then ``columns``
    {column: (variable, cast)}, in the order of the cells (first dimension slowest)."""
    (ca, da), (cb, db) = coords.items()
    rows = []
    for i, a in enumerate(ds[da].values):
        for j, b in enumerate(ds[db].values):
            rows.append({ca: float(a), cb: float(b),
                         **{c: cast(ds[v].values[i, j]) for c, (v, cast) in columns.items()}})
    return rows


def _write_map(outdir: Path, stem: str, fig: Figure, fig_title: str, ds: xr.Dataset, markdown: str, rows,
               title: str, extra: dict) -> list[Path]:
    """fig_<stem>.png, <stem>.md/.csv and <stem>.nc of a map, each with the provenance of ``title`` + ``extra``."""
    from trajdb.io import provenance_attrs, write_netcdf, write_table
    from trajdb.plots.writer import save_figure

    prov = provenance_attrs(title, extra)
    written = [save_figure(fig, outdir / f"fig_{stem}.png", title=fig_title, provenance=prov)]
    header = "\n".join(f"<!-- {k}: {v} -->" for k, v in prov.items())
    written += write_table(outdir, stem, header + "\n\n" + markdown, rows, prov)
    written.append(write_netcdf(ds, outdir / f"{stem}.nc", title=f"trajdb: {title}"))
    return written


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
    return _grid_rows(ds, {"alpha_sup": "alpha_sup", "e_min_J": "e_min"},
                      {"regime": ("regime", int), "steady_fraction": ("steady", float), "mean_N": ("mean_N", float),
                       "N_in_f_in_Hz": ("balance", float), "f_out_Hz": ("f_out", float),
                       "imbalance": ("imbalance", float)})


def make_map(outdir, *, database=None, workers: int = 2, quick: bool = False, progress: bool = True,
             seeds: int = 1) -> list[Path]:
    """Run the (alpha_sup, e_min) map of Algorithm 3 and write fig_des_regime_map.png, des_regime_map.{md,csv,nc}.

    ``workers >= 2`` runs it on a local cluster of that many worker processes
    (the tasks/s reported are that cluster's); 1 runs it here.  ``quick``: a
    6 x 6 map with T_final = 1 s (a smoke test, not the figure).
    """
    from trajdb.paths import DEFAULT_DATABASE, resolve_database
    from trajdb.studies.maps import DEFAULT_ALPHA_SUP, DEFAULT_E_MIN, des_regime_map

    database = resolve_database(database or DEFAULT_DATABASE, "--database")  # checked before any folder is made
    alpha, emin = DEFAULT_ALPHA_SUP, DEFAULT_E_MIN
    over = None
    if quick:
        alpha, emin = alpha[::4] + alpha[-1:], emin[::4] + emin[-1:]
        over = {"des.t_final": 1.0, "des.t_transient": 0.5}
    ds, note = _on_cluster(workers, lambda sched: des_regime_map(
        alpha_sup=alpha, e_min=emin, scheduler=sched, database=database, progress=progress, seeds=seeds,
        overrides=over))
    machine = _machine()
    ds.attrs.update(cluster=note, machine=machine)
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    return _write_map(outdir, "des_regime_map", fig_des_regime_map(ds),
                      "Algorithm 3 over (alpha_sup, e_min): steady or runaway", ds,
                      map_markdown(ds, f"{note}; {machine}"), _rows(ds),
                      "Algorithm 3 regime map over (alpha_sup, e_min)",
                      {"database": str(database), "quick": int(quick), "cluster": note, "machine": machine,
                       "wall_seconds": ds.attrs["wall_seconds"], "tasks_per_second": ds.attrs["tasks_per_second"]})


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


def flux_map_markdown(ds: xr.Dataset, cluster_note: str) -> str:
    """The phases' wall times and tasks/s, the check against Algorithm 1, the map as a table."""
    a = ds.attrs
    nd, nu = ds.sizes["d"], ds.sizes["ustar"]
    per_cell = a["cell_wall_seconds"] / max(a["cell_tasks"], 1)
    L = [f"Q of the DES with wind feedback over {nd} d x {nu} u* = {nd * nu} cells, each cell one task (build its "
         f"wind family, {a['families_reused']} of them found built and reused, then run the DES); Algorithm 1 at "
         f"{ds.sizes['ustar_alg1']} u* per d ({a['alg1_tasks']} runs) for the families' shapes and the check.", "",
         f"Wall time **{a['wall_seconds']:.1f} s** ({cluster_note}): Algorithm 1 phase {a['alg1_wall_seconds']:.1f} s "
         f"({a['alg1_tasks']} tasks, {a.get('alg1_reused', 0)} of them found run and reused, "
         f"**{a['alg1_tasks_per_second']:.3g} tasks/s**), cell phase "
         f"{a['cell_wall_seconds']:.1f} s ({a['cell_tasks']} tasks, **{a['cell_tasks_per_second']:.3g} tasks/s**, "
         f"{per_cell:.2g} s a cell). Mean per cell: family {float(ds['wall_family'].mean()):.2f} s, "
         f"DES {float(ds['wall_des'].mean()):.2f} s. A map of n cells on w such workers takes about "
         f"n / ({a['cell_tasks_per_second']:.3g} x w / 2) s (families built once are reused).", "",
         f"DES / Algorithm 1, Q, where both reached a steady state: held-out runs (not used for any shape) "
         f"median {a['held_out_Q_ratio_median']:.3g}, range {a['held_out_Q_ratio_range']} "
         f"({a['held_out_cells']} cells); reference runs (the shape's own u*) median "
         f"{a['reference_Q_ratio_median']:.3g}, range {a['reference_Q_ratio_range']} ({a['reference_cells']} cells).",
         "", "Q [g m-1 s-1] of the DES per cell (* not steady); rows: d [um], columns: u* [m s-1].", "",
         "| d | " + " | ".join(f"{v:g}" for v in ds["ustar"].values) + " |", "|---|" + "---|" * nu]
    for i, d in enumerate(ds["d"].values):
        cells = [f"{1e3 * q:.3g}" + ("*" if s == 0 else "") for q, s in zip(ds["Q"].values[i], ds["steady"].values[i])]
        L.append(f"| {d * 1e6:.0f} | " + " | ".join(cells) + " |")
    L += ["", "Against Algorithm 1:", "", "| d [um] | u* [m s-1] | run | Q Algorithm 1 | Q DES | DES / Alg. 1 | "
          "steady (Alg. 1, DES) |", "|---|---|---|---|---|---|---|"]
    col = {float(u): k for k, u in enumerate(ds["ustar"].values)}
    for i, d in enumerate(ds["d"].values):
        for j, u in enumerate(ds["ustar_alg1"].values):
            k = col.get(float(u))
            s_des = "-" if k is None else int(ds["steady"].values[i, k])
            L.append(f"| {d * 1e6:.0f} | {u:g} | {'reference' if ds['role_alg1'].values[j] == 0 else 'held out'} | "
                     f"{ds['Q_alg1'].values[i, j]:.4g} | {ds['Q_des_at_alg1'].values[i, j]:.4g} | "
                     f"{ds['Q_ratio'].values[i, j]:.3f} | {int(ds['steady_alg1'].values[i, j])}, {s_des} |")
    return "\n".join(L) + "\n"


def _flux_rows(ds: xr.Dataset) -> list[dict]:
    return _grid_rows(ds, {"d_m": "d", "ustar_m_s": "ustar"},
                      {"Q_kg_m_s": ("Q", float), "mean_N": ("mean_N", float),
                       "ustar_surface_m_s": ("ustar_surface", float), "steady": ("steady", int),
                       "stop_reason": ("stop_reason", str), "wall_family_s": ("wall_family", float),
                       "wall_des_s": ("wall_des", float)})


def make_flux_map(outdir, *, workers: int = 2, quick: bool = False, progress: bool = True, family_root=None,
                  seed: int = 0, config: str = "feedback/quartz242") -> list[Path]:
    """Run the Q(u*, d) map of the DES with feedback and write fig_des_flux_map.png, des_flux_map.{md,csv,nc}.

    ``workers >= 2`` runs it on a local cluster of that many worker processes
    (the tasks/s reported are that cluster's); 1 runs it here.  Families go
    to ``family_root`` (default OUT/families) and are reused by a rerun.
    ``quick``: 2 d x 3 u*, coarse families, 2 s runs (a smoke test, not the figure).
    """
    from trajdb.setup import load_saltation_config
    from trajdb.studies import flux_map as fm

    load_saltation_config(config)  # a bad preset is reported before any folder is made
    outdir = Path(outdir)
    kw: dict = dict(family_root=Path(family_root) if family_root is not None else outdir / "families",
                    progress=progress, seed=seed)
    if quick:
        kw.update(diameters=(2.0e-4, 4.0e-4), ustars=(0.3, 0.5, 0.7), reference_ustar=(0.5,), check_ustar=(0.7,),
                  axes=fm.QUICK_AXES, state_step=0.25, des_times=(2.0, 1.0),
                  overrides={"time.t_final": 2.0, "sampling.t_start": 1.0, "sampling.n_samples": 20})
    ds, note = _on_cluster(workers, lambda sched: fm.flux_map(config, scheduler=sched, **kw))
    machine = _machine()
    ds.attrs.update(cluster=note, machine=machine)
    return _write_map(outdir, "des_flux_map", fig_des_flux_map(ds), "Q over (u*, d), DES with wind feedback", ds,
                      flux_map_markdown(ds, f"{note}; {machine}"), _flux_rows(ds),
                      "Q over (u*, d): discrete events with wind feedback on wind families",
                      {"preset": config, "quick": int(quick), "cluster": note, "machine": machine,
                       "wall_seconds": ds.attrs["wall_seconds"],
                       "cell_tasks_per_second": ds.attrs["cell_tasks_per_second"],
                       "families": str(kw["family_root"])})
