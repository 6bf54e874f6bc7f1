"""Smoke tests of the Algorithm 1 figures (trajdb.plots.chapter5_salt)."""

from __future__ import annotations

from pathlib import Path

import pytest
from matplotlib.figure import Figure

from trajdb.plots import chapter5_salt as c5
from trajdb.simulate.saltation import run_saltation

ROOT = Path(__file__).resolve().parents[1]
QUICK = {"time.t_final": 0.25, "sampling.t_start": 0.1, "sampling.n_samples": 10, "initial.n0": 20,
         "initial.z_max": 0.05}
POLY = {"impact.diameters.model": "truncated_normal", "impact.diameters.mean": 5e-4, "impact.diameters.std": 2e-4,
        "impact.diameters.low": 2e-4, "impact.diameters.high": 1e-3}


@pytest.fixture(scope="module")
def runs():
    mono = run_saltation(ROOT / "pipelines" / "table51.toml", seed=0, progress=False, overrides=QUICK)
    poly = run_saltation(ROOT / "pipelines" / "table51.toml", seed=0, progress=False, overrides={**QUICK, **POLY})
    return mono, poly


def test_single_run_figures(runs):
    mono, poly = runs
    for fn in (c5.fig_time_series, c5.fig_profiles, c5.fig_speed_ratio, c5.fig_velocity_components,
               c5.fig_diameter_distribution, c5.fig_diameter_profile):
        fig = fn(poly)
        assert isinstance(fig, Figure) and fig.axes
    assert isinstance(c5.fig_diameter_distribution(mono), Figure)


def test_comparison_figures(runs):
    mono, poly = runs
    pair = [("mono", mono), ("poly", poly)]
    for fn in (c5.fig_sweep, c5.fig_sweep_profiles, c5.fig_speed_ratio_compare):
        assert isinstance(fn(pair, "test"), Figure)
    fig = c5.fig_mono_poly_profiles(mono, poly)
    assert len(fig.axes) == 4


@pytest.mark.slow
def test_make_chapter5_salt_quick(tmp_path):
    paths = c5.make_chapter5_salt(tmp_path, quick=True)
    names = {p.stem for p in paths}
    assert {f"fig5_{i:02d}" for i in range(1, 18)} <= names
    assert all(p.stat().st_size > 0 for p in paths)
