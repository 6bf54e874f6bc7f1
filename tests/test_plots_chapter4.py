"""Chapter 4 figures and Table 4.1: they regenerate, are reproducible and agree with the theory."""

import csv
import math
import subprocess
import sys

import numpy as np
import pytest

from trajdb.impact import mean_n_ejected
from trajdb.plots import chapter4 as c4
from trajdb.reports import chapter4 as r4

EXPECTED = ["fig4_2.png", "fig4_5.png", "fig4_6.png", "fig4_7.png", "fig4_8.png", "fig4_9.png",
            "fig4_10.png", "table4_1.md", "table4_1.csv"]


def test_make_chapter4_writes_everything(tmp_path):
    from matplotlib import image
    from PIL import Image

    paths = r4.make_chapter4(tmp_path / "chapter4", rng=np.random.default_rng(1), n=1000)
    assert [p.name for p in paths] == EXPECTED
    for p in paths:
        assert p.is_file() and p.stat().st_size > 0
    for p in paths[:7]:
        img = image.imread(p)
        assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 300
        info = Image.open(p).info
        assert "trajdb" in info["Software"] and "caller's generator" in info["Comment"]
        assert info["Title"].startswith(f"Reference thesis Fig. 4.{p.stem.split('_')[1]}: ")
    md = (tmp_path / "chapter4" / "table4_1.md").read_text()
    assert "| 0.001 | 1000 |" in md and "trajdb_version" in md
    rows = list(csv.DictReader(line for line in open(tmp_path / "chapter4" / "table4_1.csv")
                               if not line.startswith("#")))
    assert [float(r["S"]) for r in rows] == list(c4.THESIS_TABLE_4_1)
    assert not list(tmp_path.glob("chapter4/.*tmp*"))  # atomic writes leave nothing behind


def test_compute_chapter4_reproducible_and_table_matches_theory():
    a = r4.compute_chapter4(np.random.default_rng(2), n=3000, S_grid=[0.05])
    b = r4.compute_chapter4(np.random.default_rng(2), n=3000, S_grid=[0.05])
    for S in a.n_ejected:
        np.testing.assert_array_equal(a.n_ejected[S], b.n_ejected[S])
    rows = r4.table_4_1(a.n_ejected)
    for r in rows:
        assert r["numerical_max"] <= r["theoretical_max"] == math.floor(1 / r["S"])
        assert abs(r["mean"] - r["closed_form_mean"]) < 4 * r["mean_se"] + 1e-12
        assert r["closed_form_mean"] == pytest.approx(float(mean_n_ejected(r["S"])))
    assert set(a.residuals) == {1, 2, 3} and a.residuals[3].size == 3000
    assert [s[0] for s in a.sequences] == list(c4.FIG_4_5_E_POST)


@pytest.fixture(scope="module")
def data():
    return r4.compute_chapter4(np.random.default_rng(3), n=300, S_grid=[0.3])


def xy(line):
    return np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float)


def pmf(samples, nmax):
    """P(N = n), n = 0 ... nmax, of integer samples (computed here, not by chapter4)."""
    samples = np.asarray(samples)
    return np.bincount(samples, minlength=nmax + 1)[: nmax + 1] / samples.size


def test_fig_4_2_draws_both_bounds_of_the_dissipation_model():
    fig = c4.fig_4_2()
    ax1, ax2 = fig.axes
    e0 = np.geomspace(1e-10, 1e-6, 300)
    assert len(ax1.lines) == 8 and len(ax2.lines) == 6  # (inf, sup) per theta0 and per e0
    for i, th in enumerate((15.0, 30.0, 60.0, 90.0)):
        lo, hi = c4.FIG_4_2_DISSIPATION.bounds(e0, th)
        for line, want, style in ((ax1.lines[2 * i], lo, "--"), (ax1.lines[2 * i + 1], hi, "-")):
            x, y = xy(line)
            np.testing.assert_allclose(x, e0)
            np.testing.assert_allclose(y, want)
            assert line.get_linestyle() == style
    theta0 = np.linspace(0.0, 90.0, 181)
    lo, hi = c4.FIG_4_2_DISSIPATION.bounds(5e-8, theta0)
    np.testing.assert_allclose(xy(ax2.lines[4])[1], lo)
    np.testing.assert_allclose(xy(ax2.lines[5])[1], hi)
    assert ax1.get_xscale() == "log" and ax1.get_ylim() == (0.0, 1.0)
    assert ax1.get_xlabel() == r"impact energy $e_0$ [J]" and ax1.get_ylabel().endswith("[1]")
    assert ax2.get_xlabel() == r"impact angle from the vertical $\theta_0$ [degree]"


def test_fig_4_5_shows_each_sequence(data):
    fig = c4.fig_4_5(data.sequences, data.e_min_fig45)
    assert len(fig.axes) == 2 * len(data.sequences)
    for k, (e_post, res, ext) in enumerate(data.sequences):
        a, b = fig.axes[2 * k], fig.axes[2 * k + 1]
        x, y = xy(a.lines[0])
        np.testing.assert_array_equal(x, np.arange(res.size + 1))
        np.testing.assert_array_equal(y, np.r_[e_post, res])
        ejected = ext >= data.e_min_fig45
        np.testing.assert_array_equal(xy(b.lines[0])[1], ext[ejected])
        np.testing.assert_array_equal(xy(b.lines[1])[1], ext[~ejected])
        assert b.get_title() == f"extracted: {int(ejected.sum())} of {ext.size} leave"
        assert a.get_ylabel() == r"$e_k^{res}$ [J]" and b.get_ylabel() == r"$e_k^{ex}$ [J]"
        assert a.get_yscale() == b.get_yscale() == "log"


def test_fig_4_6_histograms_are_the_residual_samples(data):
    from trajdb.impact.ejection import residual_pdf

    fig = c4.fig_4_6(data.residuals, data.S_fig46)
    assert len(fig.axes) == 3
    for ax, k in zip(fig.axes, (1, 2, 3)):
        heights = np.array([p.get_height() for p in ax.patches])
        want, _ = np.histogram(data.residuals[k], bins=40, range=(0, 1), density=True)
        np.testing.assert_allclose(heights, want)
        x, y = xy(ax.lines[0])
        np.testing.assert_allclose(y, residual_pdf(x, k))
        assert ax.get_xlabel() == f"$x_{k}$ [1]" and ax.get_title() == f"k = {k}"
    assert fig.get_suptitle() == f"Normalised residual energies (S = {data.S_fig46:g})"


def test_fig_4_7_tests_against_eq_4_23(data):
    from trajdb.impact.ejection import n_extractions_pmf

    fig = c4.fig_4_7(data.n_extractions)
    (ax,) = fig.axes
    assert len(ax.lines) == 2 * len(c4.FIG_4_7_S)
    nmax = max(int(np.max(data.n_extractions[S])) for S in c4.FIG_4_7_S)
    n = np.arange(1, nmax + 1)
    for i, S in enumerate(c4.FIG_4_7_S):
        tests, theory = ax.lines[2 * i], ax.lines[2 * i + 1]
        np.testing.assert_array_equal(xy(tests)[0], n)
        np.testing.assert_allclose(xy(tests)[1], pmf(data.n_extractions[S], nmax)[1:])
        np.testing.assert_allclose(xy(theory)[1], n_extractions_pmf(n, S))
        assert theory.get_label() == f"S = {S:g}"
    assert ax.get_ylabel() == "P(N = n)"


def test_fig_4_8_map_is_the_empirical_pmf(data):
    fig = c4.fig_4_8(data.n_extractions)
    ax = fig.axes[0]
    S = np.array(sorted(data.n_extractions))
    nmax = max(int(np.max(v)) for v in data.n_extractions.values())
    (mesh,) = ax.collections
    want = np.array([pmf(data.n_extractions[s], nmax) for s in S]).T
    np.testing.assert_allclose(np.asarray(mesh.get_array()).reshape(want.shape), want)
    np.testing.assert_allclose(xy(ax.lines[0])[1], 1 - np.log(S))
    assert ax.get_xscale() == "log" and ax.get_xlabel() == "S [1]"
    assert len(fig.axes) == 2  # the map and its colour bar


def test_fig_4_9_pmf_of_ejected_grains(data):
    fig = c4.fig_4_9(data.n_ejected)
    assert len(fig.axes) == 2
    for ax, group in zip(fig.axes, (c4.FIG_4_9_S_HIGH, c4.FIG_4_9_S_LOW)):
        assert [line.get_label() for line in ax.lines] == [f"S = {S:g}" for S in group]
        nmax = max(int(np.max(data.n_ejected[S])) for S in group)
        for line, S in zip(ax.lines, group):
            np.testing.assert_array_equal(xy(line)[0], np.arange(nmax + 1))
            np.testing.assert_allclose(xy(line)[1], pmf(data.n_ejected[S], nmax))
            assert xy(line)[1].sum() == pytest.approx(1.0)
        assert ax.get_ylabel() == r"$\tilde{P}(n_{ej})$"


def test_fig_4_10_means_with_error_bars(data):
    from matplotlib.container import ErrorbarContainer

    fig = c4.fig_4_10(data.n_ejected)
    (ax,) = fig.axes
    S = np.array(sorted(data.n_ejected))
    (bars,) = [c for c in ax.containers if isinstance(c, ErrorbarContainer)]
    x, y = xy(bars.lines[0])
    np.testing.assert_allclose(x, S)
    np.testing.assert_allclose(y, [np.mean(data.n_ejected[s]) for s in S])
    assert bars.has_yerr and not bars.has_xerr
    se = np.array([np.std(data.n_ejected[s], ddof=1) / math.sqrt(len(data.n_ejected[s])) for s in S])
    segments = bars.lines[2][0].get_segments()
    np.testing.assert_allclose([seg[1][1] - seg[0][1] for seg in segments], 4 * se)  # +- 2 s.e.
    closed = next(line for line in ax.lines if line.get_label() == r"closed form $-\ln S$")
    np.testing.assert_allclose(xy(closed)[1], -np.log(xy(closed)[0]))
    thesis = next(line for line in ax.lines if line.get_label() == "thesis, Table 4.1")
    np.testing.assert_allclose(xy(thesis)[1], [v[3] for v in c4.THESIS_TABLE_4_1.values()])
    assert ax.get_xscale() == "log" and ax.get_xlabel() == "S [1]"


def test_library_does_not_import_matplotlib():
    code = ("import sys, trajdb.impact, trajdb.entrainment; "
            "assert not any(m.startswith('matplotlib') for m in sys.modules), 'matplotlib imported'; "
            "import trajdb.plots.chapter4; assert 'matplotlib.pyplot' not in sys.modules, 'pyplot imported'")
    subprocess.run([sys.executable, "-c", code], check=True)
