"""Figures 5.1-5.17 of the reference thesis (Algorithm 1, §5.1-5.2): take Datasets, return Figures.

Every function takes the Dataset(s) of :func:`trajdb.simulate.saltation.run_saltation`
(Fig. 5.14: the bed's diameter distribution) and returns a
:class:`matplotlib.figure.Figure` (no pyplot, no global state, no I/O).
:func:`trajdb.reports.chapter5.make_chapter5_salt` runs the Table 5.1 setup
and the sweeps of ``pipelines/sweeps_saltation/`` and writes the figures.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

__all__ = [
    "fig_time_series", "fig_profiles", "fig_speed_ratio", "fig_velocity_components",
    "fig_sweep", "fig_sweep_profiles", "fig_speed_ratio_compare", "fig_diameter_distribution",
    "fig_diameter_profile", "fig_mono_poly_profiles",
]

Runs = Sequence[tuple[str, xr.Dataset]]


def _series_axes(axes, ds: xr.Dataset, label_rows: bool = True) -> None:
    t = ds.time.values
    a0, a1, a2, a3 = axes
    a0.plot(t, ds.n_airborne, color="k", lw=0.8)
    a1.plot(t, ds.kinetic_energy, lw=0.8, label="kinetic")
    a1.plot(t, ds.potential_energy, lw=0.8, label="potential")
    a2.plot(t, ds.n_wind, lw=0.6, label="by wind")
    a2.plot(t, ds.n_ejected, lw=0.6, label="by impacts")
    a3.plot(t, ds.n_in, lw=0.6, label="in")
    a3.plot(t, ds.n_out, lw=0.6, label="out")
    if label_rows:
        a0.set_ylabel("airborne grains")
        a1.set_ylabel("energy [J]")
        a2.set_ylabel("entrained per step")
        a3.set_ylabel("grains per step")
    for a in (a1, a2, a3):
        a.legend(fontsize=7, loc="upper right")
    a3.set_xlabel("t [s]")


def fig_time_series(ds: xr.Dataset) -> Figure:
    """Fig. 5.1: airborne grains, energies, entrainment by wind and impacts, grains in and out."""
    fig = Figure(figsize=(6, 8), layout="constrained")
    axes = fig.subplots(4, 1, sharex=True)
    _series_axes(axes, ds)
    fig.suptitle(f"Algorithm 1: {ds.attrs.get('setup_name', '')}")
    return fig


def _profile(ax, ds, var, label=None, **kw):
    ax.plot(ds[var].values, ds.z.values * 100, marker="o", ms=3, label=label, **kw)
    ax.set_ylabel("z [cm]")


def fig_profiles(ds: xr.Dataset) -> Figure:
    """Fig. 5.2: grain concentration phi(z) and horizontal mass flux q(z)."""
    fig = Figure(figsize=(8, 4), layout="constrained")
    a, b = fig.subplots(1, 2, sharey=True)
    _profile(a, ds, "concentration", color="C0")
    a.set_xscale("log")
    a.set_xlabel("concentration [1]")
    _profile(b, ds, "mass_flux", color="C3")
    b.set_xlabel("q [kg m-2 s-1]")
    b.set_title(f"Q = {ds.attrs['Q']:.3g} kg m-1 s-1, half below {ds.attrs['saltation_height'] * 100:.2g} cm",
                fontsize=9)
    return fig


def _speed_axes(ax, ds, title=None):
    z = ds.z.values * 100
    ax.errorbar(ds.speed_mean, z, xerr=ds.speed_std, fmt="o", color="green", ms=3, label="grain |v|")
    ax.plot(ds.wind_speed, z, color="blue", label="wind U(z)")
    ax.plot(ds.speed_mean / ds.wind_speed, z, "o", color="red", ms=3, label="|v| / U")
    ax.set_xlabel("speed [m s-1] (ratio [1])")
    ax.set_ylabel("z [cm]")
    if title:
        ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)


def fig_speed_ratio(ds: xr.Dataset) -> Figure:
    """Fig. 5.3: mean and std of the grain speed, the wind speed, and their ratio."""
    fig = Figure(figsize=(5, 4), layout="constrained")
    _speed_axes(fig.subplots(), ds)
    return fig


def fig_velocity_components(ds: xr.Dataset) -> Figure:
    """Fig. 5.4: mean and std of vx, vy and vz against height."""
    fig = Figure(figsize=(10, 4), layout="constrained")
    axes = fig.subplots(1, 3, sharey=True)
    for ax, c in zip(axes, ("vx", "vy", "vz")):
        ax.errorbar(ds[f"{c}_mean"], ds.z * 100, xerr=ds[f"{c}_std"], fmt="o", ms=3)
        ax.set_xlabel(f"{c} [m s-1]")
    axes[0].set_ylabel("z [cm]")
    return fig


def fig_sweep(runs: Runs, title: str = "") -> Figure:
    """Figs. 5.6-5.10, 5.12: time series of each case (a, b, c) and the profiles (d, e)."""
    n = len(runs)
    fig = Figure(figsize=(3.2 * n + 6, 8), layout="constrained")
    sub = fig.subfigures(1, 2, width_ratios=[3.2 * n, 6])
    axes = sub[0].subplots(4, n, sharex=True, squeeze=False)
    for j, (label, ds) in enumerate(runs):
        _series_axes(axes[:, j], ds, label_rows=j == 0)
        axes[0, j].set_title(f"({chr(97 + j)}) {label}", fontsize=9)
    a, b = sub[1].subplots(2, 1, sharey=True)
    _profile_pair(a, b, runs)
    fig.suptitle(title)
    return fig


def _profile_pair(a, b, runs: Runs) -> None:
    """Concentration (log axis) and mass-flux profiles of several runs on two axes."""
    for label, ds in runs:
        _profile(a, ds, "concentration", label)
        _profile(b, ds, "mass_flux", label)
    a.set_xscale("log")
    a.set_xlabel("concentration [1]")
    b.set_xlabel("q [kg m-2 s-1]")
    a.legend(fontsize=7)


def fig_sweep_profiles(runs: Runs, title: str = "") -> Figure:
    """Fig. 5.5: concentration and mass flux of several cases."""
    fig = Figure(figsize=(9, 4), layout="constrained")
    a, b = fig.subplots(1, 2, sharey=True)
    _profile_pair(a, b, runs)
    fig.suptitle(title)
    return fig


def fig_speed_ratio_compare(runs: Runs, title: str = "") -> Figure:
    """Figs. 5.11, 5.13, 5.17: Fig. 5.3 for each case side by side."""
    fig = Figure(figsize=(4 * len(runs), 4), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(runs), sharey=True))
    for j, (ax, (label, ds)) in enumerate(zip(axes, runs)):
        _speed_axes(ax, ds, f"({chr(97 + j)}) {label}")
    fig.suptitle(title)
    return fig


def fig_diameter_distribution(bed) -> Figure:
    """Fig. 5.14: the bed's diameter distribution.

    Parameters
    ----------
    bed : diameter distribution
        With ``bounds()`` -> (lo, hi) [m] and ``pdf(d)`` [m-1], as in
        :mod:`trajdb.beds`; a run's own is rebuilt from its setup by
        :func:`trajdb.reports.chapter5.run_bed`.  ``lo == hi`` is drawn as a
        Dirac delta.
    """
    fig = Figure(figsize=(5, 3.5), layout="constrained")
    ax = fig.subplots()
    lo, hi = bed.bounds()
    if hi > lo:
        d = np.linspace(0.8 * lo, 1.1 * hi, 400)
        ax.plot(d * 1e3, bed.pdf(d) * 1e-3)
        ax.set_ylabel("probability density [mm-1]")
    else:
        ax.axvline(lo * 1e3)
        ax.set_ylabel("Dirac delta")
    ax.set_xlabel("d [mm]")
    return fig


def fig_diameter_profile(ds: xr.Dataset) -> Figure:
    """Fig. 5.15: mean and std of the airborne grains' diameter against height."""
    fig = Figure(figsize=(5, 4), layout="constrained")
    ax = fig.subplots()
    ax.errorbar(ds.d_mean * 1e3, ds.z * 100, xerr=ds.d_std * 1e3, fmt="o", ms=3)
    ax.set_xlabel("d [mm]")
    ax.set_ylabel("z [cm]")
    return fig


def fig_mono_poly_profiles(mono: xr.Dataset, poly: xr.Dataset) -> Figure:
    """Fig. 5.16: concentration (top) and mass flux (bottom), mono (left) and poly (right, per diameter interval)."""
    fig = Figure(figsize=(9, 7), layout="constrained")
    axes = fig.subplots(2, 2, sharey=True)
    _profile(axes[0, 0], mono, "concentration", "total", color="k")
    _profile(axes[1, 0], mono, "mass_flux", color="C3")
    z = poly.z.values * 100
    for b in range(poly.sizes["d_bin"]):
        axes[0, 1].plot(poly.concentration_by_d.isel(d_bin=b).values, z, lw=0.8,
                        label=f"{poly.d_bin.values[b] * 1e3:.2f} mm")
    _profile(axes[0, 1], poly, "concentration", "total", color="k")
    _profile(axes[1, 1], poly, "mass_flux", color="C3")
    for a in axes[0]:
        a.set_xscale("log")
        a.set_xlabel("concentration [1]")
    for a in axes[1]:
        a.set_xlabel("q [kg m-2 s-1]")
    axes[0, 0].set_title("(a) monodisperse", fontsize=9)
    axes[0, 1].set_title("(b) polydisperse", fontsize=9)
    axes[0, 1].legend(fontsize=6)
    return fig
