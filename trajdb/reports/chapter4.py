"""Chapter 4 of the reference thesis: the numerical tests of Ejection Model 2, Figs. 4.2, 4.5-4.10 and Table 4.1.

:func:`compute_chapter4` runs the tests of §4.2.3 with the impact models of
:mod:`trajdb.impact`; :func:`table_4_1` and :func:`table_4_1_markdown` make
Table 4.1 of them; :func:`make_chapter4` computes, draws (with
:mod:`trajdb.plots.chapter4`) and writes everything into a folder (PNG figures
with provenance in their metadata, Table 4.1 as Markdown and CSV).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from trajdb.impact.ejection import EjectionSequential, max_n_ejected, mean_n_ejected
from trajdb.io import provenance_attrs, write_table
from trajdb.plots.chapter4 import (
    FIG_4_5_E_MIN,
    FIG_4_5_E_POST,
    FIG_4_6_S,
    FIG_4_7_S,
    THESIS_TABLE_4_1,
    fig_4_2,
    fig_4_5,
    fig_4_6,
    fig_4_7,
    fig_4_8,
    fig_4_9,
    fig_4_10,
)
from trajdb.reports.writer import save_figure

__all__ = ["DEFAULT_SEED", "Chapter4Data", "compute_chapter4", "table_4_1", "table_4_1_markdown", "make_chapter4"]

logger = logging.getLogger(__name__)

#: Seed used by :func:`make_chapter4` when no generator is given (recorded in every output).
DEFAULT_SEED = 20210401


# --------------------------------------------------------------------------
# Data
# --------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Chapter4Data:
    """Everything the Chapter 4 figures and table show.

    Attributes
    ----------
    n : int
        Tests per value of S.
    sequences : list of (e_post [J], residual [J], extracted [J])
        Single extraction sequences for Fig. 4.5 (threshold ``e_min_fig45``).
    e_min_fig45 : float [J]
    residuals : dict k -> array [1]
        Normalised residuals X_k, k = 1, 2, 3 (Fig. 4.6), drawn with S = ``S_fig46``.
    S_fig46 : float
    n_extractions : dict S -> int array (n,)
        Number of extractions N of each test (Figs. 4.7, 4.8).
    n_ejected : dict S -> int array (n,)
        N_ej of each test (Figs. 4.9, 4.10, Table 4.1), from the same tests.
    """

    n: int
    sequences: list
    e_min_fig45: float
    residuals: dict
    S_fig46: float
    n_extractions: dict
    n_ejected: dict


def _normalised_tests(S: float, n: int, rng: np.random.Generator):
    seq = EjectionSequential(e_min=S).extraction_sequences(np.ones(n), rng)
    return seq


def compute_chapter4(rng: np.random.Generator, n: int = 10_000,
                     S_grid: Sequence[float] | None = None) -> Chapter4Data:
    """Run the numerical tests of §4.2.3 with Ejection Model 2.

    Parameters
    ----------
    rng : numpy.random.Generator
    n : int
        Tests per value of S (the thesis uses 10000).
    S_grid : sequence of float, optional
        Values of S for Figs. 4.8 and 4.10 besides those of Table 4.1 and
        Figs. 4.7, 4.9; default 40 values log-spaced over [1e-3, 1].
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    n = int(n)
    if n < 1:
        raise ValueError(f"n = {n!r} must be >= 1")
    ej45 = EjectionSequential(e_min=FIG_4_5_E_MIN)
    sequences = []
    for e_post in FIG_4_5_E_POST:
        res, ext = ej45.extraction_sequence(e_post, rng)
        sequences.append((e_post, res, ext))
    seq46 = _normalised_tests(FIG_4_6_S, n, rng)
    residuals = {k: seq46.normalised_residual(k) for k in (1, 2, 3)}
    grid = np.geomspace(1e-3, 1.0, 40) if S_grid is None else np.asarray(S_grid, float)
    values = sorted(set(np.round(grid, 12).tolist()) | set(THESIS_TABLE_4_1) | set(FIG_4_7_S))
    n_ext, n_ej = {}, {}
    for S in values:
        seq = _normalised_tests(S, n, rng)
        n_ext[S] = seq.n_extractions
        n_ej[S] = seq.n_ejected
    return Chapter4Data(n, sequences, FIG_4_5_E_MIN, residuals, FIG_4_6_S, n_ext, n_ej)


def table_4_1(n_ejected: Mapping[float, np.ndarray]) -> list[dict]:
    """Rows of Table 4.1 from the N_ej samples, with the thesis's values and the closed form.

    Columns: S, theoretical N_ej^max = floor(1/S), numerical N_ej^max, most likely
    N_ej, mean N_ej with its Monte Carlo standard error, the thesis's mean, and
    the closed form -ln S (:func:`trajdb.impact.ejection.mean_n_ejected`).
    """
    rows = []
    for S, (t_max, t_nmax, t_mode, t_mean) in THESIS_TABLE_4_1.items():
        x = np.asarray(n_ejected[S])
        counts = np.bincount(x)
        rows.append({
            "S": S,
            "theoretical_max": int(max_n_ejected(S)),
            "numerical_max": int(x.max()),
            "most_likely": int(np.argmax(counts)),
            "mean": float(x.mean()),
            "mean_se": float(x.std(ddof=1) / math.sqrt(x.size)),
            "closed_form_mean": float(mean_n_ejected(S)),
            "thesis_numerical_max": t_nmax,
            "thesis_most_likely": t_mode,
            "thesis_mean": t_mean,
            "n_tests": int(x.size),
        })
    return rows


def table_4_1_markdown(rows: Sequence[Mapping], header_lines: Sequence[str] = ()) -> str:
    """Table 4.1 as Markdown (thesis values in parentheses)."""
    out = [*header_lines]
    out += ["| S | theoretical N_ej^max = floor(1/S) | numerical N_ej^max (thesis) | most likely N_ej (thesis) "
            "| mean N_ej ± s.e. | thesis mean | closed form -ln S |",
            "|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        out.append(f"| {r['S']:g} | {r['theoretical_max']} | {r['numerical_max']} ({r['thesis_numerical_max']}) | "
                   f"{r['most_likely']} ({r['thesis_most_likely']}) | {r['mean']:.3f} ± {r['mean_se']:.3f} | "
                   f"{r['thesis_mean']:.2f} | {r['closed_form_mean']:.3f} |")
    return "\n".join(out) + "\n"


# --------------------------------------------------------------------------
# Everything, written to a folder
# --------------------------------------------------------------------------

def make_chapter4(outdir, rng: np.random.Generator | None = None, n: int = 10_000) -> list[Path]:
    """Compute and write Figs. 4.2, 4.5-4.10 (PNG) and Table 4.1 (Markdown and CSV) into ``outdir``.

    Parameters
    ----------
    outdir : path
        Created if missing (e.g. ``figures/chapter4``).
    rng : numpy.random.Generator, optional
        Default ``numpy.random.default_rng(DEFAULT_SEED)``: the files are
        reproducible; the seed (or "caller's generator") is recorded in each.
    n : int
        Tests per value of S (the thesis uses 10000).

    Returns
    -------
    list of Path
        The files written.
    """
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    seed = DEFAULT_SEED if rng is None else "caller's generator"
    if rng is None:
        rng = np.random.default_rng(DEFAULT_SEED)
    logger.info("chapter 4: %d tests per S, seed %s", n, seed)
    data = compute_chapter4(rng, n=n)
    prov = provenance_attrs("Chapter 4 of the reference thesis: impact models",
                            {"seed": seed, "n_tests_per_S": n, "ejection_model": "EjectionSequential (Model 2)"})
    figures = {
        "fig4_2.png": (fig_4_2(), "alpha_inf and alpha_sup of Dissipation Model 2, Eq. (4.3)"),
        "fig4_5.png": (fig_4_5(data.sequences, data.e_min_fig45), "consecutive extractions of energy"),
        "fig4_6.png": (fig_4_6(data.residuals, data.S_fig46), "pdf of the normalised residuals, Eq. (4.21)"),
        "fig4_7.png": (fig_4_7(data.n_extractions), "number of extractions against Eq. (4.23)"),
        "fig4_8.png": (fig_4_8(data.n_extractions), "number of extractions over S"),
        "fig4_9.png": (fig_4_9(data.n_ejected), "number of ejected grains"),
        "fig4_10.png": (fig_4_10(data.n_ejected), "mean number of ejected grains against S"),
    }
    written: list[Path] = []
    for name, (fig, title) in figures.items():
        path = save_figure(fig, outdir / name, provenance=prov, dpi=110,
                           title=f"Reference thesis Fig. {name[3:].split('.')[0].replace('_', '.')}: {title}")
        written.append(path)
        logger.info("wrote %s", path)

    rows = table_4_1(data.n_ejected)
    header = [f"<!-- {k}: {v} -->" for k, v in prov.items()]
    header += ["", "Table 4.1 of the reference thesis, regenerated: Ejection Model 2, "
               f"{n} tests per S (thesis: 10000); thesis values in parentheses.", ""]
    notes = ["", "Notes: the closed form of the mean is derived in "
             "`trajdb.impact.ejection.mean_n_ejected` (E[N_ej] = -ln S). The thesis prints a theoretical "
             "N_ej^max of 4 at S = 0.2, but floor(1/0.2) = 5 (Eq. 4.14); as for 2 at S = 0.5, the bound is "
             "reached only with probability zero (every extraction exactly S). The numerical maximum and the "
             "most likely value are sample statistics of this run."]
    md, cs = write_table(outdir, "table4_1", table_4_1_markdown(rows, header) + "\n".join(notes) + "\n", rows, prov)
    written += [md, cs]
    logger.info("wrote %s and %s", md, cs)
    return written
