"""Chapter 4 figures and Table 4.1: they regenerate, are reproducible and agree with the theory."""

import csv
import math
import subprocess
import sys

import numpy as np
import pytest

from trajdb.impact import mean_n_ejected
from trajdb.plots import chapter4 as c4

EXPECTED = ["fig4_2.png", "fig4_5.png", "fig4_6.png", "fig4_7.png", "fig4_8.png", "fig4_9.png",
            "fig4_10.png", "table4_1.md", "table4_1.csv"]


def test_make_chapter4_writes_everything(tmp_path):
    from matplotlib import image
    from PIL import Image

    paths = c4.make_chapter4(tmp_path / "chapter4", rng=np.random.default_rng(1), n=1000)
    assert [p.name for p in paths] == EXPECTED
    for p in paths:
        assert p.is_file() and p.stat().st_size > 0
    for p in paths[:7]:
        img = image.imread(p)
        assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 300
        info = Image.open(p).info
        assert "trajdb" in info["Software"] and "caller's generator" in info["Comment"]
    md = (tmp_path / "chapter4" / "table4_1.md").read_text()
    assert "| 0.001 | 1000 |" in md and "trajdb_version" in md
    rows = list(csv.DictReader(line for line in open(tmp_path / "chapter4" / "table4_1.csv")
                               if not line.startswith("#")))
    assert [float(r["S"]) for r in rows] == list(c4.THESIS_TABLE_4_1)
    assert not list(tmp_path.glob("chapter4/.*tmp*"))  # atomic writes leave nothing behind


def test_compute_chapter4_reproducible_and_table_matches_theory():
    a = c4.compute_chapter4(np.random.default_rng(2), n=3000, S_grid=[0.05])
    b = c4.compute_chapter4(np.random.default_rng(2), n=3000, S_grid=[0.05])
    for S in a.n_ejected:
        np.testing.assert_array_equal(a.n_ejected[S], b.n_ejected[S])
    rows = c4.table_4_1(a.n_ejected)
    for r in rows:
        assert r["numerical_max"] <= r["theoretical_max"] == math.floor(1 / r["S"])
        assert abs(r["mean"] - r["closed_form_mean"]) < 4 * r["mean_se"] + 1e-12
        assert r["closed_form_mean"] == pytest.approx(float(mean_n_ejected(r["S"])))
    assert set(a.residuals) == {1, 2, 3} and a.residuals[3].size == 3000
    assert [s[0] for s in a.sequences] == list(c4.FIG_4_5_E_POST)


def test_figures_are_figures_without_pyplot():
    from matplotlib.figure import Figure

    data = c4.compute_chapter4(np.random.default_rng(3), n=300, S_grid=[0.3])
    figs = [c4.fig_4_2(), c4.fig_4_5(data.sequences, data.e_min_fig45), c4.fig_4_6(data.residuals),
            c4.fig_4_7(data.n_extractions), c4.fig_4_8(data.n_extractions), c4.fig_4_9(data.n_ejected),
            c4.fig_4_10(data.n_ejected)]
    assert all(isinstance(f, Figure) for f in figs)


def test_library_does_not_import_matplotlib():
    code = ("import sys, trajdb.impact, trajdb.entrainment; "
            "assert not any(m.startswith('matplotlib') for m in sys.modules), 'matplotlib imported'; "
            "import trajdb.plots.chapter4; assert 'matplotlib.pyplot' not in sys.modules, 'pyplot imported'")
    subprocess.run([sys.executable, "-c", code], check=True)
