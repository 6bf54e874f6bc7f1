"""The impact model of Chapter 4: dissipation, then ejection, then angles and diameters.

An :class:`ImpactModel` joins the two halves of the thesis's impact model
(Fig. 4.1): a *dissipation model* (§4.1, :mod:`trajdb.impact.dissipation`)
turns the impact energy ``e0`` into the energy left after friction,
``e0_post = alpha e0``; an *ejection model* (§4.2,
:mod:`trajdb.impact.ejection`) shares ``e0_post`` among the grains that
leave the bed, the rebounding impactor first.  The ejection angles
(Eq. 4.7) and the diameters of the new grains (drawn from the bed's
distribution, §4.2 "Particle Diameters", Figs. 3.2-3.3) complete each grain.

Everything is vectorised over many impacts: :meth:`ImpactModel.impact`
returns an :class:`ImpactResult`, a structure of flat arrays, one entry per
grain that leaves the bed, with the index of the impact it came from.

Angles at this public boundary are in degrees, theta from the vertical and
phi from the wind direction, as in :mod:`trajdb.kinematics`.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from trajdb.beds import DiameterDistribution, DiracDiameter
from trajdb.checks import check_array, check_rng, check_size
from trajdb.impact.kernels import ANGLES_UNIFORM, angles, bed_kernel_spec, place_diameters, rng_pointers
from trajdb.params import Params, interval, part
from trajdb.physics import DEFAULT_PHYSICS, Physics, particle_mass
from trajdb.signals import deferred_signals, defers_signals

__all__ = [
    "ImpactModel",
    "ImpactResult",
    "EjectionAngles",
    "empty_result",
    "check_impacts",
    "to_thesis_angles",
    "splash_inputs",
]

logger = logging.getLogger(__name__)


# --------------------------------------------------------------------------
# Ejection angles, Eq. (4.7)
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class EjectionAngles(Params):
    """Uniform ejection angles of the rebound and the ejecta, Eq. (4.7) of the reference thesis.

    theta1 ~ U(theta[0], theta[1]) and phi1 ~ U(phi[0], phi[1]), independent of each
    other and of the ejection energy (§4.2, "Ejection Angles").

    Attributes
    ----------
    theta : (float, float) [degree]
        Range of theta1, from the vertical; within [0, 90].  Default (10, 80).
    phi : (float, float) [degree]
        Range of phi1, from the wind direction; within [-90, 90] (no backward
        motion, §4.2).  Default (-30, 30).
    """

    PREFIX = "EjectionAngles"

    theta: tuple[float, float] = interval((10.0, 80.0), units="degree", lo=0.0, hi=90.0,
                                          doc="range of theta1, from the vertical")
    phi: tuple[float, float] = interval((-30.0, 30.0), units="degree", lo=-90.0, hi=90.0,
                                        doc="range of phi1, from the wind direction")

    def kernel_spec(self):
        """(:data:`~trajdb.impact.kernels.ANGLES_UNIFORM`, (theta_lo, theta_span, phi_lo, phi_span)) of the
        compiled kernel (:func:`trajdb.impact.kernels.angles`); the spans as numpy's ``uniform`` takes them."""
        (t_lo, t_hi), (p_lo, p_hi) = self.theta, self.phi
        return ANGLES_UNIFORM, np.array([t_lo, t_hi - t_lo, p_lo, p_hi - p_lo], float)

    def sample(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Draw ``n`` pairs (theta1 [degree], phi1 [degree]) of Eq. (4.7): theta1 of every grain, then phi1
        (the draws of ``rng.uniform(lo, hi, n)`` twice)."""
        n = check_size(n)
        check_rng(rng)
        theta, phi = np.empty(n), np.empty(n)
        with deferred_signals():
            angles(*self.kernel_spec(), theta, phi, *rng_pointers(rng))
        return theta, phi


# --------------------------------------------------------------------------
# Diameter distributions of the bed (Figs. 3.2, 3.3, 5.14)
# --------------------------------------------------------------------------

# --------------------------------------------------------------------------
# The result of many impacts
# --------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class ImpactResult:
    """Grains leaving the bed after ``n_impacts`` impacts, as flat arrays.

    Grains of one impact are contiguous and ordered by impact; within an impact
    the rebounding impactor, when there is one, comes first.

    Attributes
    ----------
    e1 : array (M,) [J]
        Ejection (or rebound) kinetic energy.
    theta1 : array (M,) [degree]
        Ejection angle from the vertical.
    phi1 : array (M,) [degree]
        Ejection angle from the wind direction.
    d : array (M,) [m]
        Grain diameter.
    parent : array (M,) of int64
        Index of the impact (into the flattened inputs) each grain comes from.
    is_rebound : array (M,) of bool
        True for the rebounding impactor.
    n_impacts : int
        Number of impacts.
    e_post : array (n_impacts,) [J]
        Energy left after dissipation, ``alpha e0`` (NaN for empirical splash
        functions, which have no dissipation stage).
    """

    e1: np.ndarray
    theta1: np.ndarray
    phi1: np.ndarray
    d: np.ndarray
    parent: np.ndarray
    is_rebound: np.ndarray
    n_impacts: int
    e_post: np.ndarray

    def __len__(self) -> int:
        return int(self.e1.size)

    @property
    def n_ejected(self) -> np.ndarray:
        """N_ej of each impact, the rebound included (as in the thesis) [1]."""
        return np.bincount(self.parent, minlength=self.n_impacts)

    @property
    def rebounded(self) -> np.ndarray:
        """True for impacts whose impactor rebounds."""
        out = np.zeros(self.n_impacts, dtype=bool)
        out[self.parent[self.is_rebound]] = True
        return out

    def energy_per_impact(self) -> np.ndarray:
        """Total energy of the grains leaving each impact [J]."""
        return np.bincount(self.parent, weights=self.e1, minlength=self.n_impacts)

    def to_dataset(self):
        """The grains as an ``xarray.Dataset`` with CF units and long names."""
        import xarray as xr

        meta = {
            "e1": ("J", "ejection kinetic energy"),
            "theta1": ("degree", "ejection angle from the vertical"),
            "phi1": ("degree", "ejection angle from the wind direction"),
            "d": ("m", "grain equivalent diameter"),
            "parent": ("1", "index of the parent impact"),
            "is_rebound": ("1", "1 for the rebounding impactor"),
        }
        data = {k: ("grain", getattr(self, k), {"units": u, "long_name": ln}) for k, (u, ln) in meta.items()}
        data["e_post"] = ("impact", self.e_post, {"units": "J", "long_name": "energy left after dissipation"})
        return xr.Dataset(data)


def empty_result(n_impacts: int, e_post: np.ndarray) -> ImpactResult:
    z = np.empty(0)
    return ImpactResult(z, z.copy(), z.copy(), z.copy(), np.empty(0, np.int64), np.empty(0, bool),
                        n_impacts, e_post)


def to_thesis_angles(angle_h, phi_plane):
    """(theta from the vertical, phi) [degree] of a direction at ``angle_h`` from the horizontal
    (0..180; beyond 90 the grain moves backwards) in the vertical plane of azimuth ``phi_plane``.

    The empirical splash functions draw their angles from the horizontal, as
    the experiments measure them; the face of every impact model is the thesis's.
    """
    angle_h = np.asarray(angle_h, float)
    back = angle_h > 90.0
    theta = np.abs(90.0 - angle_h)
    phi = np.where(back, np.asarray(phi_plane) + 180.0, phi_plane)
    phi = (phi + 180.0) % 360.0 - 180.0
    return theta, np.where(phi == -180.0, 180.0, phi)


def check_impacts(e0, theta0, phi0, d0=None):
    """Validate and broadcast impact inputs to flat arrays (e0 [J], theta0, phi0 [degree], d0 [m])."""
    e0 = check_array("e0", e0, 0.0, math.inf, units="J")
    theta0 = check_array("theta0", theta0, 0.0, 90.0, units="degree")
    phi0 = check_array("phi0", phi0, units="degree")
    arrays = [e0, theta0, phi0]
    if d0 is not None:
        arrays.append(check_array("d0", d0, 0.0, math.inf, lo_open=True, units="m"))
    try:
        arrays = np.broadcast_arrays(*arrays)
    except ValueError:
        raise ValueError("e0, theta0, phi0 (and d0) must have broadcastable shapes, got "
                         + ", ".join(str(np.shape(a)) for a in arrays)) from None
    flat = [np.ascontiguousarray(a, dtype=float).ravel() for a in arrays]
    if d0 is None:
        flat.append(None)
    return tuple(flat)


def splash_inputs(model, e0, theta0, phi0, rng, d0=None):
    """What an empirical splash function starts from: the checked, flattened impacts (:func:`check_impacts`),
    the impactors' diameters (drawn from ``model.diameters`` when not given), masses [kg] and impact speeds
    [m s-1]: (e0, theta0, phi0, d0, m0, v_i)."""
    check_rng(rng)
    e0, theta0, phi0, d0 = check_impacts(e0, theta0, phi0, d0)
    if d0 is None:
        d0 = np.asarray(model.diameters.sample(e0.size, rng), float)
    m0 = particle_mass(d0, model.physics)
    return e0, theta0, phi0, d0, m0, np.sqrt(2.0 * e0 / m0)


# --------------------------------------------------------------------------
# The impact model
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class ImpactModel(Params):
    """Dissipation then ejection, Fig. 4.1 of the reference thesis (Chapter 4).

    Attributes
    ----------
    dissipation : DissipationUniform or DissipationEnergyAngle
        Gives ``e0_post = alpha e0`` (§4.1); any object with
        ``dissipate(e0, theta0, rng) -> e0_post``.
    ejection : EjectionEquipartition or EjectionSequential
        Shares ``e0_post`` among the leaving grains (§4.2); any object with
        ``eject_many(e_post, rng) -> (energies, parent)``, rebound first in
        each impact.
    angles : EjectionAngles
        Angles of the rebound and of the ejecta, Eq. (4.7).
    diameters : DiracDiameter, TruncatedNormalDiameter or HistogramDiameter
        The bed's diameter distribution, from which ejected grains are drawn.
    physics : Physics
        Grain density and g, for the size-aware options: an ejection model
        with ``e_min_units = "mgd"`` (e_min in units of m g d of the bed's
        mean grain, turned into joules here, :attr:`ejection_joules`) and a
        dissipation model that reads the impact speed in grain units
        (``needs_speed``, e.g. :class:`~trajdb.impact.DissipationSpeedAngle`,
        given V = v_I / sqrt(g d) of each impactor).  The thesis's models
        (the defaults) use neither.
    """

    PREFIX = "ImpactModel"

    dissipation: Any = part(doc="gives e0_post = alpha e0", method="dissipate",
                            must="have a dissipate(e0, theta0, rng) method")
    ejection: Any = part(doc="shares e0_post among the leaving grains", method="eject_many",
                         must="have an eject_many(e_post, rng) method")
    angles: EjectionAngles = part(doc="angles of the rebound and the ejecta", factory=EjectionAngles,
                                  isa=EjectionAngles, must="be an EjectionAngles")
    diameters: Any = part(doc="the bed's diameter distribution", factory=DiracDiameter, isa=DiameterDistribution,
                          must="have a sample(n, rng) method")
    physics: Physics = part(DEFAULT_PHYSICS, doc="grain density and g", isa=Physics,
                            must="be a trajdb.physics.Physics")

    def check(self) -> None:
        ej = self.ejection
        if getattr(ej, "e_min_units", "J") == "mgd":
            d = self.bed_diameter
            ej = dataclasses.replace(ej, e_min=ej.e_min * float(particle_mass(d, self.physics)) * self.physics.g * d,
                                     e_min_units="J")
        object.__setattr__(self, "_ejection_joules", ej)

    @property
    def bed_diameter(self) -> float:
        """Mean diameter of the bed's distribution [m]."""
        bed = self.diameters
        return float(getattr(bed, "truncated_mean", None) or bed.mean)

    @property
    def ejection_joules(self):
        """The ejection model with e_min in joules (itself unless ``e_min_units = "mgd"``)."""
        return self._ejection_joules

    def kernel_spec(self):
        """(kinds, parameter arrays) of the compiled kernels of its dissipation, ejection (in joules), angles
        and bed (:func:`trajdb.impact.kernels.impact_grains` composes them, in the draw order of
        :meth:`impact`), or None when one of them has none."""
        specs = []
        for model in (self.dissipation, self.ejection_joules, self.angles):
            spec = getattr(model, "kernel_spec", None)
            specs.append(spec() if callable(spec) else None)
        specs.append(bed_kernel_spec(self.diameters))
        if any(s is None for s in specs):
            return None
        return np.array([k for k, _ in specs], np.int64), tuple(np.asarray(p, float) for _, p in specs)

    @defers_signals  # one region for its kernels' calls (the regions inside them cost a counter)
    def impact(self, e0, theta0, phi0, rng: np.random.Generator, d0=None) -> ImpactResult:
        """Rebound and ejecta of many impacts at once.

        Parameters
        ----------
        e0 : float or array [J]
            Impact energy, >= 0.
        theta0 : float or array [degree]
            Impact angle from the vertical, in [0, 90].
        phi0 : float or array [degree]
            Impact angle from the wind direction (unused by the thesis's
            models, whose ejection angles follow Eq. 4.7 whatever the impact).
        rng : numpy.random.Generator
            The only source of randomness; the same seed gives the same result.
        d0 : float or array [m], optional
            Diameter of each impactor: the rebounding grain keeps it.  Without
            it the rebound's diameter is drawn from the bed like the ejecta's
            (exact for a :class:`DiracDiameter` bed).

        Returns
        -------
        ImpactResult
            Inputs are broadcast together and flattened; ``parent`` indexes the
            flattened impacts.

        Notes
        -----
        Random draws, in this order: the dissipation, the ejection energies,
        theta1 and phi1 of all grains, then the diameters.
        """
        check_rng(rng)
        e0, theta0, phi0, d0 = check_impacts(e0, theta0, phi0, d0)
        n = e0.size
        if getattr(self.dissipation, "needs_speed", False):
            d_imp = d0 if d0 is not None else np.full(n, self.bed_diameter)
            v_star = np.sqrt(2.0 * e0 / particle_mass(d_imp, self.physics) / (self.physics.g * d_imp))
            e_post = self.dissipation.dissipate(e0, theta0, rng, v_star=v_star)
        else:
            e_post = self.dissipation.dissipate(e0, theta0, rng)
        e_post = np.asarray(e_post, dtype=float)
        energies, parent = self._ejection_joules.eject_many(e_post, rng)
        m = energies.size
        if m == 0:
            return empty_result(n, e_post)
        is_rebound = np.empty(m, dtype=bool)
        is_rebound[0] = True
        np.not_equal(parent[1:], parent[:-1], out=is_rebound[1:])
        theta1, phi1 = self.angles.sample(m, rng)
        if d0 is None:
            d = self.diameters.sample(m, rng)
        else:  # the rebound keeps its diameter
            d = np.empty(m)
            place_diameters(parent, d0, np.asarray(self.diameters.sample(int(m - is_rebound.sum()), rng), float), d)
        return ImpactResult(energies, theta1, phi1, d, parent, is_rebound, n, e_post)
