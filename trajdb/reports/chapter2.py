"""Figures 2.4-2.22 of the reference thesis from a trajectory database, written into a folder.

:func:`make_chapter2` opens a database, reads how it was built from its
attributes, integrates the trajectories of Figs. 2.5-2.7
(:func:`trajectory_gallery`), draws every figure with :mod:`trajdb.plots.chapter2`
and writes them (:func:`trajdb.reports.writer.save_figure`).  A figure the
database cannot support (:class:`~trajdb.plots.style.InsufficientData`) is
logged and skipped.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

from trajdb.database import open_database
from trajdb.integrators.newmark import THESIS_RULE, TimeStepRule
from trajdb.io import provenance_attrs
from trajdb.physics import Physics
from trajdb.plots import chapter2 as figures
from trajdb.plots.fields import default_gain_range, fig_vector_field
from trajdb.plots.maps import fig_contours, fig_energy_gain, fig_inputs, fig_outputs
from trajdb.plots.style import THESIS_Z0, InsufficientData, default_levels, landed, nearest_value
from trajdb.plots.trajectories import (
    FIG_2_5_7_E1,
    FIG_2_5_7_PHI1,
    FIG_2_5_7_THETA1,
    fig_timestep_rule,
    fig_trajectories,
)
from trajdb.reports.writer import FORMATS, save_figure
from trajdb.flight_path import trajectory_path
from trajdb.trajectory import Integrator

__all__ = ["trajectory_gallery", "make_chapter2"]

log = logging.getLogger(__name__)


# --------------------------------------------------------------------------
# Figs. 2.5-2.7: the paths, by direct integration
# --------------------------------------------------------------------------

def _decimate(n: int, max_points: int) -> np.ndarray:
    if n <= max_points:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, max_points).round().astype(int))


def trajectory_gallery(d: float, ustars: Sequence[float] = (0.3, 0.5, 0.7), *,
                       e1: Sequence[float] = FIG_2_5_7_E1,
                       theta1: Sequence[float] = FIG_2_5_7_THETA1,
                       phi1: Sequence[float] = FIG_2_5_7_PHI1,
                       z0: float = THESIS_Z0, method: str | Integrator = "newmark",
                       physics: Physics | None = None, max_points: int = 300,
                       **method_params) -> xr.Dataset:
    """The paths of Figs. 2.5-2.7: every combination of ``e1``, ``theta1``, ``phi1`` and ``ustars``.

    Each is integrated with :func:`trajdb.trajectory_path` (a direct
    integration, not the database) and decimated to at most ``max_points``
    points for drawing (the impact point is always kept).

    Parameters
    ----------
    d : float [m]
        Grain diameter (thesis: 3e-4, 5e-4, 8e-4 for Figs. 2.5, 2.6, 2.7).
    ustars : sequence of float [m s-1]
        Shear velocities, one column each of the figure.
    e1 : sequence of float [J]
        Ejection energies (default: the captions' six).
    theta1, phi1 : sequence of float [degree]
        Ejection angles (default: five equally spaced in [10, 80] and [0, 175]).
    z0 : float [m]
        Roughness length.
    method : {"newmark", "adaptive"} or Integrator
        Integration method.  The default, "newmark" with the Table 2.2
        time-step rule, follows the thesis; "adaptive" is faster and as
        accurate (its paths run through its accepted steps, so they look
        coarser).
    physics : Physics, optional
        Air and sand properties (thesis defaults).
    max_points : int
        Points kept per path.
    **method_params
        Parameters of :class:`~trajdb.trajectory.Integrator` (``t_max``, ``rule`` ...).

    Returns
    -------
    xarray.Dataset
        ``x``, ``z`` [m] over (ustar, e1, theta1, phi1, point), NaN past
        each path's end; ``x_impact``, ``y_impact`` [m] over (ustar, e1,
        theta1, phi1); attributes ``d``, ``z0`` and ``method`` (its name),
        as :func:`trajdb.plots.trajectories.fig_trajectories` takes them.
    """
    ustars = [float(u) for u in ustars]
    e1 = np.asarray(e1, dtype=float)
    theta1 = [float(t) for t in theta1]
    phi1 = [float(p) for p in phi1]
    if not ustars or e1.size == 0 or len(theta1) == 0 or len(phi1) == 0:
        raise InsufficientData("fig_trajectories needs at least one u*, e1, theta1 and phi1")
    shape = (len(ustars), e1.size, len(theta1), len(phi1))
    kept: dict[tuple[int, ...], tuple[np.ndarray, np.ndarray]] = {}
    x_imp, y_imp = np.empty(shape), np.empty(shape)
    for idx in np.ndindex(*shape):
        j, a, b, c = idx
        p = trajectory_path(float(e1[a]), theta1[b], phi1[c], float(d), ustars[j], float(z0),
                            method=method, physics=physics, **method_params)
        x, z = p["x"].values, p["z"].values
        keep = _decimate(x.size, max_points)
        kept[idx] = x[keep], z[keep]
        x_imp[idx], y_imp[idx] = x[-1], p["y"].values[-1]
    n_points = max(v[0].size for v in kept.values())
    px, pz = np.full(shape + (n_points,), np.nan), np.full(shape + (n_points,), np.nan)
    for idx, (x, z) in kept.items():
        px[idx + (slice(0, x.size),)] = x
        pz[idx + (slice(0, z.size),)] = z
    dims = ("ustar", "e1", "theta1", "phi1")
    name = method.method if isinstance(method, Integrator) else method
    return xr.Dataset(
        {"x": (dims + ("point",), px, {"units": "m"}), "z": (dims + ("point",), pz, {"units": "m"}),
         "x_impact": (dims, x_imp, {"units": "m"}), "y_impact": (dims, y_imp, {"units": "m"})},
        coords={"ustar": ustars, "e1": e1, "theta1": theta1, "phi1": phi1},
        attrs={"d": float(d), "z0": float(z0), "method": str(name)})


# --------------------------------------------------------------------------
# What a database says about how it was built
# --------------------------------------------------------------------------

def _physics_from_attrs(attrs: dict[str, Any]) -> Physics | None:
    if not any(k.startswith(Physics.ATTR_PREFIX) for k in attrs):
        return None
    try:
        return Physics.from_attrs(attrs)
    except ValueError as exc:
        log.warning("database physics attributes not understood (%s); using the thesis defaults", exc)
        return None


def _integrator_from_attrs(attrs: dict[str, Any]) -> Integrator:
    """The integration method a database was built with (newmark with the thesis rule if unknown)."""
    method = str(attrs.get("method", "newmark"))
    try:
        if method == "adaptive":
            kw = {}
            if "adaptive_rtol" in attrs:
                kw["rtol"] = float(attrs["adaptive_rtol"])
            if "adaptive_atol" in attrs:
                kw["atol"] = float(attrs["adaptive_atol"])
            return Integrator(method="adaptive", **kw)
        if "newmark_dt_s" in attrs:
            return Integrator(method="newmark", dt=float(attrs["newmark_dt_s"]))
        return Integrator(method="newmark", rule=_rule_from_attrs(attrs))
    except (TypeError, ValueError) as exc:
        log.warning("database integrator attributes not understood (%s); using newmark", exc)
        return Integrator(method="newmark")


def _rule_from_attrs(attrs: dict[str, Any]) -> TimeStepRule:
    prefix = "timestep_rule_"
    values = {k[len(prefix):]: attrs[k] for k in attrs if k.startswith(prefix)}
    if not values:
        return THESIS_RULE
    fields = TimeStepRule.__dataclass_fields__
    kw = {k: (str(v) if k == "e_axis" else float(v)) for k, v in values.items() if k in fields}
    try:
        return TimeStepRule(**kw)
    except (TypeError, ValueError) as exc:
        log.warning("database time-step rule not understood (%s); using the thesis rule", exc)
        return THESIS_RULE


def _gallery_e1(ds: xr.Dataset) -> list[float]:
    """e1 nodes 1, 3 x 10^k of the grid (a readable arrow density), or all if few."""
    e = np.asarray(ds["e1"].values, dtype=float)
    if e.size <= 12:
        return [float(v) for v in e]
    mant = e / 10.0 ** np.floor(np.log10(e) + 1e-12)
    keep = np.isclose(mant, 1.0) | np.isclose(mant, 3.0)
    return [float(v) for v in e[keep]] if keep.sum() >= 2 else [float(v) for v in e[::3]]


# --------------------------------------------------------------------------
# Everything: make_chapter2
# --------------------------------------------------------------------------

def make_chapter2(database_path, outdir, formats: Sequence[str] = ("png",), *, dpi: int = 110,
                  trajectory_method: str | Integrator | None = None) -> list[Path]:
    """Draw Figs. 2.4-2.22 of the thesis from a trajectory database into ``outdir``.

    Parameters
    ----------
    database_path : str or Path
        A trajectory database (e.g. ``data/table21.nc``).
    outdir : str or Path
        Folder for the figures (created if missing).
    formats : sequence of {"png", "pdf", "svg"}
        File formats; every figure is written in each.
    dpi : int
        Resolution of raster output [dots per inch].
    trajectory_method : {"newmark", "adaptive"} or Integrator, optional
        Integrator of the trajectory figures 2.5-2.7 (default: the one the
        database was built with, read from its attributes).

    Files (``<stem>.<format>``; (a)/(b) are the thesis's sub-figures):
    ``fig2_04_timestep_rule``; ``fig2_05/06/07_trajectories_d3e-04/5e-04/8e-04``;
    ``fig2_08a/b_displacement_vs_ustar_d5e-04/7e-04``,
    ``fig2_09a/b_displacement_vs_d_ustar0.5/0.7`` and likewise ``max_height``
    (2.10, 2.11) and ``impact_time`` (2.12, 2.13);
    ``fig2_14a/b_energy_gain_vs_phi1_ustar0.5/0.7``,
    ``fig2_15a/b_energy_gain_vs_ustar_d5e-04/7e-04``,
    ``fig2_16a/b_energy_gain_vs_d_ustar0.5/0.7``; ``fig2_18_inputs``;
    ``fig2_19/20_outputs_ustar0.5/0.7``;
    ``fig2_21a/b_vector_field_vs_ustar_d5e-04/7e-04``,
    ``fig2_22a/b_vector_field_vs_d_ustar0.5/0.7``.  Figs. 2.1-2.3 and 2.17
    are schemes, not data, and are not drawn.  Each variable keeps one
    colour scale across all of its figures.

    Returns
    -------
    list of Path
        The files written, in figure order.  A figure the database cannot
        support (see :class:`InsufficientData`) is skipped with a logged
        warning.
    """
    formats = tuple(str(f).lower() for f in formats)
    bad = [f for f in formats if f not in FORMATS]
    if bad or not formats:
        raise ValueError(f"formats {list(formats)!r}: allowed {list(FORMATS)}")
    database_path = Path(database_path)
    with open_database(database_path) as ds_file:  # before any folder is made: a bad path leaves nothing
        ds = ds_file.load()
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    attrs = dict(ds.attrs)
    physics = _physics_from_attrs(attrs)
    integrator = _integrator_from_attrs(attrs)
    traj_method = trajectory_method if trajectory_method is not None else integrator
    rule = _rule_from_attrs(attrs) if integrator.method == "newmark" else THESIS_RULE
    z0 = nearest_value(ds, "z0", THESIS_Z0)[0]

    # One colour scale per variable across all of its figures.
    levels: dict[str, np.ndarray] = {}
    phi_0 = nearest_value(ds, "phi1", 0.0)[0]
    for var in ("hop_length", "z_max", "t_impact", "energy_gain"):
        values = landed(ds, var)
        if var != "energy_gain":  # Figs. 2.8-2.13 show phi1 = 0 only
            values = values.sel(phi1=phi_0)
        try:
            levels[var] = default_levels(var, values.values)
        except InsufficientData:
            levels[var] = None
    try:
        g = landed(ds, "energy_gain").sel(phi1=nearest_value(ds, "phi1", 0.0)[0]).values
        g = g[np.isfinite(g) & (g > 0)]
        gain_range = default_gain_range(g)
    except InsufficientData:
        gain_range = None
    e1_arrows = _gallery_e1(ds)

    jobs: list[tuple[str, Callable[[], Figure]]] = [
        ("fig2_04_timestep_rule", lambda: fig_timestep_rule(rule)),
    ]
    for num, dd in (("05", 3e-4), ("06", 5e-4), ("07", 8e-4)):
        jobs.append((f"fig2_{num}_trajectories_d{dd:.0e}",
                     lambda dd=dd: fig_trajectories(trajectory_gallery(dd, (0.3, 0.5, 0.7), z0=z0,
                                                                       method=traj_method, physics=physics))))
    for var, (n_u, n_d) in (("hop_length", ("08", "09")), ("z_max", ("10", "11")),
                            ("t_impact", ("12", "13"))):
        stem = {"hop_length": "displacement", "z_max": "max_height", "t_impact": "impact_time"}[var]
        for sub, dd in (("a", 5e-4), ("b", 7e-4)):
            jobs.append((f"fig2_{n_u}{sub}_{stem}_vs_ustar_d{dd:.0e}",
                         lambda var=var, dd=dd: fig_contours(ds, var, vary="ustar", d=dd, phi1=0.0,
                                                             z0=z0, levels=levels[var])))
        for sub, uu in (("a", 0.5), ("b", 0.7)):
            jobs.append((f"fig2_{n_d}{sub}_{stem}_vs_d_ustar{uu:.1f}",
                         lambda var=var, uu=uu: fig_contours(ds, var, vary="d", ustar=uu, phi1=0.0,
                                                             z0=z0, levels=levels[var])))
    lg = levels["energy_gain"]
    for sub, uu in (("a", 0.5), ("b", 0.7)):
        jobs.append((f"fig2_14{sub}_energy_gain_vs_phi1_ustar{uu:.1f}",
                     lambda uu=uu: fig_energy_gain(ds, vary="phi1", d=5e-4, ustar=uu, z0=z0, levels=lg)))
    for sub, dd in (("a", 5e-4), ("b", 7e-4)):
        jobs.append((f"fig2_15{sub}_energy_gain_vs_ustar_d{dd:.0e}",
                     lambda dd=dd: fig_energy_gain(ds, vary="ustar", d=dd, phi1=0.0, z0=z0, levels=lg)))
    for sub, uu in (("a", 0.5), ("b", 0.7)):
        jobs.append((f"fig2_16{sub}_energy_gain_vs_d_ustar{uu:.1f}",
                     lambda uu=uu: fig_energy_gain(ds, vary="d", ustar=uu, phi1=0.0, z0=z0, levels=lg)))
    jobs.append(("fig2_18_inputs", lambda: fig_inputs(ds)))
    for num, uu in (("19", 0.5), ("20", 0.7)):
        jobs.append((f"fig2_{num}_outputs_ustar{uu:.1f}", lambda uu=uu: fig_outputs(ds, ustar=uu, z0=z0)))
    for sub, dd in (("a", 5e-4), ("b", 7e-4)):
        jobs.append((f"fig2_21{sub}_vector_field_vs_ustar_d{dd:.0e}",
                     lambda dd=dd: fig_vector_field(ds, vary="ustar", d=dd, z0=z0, e1=e1_arrows,
                                                    gain_range=gain_range)))
    for sub, uu in (("a", 0.5), ("b", 0.7)):
        jobs.append((f"fig2_22{sub}_vector_field_vs_d_ustar{uu:.1f}",
                     lambda uu=uu: fig_vector_field(ds, vary="d", ustar=uu, z0=z0, e1=e1_arrows,
                                                    gain_range=gain_range)))

    source = (f"{database_path.name} ({attrs.get('title', 'trajectory database')}; method "
              f"{attrs.get('method', '?')}; trajdb {attrs.get('trajdb_version', '?')}, commit "
              f"{attrs.get('trajdb_git_commit', '?')})")
    prov = provenance_attrs("Figures of the reference thesis, Chapter 2",
                            {"database": source, "figure_module": figures.__name__})
    written: list[Path] = []
    for stem, make in jobs:
        try:
            fig = make()
        except InsufficientData as exc:
            log.warning("skipping %s: %s", stem, exc)
            continue
        for fmt in formats:
            path = save_figure(fig, outdir / f"{stem}.{fmt}", title=f"{stem}, reference thesis Chapter 2",
                               provenance=prov, dpi=dpi, fmt=fmt)
            written.append(path)
            log.info("wrote %s", path)
    return written
