"""The Algorithm 1 figures (trajdb.plots.chapter5_salt) show the run's data, with labelled axes."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
from matplotlib.container import ErrorbarContainer

from trajdb.plots import chapter5_salt as c5
from trajdb.reports import chapter5 as r5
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


def xy(line):
    return np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float)


def errorbars(ax) -> list[ErrorbarContainer]:
    return [c for c in ax.containers if isinstance(c, ErrorbarContainer)]


def assert_profile(line, ds, var):
    """``line`` is the profile ``ds[var]`` against z [cm]."""
    x, y = xy(line)
    np.testing.assert_array_equal(x, ds[var].values)
    np.testing.assert_allclose(y, ds.z.values * 100)


def assert_errorbar_profile(bars, mean, std, z_cm):
    """Points at (mean, z) with horizontal bars from mean - std to mean + std."""
    x, y = xy(bars.lines[0])
    np.testing.assert_allclose(x, mean)
    np.testing.assert_allclose(y, z_cm)
    assert bars.has_xerr and not bars.has_yerr
    seg = np.array(bars.lines[2][0].get_segments())  # (point, end, xy)
    np.testing.assert_allclose(seg[:, 0, 0], mean - std)
    np.testing.assert_allclose(seg[:, 1, 0], mean + std)
    np.testing.assert_allclose(seg[:, 0, 1], z_cm)


def test_time_series(runs):
    _, ds = runs
    fig = c5.fig_time_series(ds)
    a0, a1, a2, a3 = fig.axes
    t = ds.time.values
    for ax, variables in ((a0, ["n_airborne"]), (a1, ["kinetic_energy", "potential_energy"]),
                          (a2, ["n_wind", "n_ejected"]), (a3, ["n_in", "n_out"])):
        assert len(ax.lines) == len(variables)
        for line, var in zip(ax.lines, variables):
            np.testing.assert_array_equal(xy(line)[0], t)
            np.testing.assert_array_equal(xy(line)[1], ds[var].values)
    assert [ax.get_ylabel() for ax in fig.axes] == ["airborne grains", "energy [J]", "entrained per step",
                                                    "grains per step"]
    assert a3.get_xlabel() == "t [s]"
    assert [t.get_text() for t in a1.get_legend().get_texts()] == ["kinetic", "potential"]
    assert fig.get_suptitle() == f"Algorithm 1: {ds.attrs['setup_name']}"


def test_profiles(runs):
    _, ds = runs
    fig = c5.fig_profiles(ds)
    a, b = fig.axes
    assert len(a.lines) == len(b.lines) == 1
    assert_profile(a.lines[0], ds, "concentration")
    assert_profile(b.lines[0], ds, "mass_flux")
    assert a.get_xscale() == "log" and b.get_xscale() == "linear"
    assert (a.get_xlabel(), a.get_ylabel()) == ("concentration [1]", "z [cm]")
    assert (b.get_xlabel(), b.get_ylabel()) == ("q [kg m-2 s-1]", "z [cm]")
    assert f"Q = {ds.attrs['Q']:.3g} kg m-1 s-1" in b.get_title()


def test_speed_ratio(runs):
    _, ds = runs
    fig = c5.fig_speed_ratio(ds)
    (ax,) = fig.axes
    z = ds.z.values * 100
    (bars,) = errorbars(ax)
    assert_errorbar_profile(bars, ds.speed_mean.values, ds.speed_std.values, z)
    wind = next(line for line in ax.lines if line.get_label() == "wind U(z)")
    ratio = next(line for line in ax.lines if line.get_label() == "|v| / U")
    np.testing.assert_allclose(xy(wind)[0], ds.wind_speed.values)
    np.testing.assert_allclose(xy(ratio)[0], ds.speed_mean.values / ds.wind_speed.values)
    np.testing.assert_allclose(xy(ratio)[1], z)
    assert ax.get_xlabel() == "speed [m s-1] (ratio [1])" and ax.get_ylabel() == "z [cm]"


def test_velocity_components(runs):
    _, ds = runs
    fig = c5.fig_velocity_components(ds)
    assert len(fig.axes) == 3
    for ax, c in zip(fig.axes, ("vx", "vy", "vz")):
        (bars,) = errorbars(ax)
        assert_errorbar_profile(bars, ds[f"{c}_mean"].values, ds[f"{c}_std"].values, ds.z.values * 100)
        assert ax.get_xlabel() == f"{c} [m s-1]"
    assert fig.axes[0].get_ylabel() == "z [cm]"


def test_diameter_distribution(runs):
    mono, poly = runs
    fig = c5.fig_diameter_distribution(r5.run_bed(poly))
    (ax,) = fig.axes
    (line,) = ax.lines
    d_mm, density = xy(line)
    # a density in mm-1 over the whole truncated normal [0.2, 1] mm: it integrates to 1
    assert d_mm.min() < 0.2 and d_mm.max() > 1.0
    assert np.trapezoid(density, d_mm) == pytest.approx(1.0, rel=0.01)
    assert d_mm[np.argmax(density)] == pytest.approx(0.5, abs=0.01)
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("d [mm]", "probability density [mm-1]")

    fig = c5.fig_diameter_distribution(r5.run_bed(mono))
    (ax,) = fig.axes
    bed = tomllib.loads(mono.attrs["setup_toml"])["impact"]["diameters"]  # the run's own setup
    assert bed["model"] == "dirac"
    d = float(bed["d"])
    np.testing.assert_allclose(xy(ax.lines[0])[0], [d * 1e3, d * 1e3])
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("d [mm]", "Dirac delta")


def test_diameter_profile(runs):
    _, ds = runs
    fig = c5.fig_diameter_profile(ds)
    (ax,) = fig.axes
    (bars,) = errorbars(ax)
    assert_errorbar_profile(bars, ds.d_mean.values * 1e3, ds.d_std.values * 1e3, ds.z.values * 100)
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("d [mm]", "z [cm]")


def test_sweep_figures(runs):
    mono, poly = runs
    pair = [("mono", mono), ("poly", poly)]

    fig = c5.fig_sweep(pair, "test")
    series, profiles = fig.subfigs
    assert len(series.axes) == 4 * 2 and len(profiles.axes) == 2
    assert [ax.get_title() for ax in series.axes[:2]] == ["(a) mono", "(b) poly"]
    for j, (_, ds) in enumerate(pair):  # first row, column j: airborne grains of run j
        np.testing.assert_array_equal(xy(series.axes[j].lines[0])[1], ds.n_airborne.values)
    conc, flux = profiles.axes
    assert [line.get_label() for line in conc.lines] == ["mono", "poly"]
    for line, (_, ds) in zip(conc.lines, pair):
        assert_profile(line, ds, "concentration")
    for line, (_, ds) in zip(flux.lines, pair):
        assert_profile(line, ds, "mass_flux")
    assert fig.get_suptitle() == "test"

    fig = c5.fig_sweep_profiles(pair, "test")
    conc, flux = fig.axes
    assert [line.get_label() for line in flux.lines] == ["mono", "poly"]
    for line, (_, ds) in zip(flux.lines, pair):
        assert_profile(line, ds, "mass_flux")
    assert conc.get_xlabel() == "concentration [1]" and flux.get_xlabel() == "q [kg m-2 s-1]"
    assert conc.get_ylabel() == "z [cm]"

    fig = c5.fig_speed_ratio_compare(pair, "test")
    assert len(fig.axes) == 2
    for j, (ax, (label, ds)) in enumerate(zip(fig.axes, pair)):
        assert ax.get_title() == f"({'ab'[j]}) {label}"
        (bars,) = errorbars(ax)
        np.testing.assert_allclose(xy(bars.lines[0])[0], ds.speed_mean.values)


def test_mono_poly_profiles(runs):
    mono, poly = runs
    fig = c5.fig_mono_poly_profiles(mono, poly)
    assert len(fig.axes) == 4
    (c_mono, c_poly), (q_mono, q_poly) = np.array(fig.axes).reshape(2, 2)
    assert_profile(c_mono.lines[0], mono, "concentration")
    assert_profile(q_mono.lines[0], mono, "mass_flux")
    assert_profile(q_poly.lines[0], poly, "mass_flux")
    n_bins = poly.sizes["d_bin"]
    assert len(c_poly.lines) == n_bins + 1  # one per diameter interval, and the total
    for b, line in enumerate(c_poly.lines[:n_bins]):
        np.testing.assert_array_equal(xy(line)[0], poly.concentration_by_d.isel(d_bin=b).values)
        assert line.get_label() == f"{poly.d_bin.values[b] * 1e3:.2f} mm"
    assert_profile(c_poly.lines[-1], poly, "concentration")
    assert {ax.get_xlabel() for ax in (c_mono, c_poly)} == {"concentration [1]"}
    assert {ax.get_xlabel() for ax in (q_mono, q_poly)} == {"q [kg m-2 s-1]"}
    assert (c_mono.get_title(), c_poly.get_title()) == ("(a) monodisperse", "(b) polydisperse")


@pytest.mark.slow
def test_make_chapter5_salt_quick(tmp_path):
    from PIL import Image

    paths = r5.make_chapter5_salt(tmp_path, quick=True)
    names = {p.stem for p in paths}
    assert {f"fig5_{i:02d}" for i in range(1, 18)} <= names
    assert all(p.stat().st_size > 0 for p in paths)
    for p in paths:
        info = Image.open(p).info
        assert info["Title"].startswith(f"Reference thesis Fig. 5.{int(p.stem[5:])} (Algorithm 1): ")
        prov = json.loads(info["Comment"])
        assert prov["seed"] == "0" and prov["quick"] == "1" and prov["setup"]
    assert not list(tmp_path.glob(".*tmp*"))
