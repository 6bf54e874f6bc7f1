"""Figures 5.18-5.22 and Table 5.4 of the reference thesis (Algorithms 2 and 3).

The ``fig_*`` functions take Datasets from :func:`trajdb.simulate.run_genealogy`
and :func:`trajdb.simulate.run_des` and return a
:class:`matplotlib.figure.Figure` (built without pyplot); they do no I/O.
:func:`make_chapter5_sim` runs the sweeps of ``pipelines/sweeps/fig5_*.toml``
on the trajectory lookup and writes the figures (PNG, provenance in their
metadata) and Table 5.4 (Markdown and CSV, the thesis's values beside ours).

The thesis shows a single genealogy per panel; a single tree is mostly luck
(the standard setup's trees die out after 3 to 8 generations), so the top
row here shows the mean N(g) over many trees with its standard error and the
first few trees, and the bottom row pools the grains of the first trees.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

from trajdb.paths import DEFAULT_DATABASE, preset_path

__all__ = [
    "FATHER_COLOUR",
    "CHILDLESS_COLOUR",
    "fig_genealogy",
    "fig_5_18",
    "fig_5_19",
    "fig_5_20",
    "fig_5_21",
    "fig_5_22",
    "table_5_4",
    "table_5_4_markdown",
    "compute_chapter5_sim",
    "make_chapter5_sim",
]

logger = logging.getLogger(__name__)

FATHER_COLOUR = "#e6a700"  # yellow dots of Figs. 5.18-5.21
CHILDLESS_COLOUR = "#8c8c8c"  # grey dots
_MAX_POINTS = 20_000  # grains drawn per panel (a deterministic subsample beyond)
_SWEEPS_DIR = preset_path("sweeps")
_GENEALOGY_FIGS = ("fig5_18", "fig5_19", "fig5_20", "fig5_21")
_TITLES = {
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
    return fig_genealogy(runs, _TITLES["fig5_18"])


def fig_5_19(runs):
    """Fig. 5.19: ejection models and e_min (see :func:`fig_genealogy`)."""
    return fig_genealogy(runs, _TITLES["fig5_19"])


def fig_5_20(runs):
    """Fig. 5.20: shear velocity (see :func:`fig_genealogy`)."""
    return fig_genealogy(runs, _TITLES["fig5_20"])


def fig_5_21(runs):
    """Fig. 5.21: grain diameter (see :func:`fig_genealogy`)."""
    return fig_genealogy(runs, _TITLES["fig5_21"])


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


# --------------------------------------------------------------------------
# Table 5.4
# --------------------------------------------------------------------------

def _mean_se(ds, key):
    if key in ds.data_vars:
        v = np.asarray(ds[key].values, float)
        v = v[np.isfinite(v)]
        if v.size == 0:
            return float("nan"), float("nan")
        return float(v.mean()), (float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else float("nan"))
    return float(ds.attrs[key]), float("nan")


def table_5_4(results: Sequence[tuple[str, str, xr.Dataset, tuple | None]]) -> list[dict]:
    """Rows of Table 5.4: our statistics (mean and standard error over seeds) beside the thesis's.

    Parameters
    ----------
    results : sequence of (panel id, case label, Dataset, thesis row or None)
        DES outputs; the thesis row is (N_in, f_in, N_in f_in, f_out, steady).

    Returns
    -------
    list of dict
        Keys: test, case, N_in, N_in_se, N_in_thesis, f_in, f_in_se, f_in_thesis,
        balance, balance_se, balance_thesis, f_out, f_out_se, f_out_thesis,
        mean_N, mean_N_se, steady (steady seeds / seeds), steady_thesis, seeds.
    """
    rows = []
    for pid, label, ds, thesis in results:
        r = {"test": f"({pid})", "case": label}
        for key, tkey in (("N_in", 0), ("f_in", 1), ("balance", 2), ("f_out", 3)):
            m, se = _mean_se(ds, key)
            r[key], r[f"{key}_se"] = m, se
            r[f"{key}_thesis"] = float(thesis[tkey]) if thesis else float("nan")
        r["mean_N"], r["mean_N_se"] = _mean_se(ds, "mean_N")
        st = np.atleast_1d(ds["steady_state"].values) if "steady_state" in ds.data_vars else \
            np.array([ds.attrs["steady_state"]])
        r["seeds"] = int(st.size)
        r["steady"] = f"{'yes' if st.all() else ('no' if not st.any() else 'mixed')} ({int(st.sum())}/{st.size})"
        r["steady_thesis"] = str(thesis[4]) if thesis else ""
        rows.append(r)
    return rows


def _fmt(m, se, digits=4):
    if not math.isfinite(m):
        return "-"
    s = f"{m:.{digits}g}"
    return s + (f" ± {se:.2g}" if math.isfinite(se) else "")


def table_5_4_markdown(rows: Sequence[Mapping], header_lines: Sequence[str] = ()) -> str:
    """Table 5.4 as Markdown: each statistic as ours (mean ± standard error) / thesis."""
    L = list(header_lines)
    L.append("| test | case | N_in | N_in thesis | f_in [Hz] | f_in thesis | N_in f_in [Hz] | thesis | "
             "f_out [Hz] | f_out thesis | mean N | steady (seeds) | steady thesis |")
    L.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        L.append(f"| {r['test']} | {r['case']} | {_fmt(r['N_in'], r['N_in_se'])} | {r['N_in_thesis']:.4g} | "
                 f"{_fmt(r['f_in'], r['f_in_se'])} | {r['f_in_thesis']:.6g} | "
                 f"{_fmt(r['balance'], r['balance_se'])} | {r['balance_thesis']:.6g} | "
                 f"{_fmt(r['f_out'], r['f_out_se'])} | {r['f_out_thesis']:.6g} | "
                 f"{_fmt(r['mean_N'], r['mean_N_se'])} | {r['steady']} | {r['steady_thesis']} |")
    return "\n".join(L) + "\n"


# --------------------------------------------------------------------------
# Running the sweeps
# --------------------------------------------------------------------------

def compute_chapter5_sim(model, *, genealogy_seeds: int = 200, des_seeds: int = 5, root_seed=None,
                         workers: int = 1, sweeps_dir=None, des_overrides: Mapping | None = None,
                         n_grain_trees: int = 20) -> dict:
    """Run the sweeps of Figs. 5.18-5.22 on a trajectory model.

    Parameters
    ----------
    model : TrajectoryModel
    genealogy_seeds : int
        Trees per case of Figs. 5.18-5.21.
    des_seeds : int
        DES runs per case of Fig. 5.22 / Table 5.4 (the thesis: one).
    root_seed : int, optional
        Every case uses the same seeds (common random numbers); default
        :data:`trajdb.simulate.DEFAULT_ROOT_SEED`.
    workers : int
    sweeps_dir : path, optional
        Folder of ``fig5_18.toml`` ... ``fig5_22.toml`` (default ``pipelines/sweeps``).
    des_overrides : mapping, optional
        Applied to every DES case (e.g. a lower particle cap for a quick look).
    n_grain_trees : int
        Trees whose grains are kept for the bottom rows.

    Returns
    -------
    dict
        ``genealogy``: {fig: [(label, Dataset)]}; ``des``: {panel id: (title,
        [(label, Dataset, thesis row)])}; ``sweeps``: the loaded sweeps.
    """
    from trajdb.setup import load_sweep
    from trajdb.simulate.common import DEFAULT_ROOT_SEED
    from trajdb.studies.sweep import run_sweep

    root_seed = DEFAULT_ROOT_SEED if root_seed is None else root_seed
    sweeps_dir = Path(sweeps_dir) if sweeps_dir is not None else _SWEEPS_DIR
    sweeps = {name: load_sweep(sweeps_dir / f"{name}.toml") for name in _GENEALOGY_FIGS}
    sweeps["fig5_22"] = load_sweep(sweeps_dir / "fig5_22.toml", des_overrides or None)
    # every sweep through `trajdb sweep`'s engine: one task per (case, seed), here or on local processes
    run = dict(root_seed=root_seed, trajectory_model=model, progress=False,
               scheduler="synchronous" if workers <= 1 else "processes", workers=workers)
    out = {"genealogy": {}, "des": {}, "sweeps": sweeps}
    for name in _GENEALOGY_FIGS:
        logger.info("%s: %d cases x %d trees", name, len(sweeps[name].cases), genealogy_seeds)
        res = run_sweep(sweeps[name], seeds=genealogy_seeds, keep_first=n_grain_trees, **run)
        out["genealogy"][name] = res.cases
    logger.info("fig5_22: %d cases x %d runs", len(sweeps["fig5_22"].cases), des_seeds)
    res = iter(run_sweep(sweeps["fig5_22"], seeds=des_seeds, **run).cases)
    for panel in sweeps["fig5_22"].panels:
        cases = []
        for case in panel.cases:
            label, ds = next(res)
            cases.append((label, ds, case.thesis))
        out["des"][panel.id] = (panel.title, cases, panel.table)
    return out


def make_chapter5_sim(outdir, database=DEFAULT_DATABASE, seeds: int | None = None, quick: bool = False, *,
                      genealogy_seeds: int | None = None, workers: int = 1, root_seed=None,
                      trajectory_model=None) -> list[Path]:
    """Run the Chapter 5 sweeps and write Figs. 5.18-5.22 (PNG) and Table 5.4 (Markdown, CSV).

    Parameters
    ----------
    outdir : path
        Created if missing (e.g. ``figures/chapter5``).
    database : path
        Trajectory database of the lookup (default :data:`trajdb.setup.DEFAULT_DATABASE`).
    seeds : int, optional
        DES runs per case of Fig. 5.22 / Table 5.4 (default 5; quick: 1).
    quick : bool
        A quick look: fewer trees (20) and runs (1), particle cap 2e4.
    genealogy_seeds : int, optional
        Trees per case of Figs. 5.18-5.21 (default 200; quick: 20).
    workers : int
        Processes over seeds.
    root_seed : int, optional
        Default :data:`trajdb.simulate.DEFAULT_ROOT_SEED`; recorded in every file.
    trajectory_model : TrajectoryModel, optional
        Instead of the lookup on ``database``.

    Returns
    -------
    list of Path
        fig5_18.png ... fig5_22.png, table5_4.md, table5_4.csv.
    """
    from trajdb.io import provenance_attrs
    from trajdb.plots.writer import save_figure
    from trajdb.setup import TrajectoryConfig, trajectory_model as build_model
    from trajdb.simulate.common import DEFAULT_ROOT_SEED

    des_seeds = int(seeds) if seeds is not None else (1 if quick else 5)
    gen_seeds = int(genealogy_seeds) if genealogy_seeds is not None else (20 if quick else 200)
    root_seed = DEFAULT_ROOT_SEED if root_seed is None else root_seed
    # the lookup (its database opened and checked) before any folder is made: a bad path leaves nothing
    model = trajectory_model if trajectory_model is not None else build_model(TrajectoryConfig(database=str(database)))
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    data = compute_chapter5_sim(model, genealogy_seeds=gen_seeds, des_seeds=des_seeds, root_seed=root_seed,
                                workers=workers, des_overrides={"des.max_particles": 20_000} if quick else None)
    prov = provenance_attrs("Chapter 5 of the reference thesis: Algorithms 2 and 3",
                            {"root_seed": root_seed, "genealogy_seeds": gen_seeds, "des_seeds": des_seeds,
                             "quick": int(quick), **model.describe(),
                             "sweeps": ", ".join(str(s.source) for s in data["sweeps"].values())})
    written: list[Path] = []
    figs = {"fig5_18": fig_5_18, "fig5_19": fig_5_19, "fig5_20": fig_5_20, "fig5_21": fig_5_21}
    for name, fn in figs.items():
        path = outdir / f"{name}.png"
        save_figure(fn(data["genealogy"][name]), path, title=_TITLES[name], provenance=prov, dpi=100)
        written.append(path)
        logger.info("wrote %s", path)
    panels = {pid: (title, [(lab, ds) for lab, ds, _ in cases]) for pid, (title, cases, _) in data["des"].items()}
    path = outdir / "fig5_22.png"
    save_figure(fig_5_22(panels), path, title="Fig. 5.22 (Algorithm 3): N(t)", provenance=prov, dpi=100)
    written.append(path)
    results = [(pid, lab, ds, th) for pid, (_, cases, table) in data["des"].items() if table
               for lab, ds, th in cases]
    rows = table_5_4(results)
    header = [f"<!-- {k}: {v} -->" for k, v in prov.items()]
    header += ["", "Table 5.4 of the reference thesis, regenerated with Algorithm 3 on the trajectory lookup: "
               f"statistics from t = 1.5 s to T_final = 3 s, mean ± standard error over {des_seeds} run(s) per "
               "case (the thesis: one run, Newmark integration of every flight); the thesis's values beside.", ""]
    notes = ["", "Notes: the thesis does not print the parameter values of Table 5.4's rows; the values in "
             "the case column are inferred (see pipelines/sweeps/fig5_22.toml). Steady: the run reached "
             "T_final and |N_in f_in - f_out| <= 0.05 f_out; a run stopped at the particle cap is not steady "
             "and its statistics cover [1.5 s, stop]."]
    from trajdb.io import write_table

    md, cs = write_table(outdir, "table5_4", table_5_4_markdown(rows, header) + "\n".join(notes) + "\n", rows, prov)
    written += [md, cs]
    logger.info("wrote %s and %s", md, cs)
    return written
