"""Figures 4.2 and 4.5-4.10 of the reference thesis (impact models).

The ``fig_*`` functions take data and return a :class:`matplotlib.figure.Figure`
(built without pyplot, so no global state and no display is touched); they do
no I/O.  Beside them: the parameters of the figures and the thesis's Table 4.1
(:data:`THESIS_TABLE_4_1`, drawn in Fig. 4.10).
:func:`trajdb.reports.chapter4.compute_chapter4` makes the data with the
impact models of :mod:`trajdb.impact`;
:func:`trajdb.reports.chapter4.make_chapter4` computes, draws and writes
everything into a folder (PNG figures, Table 4.1 as Markdown and CSV).
"""

from __future__ import annotations

import math
from typing import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from trajdb.impact.dissipation import DissipationEnergyAngle
from trajdb.impact.ejection import (
    mean_n_ejected,
    n_extractions_pmf,
    residual_pdf,
)

__all__ = [
    "THESIS_TABLE_4_1",
    "FIG_4_2_DISSIPATION",
    "FIG_4_5_E_MIN",
    "FIG_4_5_E_POST",
    "FIG_4_6_S",
    "FIG_4_7_S",
    "FIG_4_9_S_HIGH",
    "FIG_4_9_S_LOW",
    "fig_4_2",
    "fig_4_5",
    "fig_4_6",
    "fig_4_7",
    "fig_4_8",
    "fig_4_9",
    "fig_4_10",
]

#: Table 4.1 of the reference thesis (10000 tests per S):
#: S -> (theoretical N_ej^max, numerical N_ej^max, most likely N_ej, mean N_ej).
THESIS_TABLE_4_1: dict[float, tuple[int, int, int, float]] = {
    0.9: (1, 1, 0, 0.11),
    0.8: (1, 1, 0, 0.22),
    0.7: (1, 1, 0, 0.36),
    0.6: (1, 1, 1, 0.51),
    0.5: (2, 1, 1, 0.69),
    0.4: (2, 2, 1, 0.91),
    0.3: (3, 3, 1, 1.20),
    0.2: (4, 4, 1, 1.61),
    0.1: (10, 6, 2, 2.31),
    0.01: (100, 12, 4, 4.61),
    0.001: (1000, 19, 7, 6.89),
}

# Fig. 4.2 parameters (caption): alpha0_inf = 0.3, alpha0_sup = 0.8, e_inf = e_sup = 1e-8 J.
FIG_4_2_DISSIPATION = DissipationEnergyAngle(alpha0_inf=0.3, alpha0_sup=0.8, e_inf=1e-8, e_sup=1e-8)
FIG_4_5_E_MIN = 1e-9  # J, caption of Fig. 4.5
FIG_4_5_E_POST = (1e-8, 1e-7, 1e-6)  # J, "different values of e0_post"
FIG_4_6_S = 1e-6  # "a small value" of S, so that X_1..X_3 are (almost) always drawn
FIG_4_7_S = (0.5, 0.1, 0.01, 0.001)
FIG_4_9_S_HIGH = (0.9, 0.8, 0.7, 0.6, 0.5)
FIG_4_9_S_LOW = (0.4, 0.3, 0.2, 0.1, 0.01, 0.001)


# --------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------

def fig_4_2(dissipation: DissipationEnergyAngle = FIG_4_2_DISSIPATION, e0=None,
            theta0_lines: Sequence[float] = (15.0, 30.0, 60.0, 90.0), theta0=None,
            e0_lines: Sequence[float] = (2e-9, 1e-8, 5e-8)) -> Figure:
    """Fig. 4.2: alpha_inf and alpha_sup of Dissipation Model 2 (Eq. 4.3) against e0 and theta0."""
    e0 = np.geomspace(1e-10, 1e-6, 300) if e0 is None else np.asarray(e0, float)
    theta0 = np.linspace(0.0, 90.0, 181) if theta0 is None else np.asarray(theta0, float)
    fig = Figure(figsize=(10, 4), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    colors = [f"C{i}" for i in range(10)]
    for c, th in zip(colors, theta0_lines):
        lo, hi = dissipation.bounds(e0, th)
        ax1.plot(e0, lo, "--", color=c)
        ax1.plot(e0, hi, "-", color=c, label=fr"$\theta_0$ = {th:g}°")
    ax1.set_xscale("log")
    ax1.set_xlabel(r"impact energy $e_0$ [J]")
    ax1.set_ylabel(r"$\alpha_{inf}$ (dashed), $\alpha_{sup}$ (full) [1]")
    ax1.set_title("(a) against the impact energy")
    ax1.legend(fontsize=8)
    for c, ee in zip(colors, e0_lines):
        lo, hi = dissipation.bounds(ee, theta0)
        ax2.plot(theta0, lo, "--", color=c)
        ax2.plot(theta0, hi, "-", color=c, label=fr"$e_0$ = {ee:g} J")
    ax2.set_xlabel(r"impact angle from the vertical $\theta_0$ [degree]")
    ax2.set_title("(b) against the impact angle")
    ax2.legend(fontsize=8)
    for ax in (ax1, ax2):
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
    fig.suptitle(fr"Dissipation Model 2: $\alpha_0^{{inf}}$ = {dissipation.alpha0_inf:g}, "
                 fr"$\alpha_0^{{sup}}$ = {dissipation.alpha0_sup:g}, $e_{{inf}}$ = {dissipation.e_inf:g} J, "
                 fr"$e_{{sup}}$ = {dissipation.e_sup:g} J")
    return fig


def fig_4_5(sequences: Sequence[tuple[float, np.ndarray, np.ndarray]], e_min: float) -> Figure:
    """Fig. 4.5: residual energies (left) and extracted energies (right) of single sequences."""
    k = len(sequences)
    fig = Figure(figsize=(10, 2.8 * k), layout="constrained")
    axes = np.atleast_2d(fig.subplots(k, 2, squeeze=False))
    for row, (e_post, res, ext) in zip(axes, sequences):
        steps = np.arange(1, res.size + 1)
        a, b = row
        a.plot(np.r_[0, steps], np.r_[e_post, res], "k.-")
        a.axhline(e_min, color="g")
        a.set_yscale("log")
        a.set_ylabel(r"$e_k^{res}$ [J]")
        a.set_title(fr"$e_0^{{post}}$ = {e_post:g} J: residual energies")
        ej = ext >= e_min
        b.plot(steps[ej], ext[ej], "o", color="tab:blue", label=r"ejected, $e^{ex} \geq e_{min}$")
        b.plot(steps[~ej], ext[~ej], "o", color="tab:red", label=r"lost, $e^{ex} < e_{min}$")
        b.axhline(e_min, color="g", label=r"$e_{min}$")
        b.set_yscale("log")
        b.set_ylabel(r"$e_k^{ex}$ [J]")
        b.set_title(f"extracted: {int(ej.sum())} of {ext.size} leave")
        b.legend(fontsize=7)
        for ax in row:
            ax.set_xlabel("extraction k")
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
            ax.grid(alpha=0.3)
    fig.suptitle(fr"Ejection Model 2, consecutive extractions, $e_{{min}}$ = {e_min:g} J")
    return fig


def fig_4_6(residuals: Mapping[int, np.ndarray], S: float | None = None) -> Figure:
    """Fig. 4.6: histograms of the normalised residuals X_k against Eq. (4.21)."""
    ks = sorted(residuals)
    fig = Figure(figsize=(4 * len(ks), 3.5), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(ks)))
    x = np.linspace(1e-4, 1.0 - 1e-9, 400)
    for ax, k in zip(axes, ks):
        ax.hist(residuals[k], bins=40, range=(0, 1), density=True, color="0.75", edgecolor="0.4",
                label=f"{residuals[k].size} tests")
        ax.plot(x, residual_pdf(x, k), "r-", label="Eq. (4.21)")
        ax.set_xlabel(f"$x_{k}$ [1]")
        ax.set_ylabel(f"$f_{{X_{k}}}$")
        ax.set_title(f"k = {k}")
        ax.set_ylim(0, 4.0 if k > 1 else 1.5)
        ax.legend(fontsize=8)
    fig.suptitle("Normalised residual energies" + (f" (S = {S:g})" if S is not None else ""))
    return fig


def _pmf(samples, nmax):
    counts = np.bincount(np.asarray(samples), minlength=nmax + 1)[: nmax + 1]
    return counts / max(1, np.asarray(samples).size)


def fig_4_7(n_extractions: Mapping[float, np.ndarray], S_values: Sequence[float] = FIG_4_7_S) -> Figure:
    """Fig. 4.7: P(N = n) of the number of extractions, tests (dotted) against Eq. (4.23) (full)."""
    fig = Figure(figsize=(7, 4.5), layout="constrained")
    ax = fig.subplots()
    nmax = max(int(np.max(n_extractions[S])) for S in S_values)
    n = np.arange(1, nmax + 1)
    for i, S in enumerate(S_values):
        c = f"C{i}"
        ax.plot(n, _pmf(n_extractions[S], nmax)[1:], ":o", ms=3, color=c)
        ax.plot(n, n_extractions_pmf(n, S), "-", color=c, label=f"S = {S:g}")
    ax.set_xlabel("number of extractions n")
    ax.set_ylabel("P(N = n)")
    ax.set_title(f"Tests (dotted, {np.asarray(n_extractions[S_values[0]]).size} per S) and Eq. (4.23) (full)")
    ax.legend()
    ax.grid(alpha=0.3)
    return fig


def fig_4_8(n_extractions: Mapping[float, np.ndarray]) -> Figure:
    """Fig. 4.8: the empirical P~(n) of the number of extractions over a range of S."""
    S = np.array(sorted(n_extractions))
    nmax = max(int(np.max(v)) for v in n_extractions.values())
    P = np.array([_pmf(n_extractions[s], nmax) for s in S])
    fig = Figure(figsize=(8, 4.5), layout="constrained")
    ax = fig.subplots()
    edges = np.sqrt(S[1:] * S[:-1])
    xe = np.r_[S[0] ** 2 / edges[0], edges, S[-1] ** 2 / edges[-1]]
    ye = np.arange(-0.5, nmax + 1.0)
    m = ax.pcolormesh(xe, ye, P.T, cmap="viridis", shading="flat")
    ax.plot(S, 1 - np.log(S), "w--", label="mean 1 - ln S (Eq. 4.23)")
    ax.set_xscale("log")
    ax.set_xlabel("S [1]")
    ax.set_ylabel("number of extractions n")
    ax.set_ylim(0.5, min(nmax, 25) + 0.5)
    ax.legend(loc="upper right")
    fig.colorbar(m, ax=ax, label=r"$\tilde{P}(n)$")
    ax.set_title(f"Number of extractions, {np.asarray(n_extractions[S[0]]).size} tests per S")
    return fig


def fig_4_9(n_ejected: Mapping[float, np.ndarray], S_high: Sequence[float] = FIG_4_9_S_HIGH,
            S_low: Sequence[float] = FIG_4_9_S_LOW) -> Figure:
    """Fig. 4.9: empirical P~(n_ej) of the number of ejected grains, (a) S in [0.5, 0.9], (b) S <= 0.4."""
    fig = Figure(figsize=(11, 4.2), layout="constrained")
    axes = fig.subplots(1, 2)
    for ax, group, title in ((axes[0], S_high, "(a)"), (axes[1], S_low, "(b)")):
        nmax = max(int(np.max(n_ejected[S])) for S in group)
        k = np.arange(nmax + 1)
        for i, S in enumerate(group):
            ax.plot(k, _pmf(n_ejected[S], nmax), "-o", ms=4, color=f"C{i}", label=f"S = {S:g}")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlabel(r"number of ejected grains $n_{ej}$ (rebound included)")
        ax.set_ylabel(r"$\tilde{P}(n_{ej})$")
        ax.set_title(f"{title} S in [{min(group):g}, {max(group):g}]")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    return fig


def fig_4_10(n_ejected: Mapping[float, np.ndarray]) -> Figure:
    """Fig. 4.10: mean number of ejected grains against S, tests, thesis Table 4.1 and -ln S."""
    S = np.array(sorted(n_ejected))
    means = np.array([np.mean(n_ejected[s]) for s in S])
    se = np.array([np.std(n_ejected[s], ddof=1) / math.sqrt(np.asarray(n_ejected[s]).size) for s in S])
    fig = Figure(figsize=(7, 4.5), layout="constrained")
    ax = fig.subplots()
    x = np.geomspace(S.min(), 1.0, 300)
    ax.plot(x, mean_n_ejected(x), "k-", label=r"closed form $-\ln S$")
    ax.errorbar(S, means, yerr=2 * se, fmt="o", ms=3, color="C0", label="tests (± 2 s.e.)")
    ts = np.array(list(THESIS_TABLE_4_1))
    ax.plot(ts, [THESIS_TABLE_4_1[s][3] for s in ts], "s", mfc="none", color="C3", label="thesis, Table 4.1")
    ax.set_xscale("log")
    ax.set_xlabel("S [1]")
    ax.set_ylabel(r"mean number of ejected grains $\overline{N_{ej}}$")
    ax.set_title(f"Ejection Model 2, {np.asarray(n_ejected[S[0]]).size} tests per S")
    ax.legend()
    ax.grid(alpha=0.3)
    return fig
