"""Chapter 5 of the reference thesis: Algorithm 1 (Figs. 5.1-5.17), Algorithms 2 and 3 (Figs. 5.18-5.22, Table 5.4).

:func:`make_chapter5_salt` runs the Table 5.1 setup and the sweeps of
``pipelines/sweeps_saltation/`` and writes Figs. 5.1-5.17;
:func:`compute_chapter5_sim` runs the sweeps of ``pipelines/sweeps/fig5_*.toml``
on a trajectory model and :func:`make_chapter5_sim` writes Figs. 5.18-5.22
and Table 5.4 (:func:`table_5_4`, :func:`table_5_4_markdown`: the thesis's
values beside ours).  The figures are drawn by
:mod:`trajdb.plots.chapter5_salt` and :mod:`trajdb.plots.chapter5_sim`.
"""

from __future__ import annotations

import logging
import math
import tomllib
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

from trajdb.io import provenance_attrs, write_table
from trajdb.paths import DEFAULT_DATABASE, REPO_ROOT as _ROOT, preset_path
from trajdb.plots.chapter5_salt import (
    fig_diameter_distribution,
    fig_diameter_profile,
    fig_mono_poly_profiles,
    fig_profiles,
    fig_speed_ratio,
    fig_speed_ratio_compare,
    fig_sweep,
    fig_sweep_profiles,
    fig_time_series,
    fig_velocity_components,
)
from trajdb.plots.chapter5_sim import FIGURE_TITLES, fig_5_18, fig_5_19, fig_5_20, fig_5_21, fig_5_22
from trajdb.reports.writer import save_figure
from trajdb.setup import TrajectoryConfig, load_saltation_config, load_sweep, trajectory_model as build_model
from trajdb.simulate.common import DEFAULT_ROOT_SEED
from trajdb.simulate.saltation import run_saltation
from trajdb.studies.sweep import run_sweep

__all__ = ["run_bed", "make_chapter5_salt", "table_5_4", "table_5_4_markdown", "compute_chapter5_sim",
           "make_chapter5_sim"]

logger = logging.getLogger(__name__)

_SWEEPS_DIR = preset_path("sweeps")
_GENEALOGY_FIGS = ("fig5_18", "fig5_19", "fig5_20", "fig5_21")


def run_bed(ds: xr.Dataset):
    """The bed's diameter distribution of an Algorithm 1 run, rebuilt from its setup (``setup_toml``)."""
    return load_saltation_config(tomllib.loads(ds.attrs["setup_toml"])).bed


# --------------------------------------------------------------------------
# Algorithm 1: Figs. 5.1-5.17
# --------------------------------------------------------------------------

_QUICK = {"time.t_final": 0.4, "sampling.t_start": 0.2, "sampling.n_samples": 20, "initial.n0": 30,
          "initial.z_max": 0.05}


def _rel(path) -> str:
    """``path`` relative to the repository root where it lies inside it."""
    path = Path(path).resolve()
    return str(path.relative_to(_ROOT)) if path.is_relative_to(_ROOT) else str(path)


def _fig_title(name: str, what: str) -> str:
    """'Reference thesis Fig. 5.6 (Algorithm 1): ...' for the file stem ``fig5_06``."""
    return f"Reference thesis Fig. 5.{int(name.split('_')[1])} (Algorithm 1): {what}"


def make_chapter5_salt(outdir="figures/chapter5", quick: bool = False, seed: int = 0,
                       progress: bool = False) -> list[Path]:
    """Run Table 5.1 and the sweeps, and write Figs. 5.1-5.17 as PNG files into ``outdir``.

    ``quick`` shortens every run (T_final = 0.4 s) for smoke tests.  Each PNG
    carries its provenance (seed, quick flag, setup or sweep) in its metadata
    (:func:`trajdb.reports.writer.save_figure`).  Returns the paths written.
    """
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    over = dict(_QUICK) if quick else {}
    sweeps = preset_path("sweeps_saltation")
    setup_path = preset_path("table51.toml")
    common = {"seed": seed, "quick": int(quick), "overrides": ", ".join(f"{k} = {v}" for k, v in over.items())}
    written: list[Path] = []

    def save(fig: Figure, name: str, what: str, source: dict):
        prov = provenance_attrs("Chapter 5 of the reference thesis: Algorithm 1", {**common, **source})
        written.append(save_figure(fig, outdir / f"{name}.png", title=_fig_title(name, what), provenance=prov,
                                   dpi=110))

    base = run_saltation(setup_path, seed=seed, progress=progress, overrides=over or None)
    src = {"setup": base.attrs.get("setup_name", ""), "setup_file": _rel(setup_path)}
    save(fig_time_series(base), "fig5_01", "time series", src)
    save(fig_profiles(base), "fig5_02", "concentration and mass-flux profiles", src)
    save(fig_speed_ratio(base), "fig5_03", "grain speed, wind speed and their ratio", src)
    save(fig_velocity_components(base), "fig5_04", "velocity components", src)

    def sweep(name):
        sw = load_sweep(sweeps / f"{name}.toml", over or None)
        return sw, run_sweep(sw, seeds=1, root_seed=seed, progress=progress).cases  # `trajdb sweep`'s engine

    def sweep_source(sw, runs) -> dict:
        return {"sweep": sw.name, "sweep_file": _rel(sw.source),
                "setup": runs[0][1].attrs.get("setup_name", ""), "cases": "; ".join(label for label, _ in runs)}

    sw, runs = sweep("fig5_05")
    save(fig_sweep_profiles(runs, sw.description), "fig5_05", sw.description or sw.name, sweep_source(sw, runs))
    for name, speed in (("fig5_06", None), ("fig5_07", None), ("fig5_08", None), ("fig5_09", None),
                        ("fig5_10", "fig5_11"), ("fig5_12", "fig5_13")):
        sw, runs = sweep(name)
        save(fig_sweep(runs, sw.description), name, sw.description or sw.name, sweep_source(sw, runs))
        if speed:
            save(fig_speed_ratio_compare(runs, sw.description), speed,
                 f"speed ratio, {sw.description or sw.name}", sweep_source(sw, runs))
    sw, runs = sweep("fig5_14")
    (_, mono), (_, poly) = runs
    src = sweep_source(sw, runs)
    save(fig_diameter_distribution(run_bed(poly)), "fig5_14", "diameter distribution of the bed", src)
    save(fig_diameter_profile(poly), "fig5_15", "grain diameter against height", src)
    save(fig_mono_poly_profiles(mono, poly), "fig5_16", "monodisperse and polydisperse profiles", src)
    save(fig_speed_ratio_compare(runs, sw.description), "fig5_17",
         f"speed ratio, {sw.description or sw.name}", src)
    logger.info("wrote %d chapter-5 (Algorithm 1) figures to %s", len(written), outdir)
    return written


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
        save_figure(fn(data["genealogy"][name]), path, title=FIGURE_TITLES[name], provenance=prov, dpi=100)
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
    md, cs = write_table(outdir, "table5_4", table_5_4_markdown(rows, header) + "\n".join(notes) + "\n", rows, prov)
    written += [md, cs]
    logger.info("wrote %s and %s", md, cs)
    return written
