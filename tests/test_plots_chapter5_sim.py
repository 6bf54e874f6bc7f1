"""Figures 5.18-5.22 and Table 5.4: the figures draw from Datasets and the chapter regenerates."""

import csv
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from matplotlib.figure import Figure

from trajdb.plots import chapter5_sim as c5
from trajdb.reports import chapter5 as r5

ROOT = Path(__file__).resolve().parents[1]

EXPECTED = ["fig5_18.png", "fig5_19.png", "fig5_20.png", "fig5_21.png", "fig5_22.png", "table5_4.md",
            "table5_4.csv"]


def _genealogy(seeds=3, G=4):
    rng = np.random.default_rng(0)
    N = np.stack([np.array([1, 3, 4, 2, 0], float)[: G + 1] + s for s in range(seeds)])
    n = int(N.sum())
    ds = xr.Dataset({
        "N": (("seed", "generation"), N),
        "energy": (("seed", "generation"), N * 1e-8),
        "childless_energy": (("seed", "generation"), N * 4e-9),
        "grain_e1": ("grain", 10 ** rng.uniform(-8.3, -7, n)),
        "grain_generation": ("grain", np.concatenate([np.repeat(np.arange(G + 1), N[s].astype(int))
                                                      for s in range(seeds)])),
        "grain_father": ("grain", (rng.random(n) < 0.5).astype(np.int8)),
        "grain_seed": ("grain", np.concatenate([np.full(int(N[s].sum()), s) for s in range(seeds)])),
    }, coords={"generation": np.arange(G + 1), "seed": np.arange(seeds)})
    return ds


def _des(level, steady=1):
    t = np.linspace(0, 3, 301)
    ds = xr.Dataset({"N": ("time", level * (1 - np.exp(-t * 5)) + 1)}, coords={"time": t})
    ds.attrs.update(mean_N=float(level), N_in=1.8, f_in=780.0, f_out=1400.0, balance=1404.0, imbalance=0.003,
                    steady_state=steady, t_transient=1.5)
    return ds


def test_genealogy_figure_from_datasets():
    fig = c5.fig_genealogy([("a", _genealogy()), ("b", _genealogy(seeds=1))], title="test")
    assert isinstance(fig, Figure)
    main = [ax for ax in fig.axes if ax.get_ylabel() != "energy share of childless grains"]
    assert len(fig.axes) >= 6 and len(main) >= 6
    assert fig.axes[0].get_yscale() == "log" and fig.axes[0].get_title() == "a"


def test_fig_5_22_and_table_5_4_from_datasets():
    panels = {"b": ("(b) alpha", [("x", _des(150)), ("y", _des(5000, steady=0))]),
              "c": ("(c) e_min", [("z", _des(90))])}
    fig = c5.fig_5_22(panels)
    assert isinstance(fig, Figure)
    visible = [ax for ax in fig.axes if ax.get_visible()]
    assert len(visible) == 2 and "no steady state" in visible[0].get_legend().get_texts()[1].get_text()
    rows = r5.table_5_4([("b", "x", _des(150), (1.838, 775.2, 1424.9, 1424.2, "yes")),
                         ("b", "y", _des(5000, 0), None)])
    assert rows[0]["N_in"] == pytest.approx(1.8) and rows[0]["f_out_thesis"] == pytest.approx(1424.2)
    assert rows[0]["steady"] == "yes (1/1)" and rows[1]["steady"] == "no (0/1)"
    md = r5.table_5_4_markdown(rows)
    assert md.count("\n") == 4 and "| (b) | x | 1.8 | 1.838 |" in md


@pytest.mark.slow  # runs the Chapter 5 simulations; quick: the figure-from-dataset tests here
def test_make_chapter5_sim_writes_everything(tmp_path, sim_database):
    from matplotlib import image
    from PIL import Image

    paths = r5.make_chapter5_sim(tmp_path / "chapter5", database=sim_database, quick=True, genealogy_seeds=6)
    assert [p.name for p in paths] == EXPECTED
    for p in paths[:5]:
        img = image.imread(p)
        assert img.ndim == 3 and img.shape[0] > 300 and img.shape[1] > 500
        info = Image.open(p).info
        assert "trajdb" in info["Software"] and "surrogate.nc" in info["Comment"]
        assert info["Title"].startswith("Fig. 5.")
    rows = list(csv.DictReader(line for line in open(tmp_path / "chapter5" / "table5_4.csv")
                               if not line.startswith("#")))
    assert [r["test"] for r in rows] == ["(b)"] * 4 + ["(c)"] * 4 + ["(d)"] * 4 + ["(f)"] * 3
    standard = rows[1]
    assert standard["case"] == "alpha in [0.2, 0.6]" and float(standard["f_out_thesis"]) == pytest.approx(1424.247)
    assert 1.5 < float(standard["N_in"]) < 2.1 and 1100 < float(standard["f_out"]) < 1700
    assert rows[3]["steady"].startswith("no") and rows[3]["steady_thesis"] == "no"  # alpha in [0.5, 0.9]
    md = (tmp_path / "chapter5" / "table5_4.md").read_text()
    assert "trajdb_version" in md and "1424.86" in md
    assert not list(tmp_path.glob("chapter5/.*tmp*"))
