"""Physical constants and the published relations of the reference thesis.

Every relation here is one function named for what it computes, with the
equation of the reference thesis (``../shared/reference/saltation-thesis.md``)
that it implements.  The scalar ``_kernel`` functions are compiled with numba
and are the *only* implementation of the drag law and the wind profile: the
integrators call them directly, and the public numpy-facing functions wrap
them, so a newcomer finds the drag law in one place.

Units are SI throughout: lengths in metres, speeds in m/s, energies in J.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from trajdb._jit import jit
from trajdb.params import Params, describe_fields, number

__all__ = [
    "Physics",
    "DEFAULT_PHYSICS",
    "particle_mass",
    "drag_prefactor",
    "particle_mass_kernel",
    "grain_volume_kernel",
    "reynolds_number",
    "drag_coefficient",
    "drag_force",
    "wind_speed",
    "terminal_velocity",
    "threshold_bagnold",
    "threshold_shao_lu",
    "roughness_reynolds_number",
    "roughness_length_rough",
    "roughness_length_smooth",
    "BAGNOLD_A",
    "BAGNOLD_A_RAFFAELE2016",
    "SHAO_LU_A",
    "SHAO_LU_GAMMA",
    "SHAO_LU_A_RAFFAELE2016",
    "SHAO_LU_GAMMA_RAFFAELE2016",
]


# --------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class Physics(Params):
    """Air and sand properties used by every relation and integrator.

    The defaults are those of the reference thesis (Table 5.1 and §1.3.4);
    the kinematic viscosity, which the thesis does not fix, is that of air at
    about 15 °C.  The object is frozen and validated on construction; build a
    changed copy with :meth:`replace` or from a mapping with
    :meth:`from_mapping` (unknown keys are an error, never ignored).

    Attributes
    ----------
    rho_air : float [kg m-3]
        Density of the gas, default 1.225.  ``0`` switches drag off (vacuum).
    rho_sand : float [kg m-3]
        Density of the grains, default 2700.
    g : float [m s-2]
        Gravitational acceleration, default 9.81.
    kappa : float [1]
        Von Karman constant, default 0.40.
    nu_air : float [m2 s-1]
        Kinematic viscosity of the gas, default 1.5e-5.
    """

    PREFIX = "Physics"

    rho_air: float = number(1.225, units="kg m-3", lo=0.0, hi=1.0e3,
                            doc="density of the carrying gas (rho_a); 0 gives the vacuum limit")
    rho_sand: float = number(2700.0, units="kg m-3", lo=1.0, hi=2.0e4, doc="density of the grains (rho_s)")
    g: float = number(9.81, units="m s-2", lo=0.0, hi=100.0, doc="gravitational acceleration")
    kappa: float = number(0.40, units="1", lo=0.05, hi=1.0, doc="von Karman constant (k of Eq. 1.13)")
    nu_air: float = number(1.5e-5, units="m2 s-1", lo=1.0e-8, hi=1.0e-2,
                           doc="kinematic viscosity of the gas (nu_a of Eq. 1.5)")

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any] | None) -> "Physics":
        """Build from a mapping (e.g. a TOML table); unknown keys raise ``ValueError``."""
        values = dict(values or {})
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(
                f"unknown physics parameter(s) {unknown}; allowed: {sorted(known)}"
            )
        return cls(**values)

    def replace(self, **changes: float) -> "Physics":
        """A copy with some fields changed (validated like the constructor)."""
        return Physics.from_mapping({**self.as_dict(), **changes})

    def as_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)

    #: prefix of the NetCDF global attributes that record a Physics
    ATTR_PREFIX = "physics_"

    def to_attrs(self) -> dict[str, float]:
        """The fields as NetCDF global attributes, ``physics_rho_air`` etc. (read back by :meth:`from_attrs`)."""
        return {f"{self.ATTR_PREFIX}{k}": v for k, v in self.as_dict().items()}

    @classmethod
    def from_attrs(cls, attrs: Mapping[str, Any]) -> "Physics":
        """The Physics recorded in a file's attributes by :meth:`to_attrs` (missing fields: defaults).

        Raises ``ValueError`` on an unknown ``physics_*`` attribute or a value out of range.
        """
        p = cls.ATTR_PREFIX
        return cls.from_mapping({k[len(p):]: float(v) for k, v in attrs.items() if k.startswith(p)})

    @classmethod
    def describe(cls) -> dict[str, tuple[str, tuple[float, float], str]]:
        """Units, allowed range and description of each field (from the field declarations)."""
        return {r["name"]: (r["units"], (r["lo"], r["hi"]), r["doc"]) for r in describe_fields(cls)}


DEFAULT_PHYSICS = Physics()

# Fluid-threshold constants, Eqs. (1.2)-(1.3) of the reference thesis.
BAGNOLD_A = 0.10  #: A_B of Eq. (1.2), Bagnold 1941
BAGNOLD_A_RAFFAELE2016 = 0.127  #: A_B refitted by Raffaele et al. 2016
SHAO_LU_A = 0.111  #: A_S of Eq. (1.3), Shao & Lu 2000
SHAO_LU_GAMMA = 2.9e-4  #: gamma of Eq. (1.3) [N m-1], Shao & Lu 2000
SHAO_LU_A_RAFFAELE2016 = 0.124  #: A_S refitted by Raffaele et al. 2016
SHAO_LU_GAMMA_RAFFAELE2016 = 1.12e-4  #: gamma refitted by Raffaele et al. 2016 [N m-1]


# --------------------------------------------------------------------------
# Scalar kernels (numba): the single implementation used by the integrators
# --------------------------------------------------------------------------

@jit
def drag_cd_speed_kernel(speed, d, nu):
    """C_D(Re_p) * |u_rel| of Eq. (1.6), finite as Re_p -> 0 [m s-1].

    Clift & Gauvin (via Bagheri et al. 2016), Eq. (1.6) of the reference
    thesis, multiplied by the relative speed so that the Stokes term
    24/Re * |u| = 24 nu / d stays finite at zero relative speed:

        C_D |u| = 24 nu / d (1 + 0.15 Re^0.687) + 0.42 |u| Re^1.16 / (Re^1.16 + 42500)
    """
    re = speed * d / nu
    stokes = 24.0 * nu / d
    if re <= 0.0:
        return stokes
    lre = math.log(re)
    return stokes * (1.0 + 0.15 * math.exp(0.687 * lre)) + 0.42 * speed / (
        1.0 + 42500.0 * math.exp(-1.16 * lre)
    )


@jit
def wind_speed_kernel(z, ustar, z0, kappa):
    """Log-law wind U(z) of Eq. (1.13) [m s-1]; 0 at and below the bed z <= 0."""
    if z <= 0.0:
        return 0.0
    return ustar / kappa * math.log((z + z0) / z0)


#: Layout of a tabulated wind profile as a kernel array (see :mod:`trajdb.wind`):
#: [kind = 1, z0, ln z0, dl, n, a_top, u_0 ... u_{n-1}], nodes at z_k = z0 (exp(k dl) - 1).
WIND_HEADER = 6


@jit
def wind_interval(z, wind):
    """(s, k) of a height z > 0 in a tabulated wind kernel array: s = (ln(z + z0) - ln z0) / dl, k = int(s)."""
    s = (math.log(z + wind[1]) - wind[2]) / wind[3]
    return s, int(s)


@jit
def wind_kernel(z, ustar, z0, kappa, wind):
    """Mean wind U(z) [m s-1] of a wind-profile kernel array; 0 at and below the bed.

    ``wind`` empty: the log law of Eq. (1.13) with ``ustar``, ``z0``
    (:func:`wind_speed_kernel`, bit for bit).  Otherwise a tabulated profile
    (:class:`trajdb.wind.TabulatedWind`): nodes uniform in ln(z + z0), u
    linear in ln(z + z0) between them (exact for a log law), and above the
    top node the log law with slope ``a_top`` = u*_top / kappa.
    """
    if wind.shape[0] == 0:
        return wind_speed_kernel(z, ustar, z0, kappa)
    if z <= 0.0:
        return 0.0
    n = int(wind[4])
    s, k = wind_interval(z, wind)
    if k >= n - 1:
        return wind[WIND_HEADER + n - 1] + wind[5] * (s - (n - 1)) * wind[3]
    u0 = wind[WIND_HEADER + k]
    return u0 + (s - k) * (wind[WIND_HEADER + k + 1] - u0)


@jit
def wind_state_kernel(z, ustar, z0, kappa, wind):
    """(U(z), u*_loc(z)) [m s-1]: :func:`wind_kernel` and the local friction velocity kappa (z + z0) |dU/dz|.

    The log law (empty ``wind``): u*_loc = u*.  A tabulated profile is linear in ln(z + z0) between its
    nodes, so u*_loc = kappa |u_{k+1} - u_k| / dl in node interval k (at and below the bed: the first),
    kappa |a_top| above the top node.  One evaluation of the interval serves both.
    """
    if wind.shape[0] == 0:
        return wind_speed_kernel(z, ustar, z0, kappa), ustar
    n = int(wind[4])
    if z <= 0.0:
        return 0.0, kappa * abs(wind[WIND_HEADER + 1] - wind[WIND_HEADER]) / wind[3]
    s, k = wind_interval(z, wind)
    if k >= n - 1:
        return wind[WIND_HEADER + n - 1] + wind[5] * (s - (n - 1)) * wind[3], kappa * abs(wind[5])
    u0 = wind[WIND_HEADER + k]
    du = wind[WIND_HEADER + k + 1] - u0
    return u0 + (s - k) * du, kappa * abs(du) / wind[3]


@jit
def acceleration_kernel(z, vx, vy, vz, ustar, z0, wind, kdrag, d, nu, kappa, g):
    """Acceleration of Eq. (2.1) divided by the mass (2.2) [m s-2].

    ``kdrag = 3 rho_a / (4 rho_s d)`` is the drag prefactor (pi d^2 / 8 rho_a)
    / m of Eq. (2.1) with m from Eq. (2.2) (:func:`drag_prefactor`); the wind
    is :func:`wind_kernel` of ``wind`` (empty: the log law).  Returns (ax, ay, az).
    """
    return drag_gravity_kernel(wind_kernel(z, ustar, z0, kappa, wind) - vx, -vy, -vz, kdrag, d, nu, g)


@jit
def acceleration_seen_kernel(u_mean, up, wp, vx, vy, vz, kdrag, d, nu, g):
    """:func:`acceleration_kernel` with the fluid velocity seen u_mean + u' along the wind and w' upward [m s-2].

    ``u_mean`` is the mean wind U(z) at the grain (:func:`wind_state_kernel`), ``up``, ``wp`` [m s-1] the
    turbulent fluctuations (:mod:`trajdb.turbulence`); they enter the drag of Eq. (2.1) only.
    Returns (ax, ay, az).
    """
    return drag_gravity_kernel(u_mean + up - vx, -vy, wp - vz, kdrag, d, nu, g)


@jit
def drag_gravity_kernel(rx, ry, rz, kdrag, d, nu, g):
    """Drag of Eq. (2.1) per mass for the relative velocity (rx, ry, rz) = u_fluid - v [m s-1], plus gravity.

    Returns (ax, ay, az) [m s-2]: k C_D |r| r - g e_z, with ``kdrag`` = k of :func:`drag_prefactor`.
    """
    speed = math.sqrt(rx * rx + ry * ry + rz * rz)
    f = kdrag * drag_cd_speed_kernel(speed, d, nu)
    return f * rx, f * ry, f * rz - g


@jit
def grain_volume_kernel(d):
    """Volume of a spherical grain, pi d^3 / 6 [m3] (Eq. 2.2 without the density)."""
    return math.pi / 6.0 * d * d * d


@jit
def particle_mass_kernel(d, rho_s):
    """Mass of a spherical grain, Eq. (2.2): rho_s pi d^3 / 6 [kg] (scalar kernel of :func:`particle_mass`)."""
    return rho_s * math.pi / 6.0 * d * d * d


# --------------------------------------------------------------------------
# Public relations (numpy in, numpy out)
# --------------------------------------------------------------------------

def _arr(x):
    return np.asarray(x, dtype=float)


def particle_mass(d, physics: Physics | None = None):
    """Mass of a spherical grain, Eq. (2.2): m = rho_s pi d^3 / 6.

    Parameters
    ----------
    d : float or array [m]
        Equivalent diameter.
    physics : Physics, optional

    Returns
    -------
    m : float or array [kg]
    """
    p = physics or DEFAULT_PHYSICS
    return p.rho_sand * np.pi / 6.0 * _arr(d) ** 3


def drag_prefactor(d, physics: Physics | None = None):
    """Drag prefactor k = 3 rho_a / (4 rho_s d) of Eq. (2.1) [m-1].

    The drag force of Eq. (1.4) divided by the mass of Eq. (2.2) is
    k C_D |u_rel| u_rel; the kernels take k per grain (``kdrag``).

    Parameters
    ----------
    d : float or array [m]
    physics : Physics, optional
    """
    p = physics or DEFAULT_PHYSICS
    return 3.0 * p.rho_air / (4.0 * p.rho_sand * _arr(d))


def reynolds_number(relative_speed, d, physics: Physics | None = None):
    """Particle Reynolds number, Eq. (1.5): Re_p = |u_p - u_f| d / nu_a [1]."""
    p = physics or DEFAULT_PHYSICS
    return np.abs(_arr(relative_speed)) * _arr(d) / p.nu_air


_drag_cd_speed_vec = np.vectorize(lambda s, d, nu: drag_cd_speed_kernel(s, d, nu), otypes=[float])


def drag_coefficient(re):
    """Clift-Gauvin drag coefficient of a sphere, Eq. (1.6) [1].

    C_D = 24/Re (1 + 0.15 Re^0.687) + 0.42 / (1 + 42500 Re^-1.16), for Re < 3e5.
    Evaluated through :func:`drag_cd_speed_kernel` (the integrators' kernel)
    with unit diameter and viscosity, so both share one implementation.

    Parameters
    ----------
    re : float or array [1]
        Particle Reynolds number, > 0.
    """
    re = _arr(re)
    if np.any(~(re > 0)):
        raise ValueError("re: the Reynolds number must be > 0 and finite (C_D diverges at Re = 0)")
    # C_D |u| with d = nu = 1 has |u| = Re, so C_D = (C_D |u|) / Re.
    return _drag_cd_speed_vec(re, 1.0, 1.0) / re


def drag_force(u_fluid, u_particle, d, physics: Physics | None = None):
    """Drag force on a grain, Eq. (1.4) [N].

    F = pi d^2 / 8 rho_a C_D(Re_p) |u_f - u_p| (u_f - u_p).

    Parameters
    ----------
    u_fluid, u_particle : array (..., 3) [m s-1]
        Fluid and particle velocity vectors.
    d : float or array [m]
    """
    p = physics or DEFAULT_PHYSICS
    rel = _arr(u_fluid) - _arr(u_particle)
    speed = np.linalg.norm(rel, axis=-1)
    d = _arr(d)
    cds = _drag_cd_speed_vec(speed, d, p.nu_air)
    return (np.pi * d**2 / 8.0 * p.rho_air * cds)[..., None] * rel


_wind_vec = np.vectorize(lambda z, u, z0, k: wind_speed_kernel(z, u, z0, k), otypes=[float])


def wind_speed(z, ustar, z0, physics: Physics | None = None):
    """Mean wind speed of the law of the wall, Eq. (1.13) [m s-1].

    U(z) = u* / kappa ln((z + z0) / z0) for z > 0, and 0 at and below the bed.

    Parameters
    ----------
    z : float or array [m]
    ustar : float or array [m s-1]
        Shear velocity u*.
    z0 : float or array [m]
        Aerodynamic roughness length.
    """
    p = physics or DEFAULT_PHYSICS
    return _wind_vec(_arr(z), _arr(ustar), _arr(z0), p.kappa)


def terminal_velocity(d, physics: Physics | None = None):
    """Terminal settling speed in still air implied by Eqs. (1.6) and (2.1) [m s-1].

    Solves 3 rho_a / (4 rho_s d) C_D(Re) w^2 = g for w (no buoyancy, as in
    Eq. 2.1) with Brent's method.
    """
    from scipy.optimize import brentq

    p = physics or DEFAULT_PHYSICS
    if p.rho_air == 0:
        return np.inf

    def one(dd):
        k = 3.0 * p.rho_air / (4.0 * p.rho_sand * dd)
        return brentq(lambda w: k * drag_cd_speed_kernel(w, dd, p.nu_air) * w - p.g, 1e-12, 1e4,
                      xtol=1e-14, rtol=1e-15)

    return np.vectorize(one, otypes=[float])(_arr(d))


def threshold_bagnold(d, A=BAGNOLD_A, physics: Physics | None = None):
    """Fluid threshold shear velocity of Bagnold, Eq. (1.2) [m s-1].

    u*_th = A_B sqrt((rho_s - rho_a) / rho_a g d), A_B = 0.10 (Bagnold 1941)
    or 0.127 (Raffaele et al. 2016 refit, :data:`BAGNOLD_A_RAFFAELE2016`).
    """
    p = physics or DEFAULT_PHYSICS
    return A * np.sqrt((p.rho_sand - p.rho_air) / p.rho_air * p.g * _arr(d))


def threshold_shao_lu(d, A=SHAO_LU_A, gamma=SHAO_LU_GAMMA, physics: Physics | None = None):
    """Fluid threshold shear velocity of Shao & Lu, Eq. (1.3) [m s-1].

    u*_th = A_S sqrt((rho_s - rho_a) / rho_a g d + gamma / (rho_a d)),
    A_S = 0.111, gamma = 2.9e-4 N/m (Shao & Lu 2000) or 0.124, 1.12e-4 N/m
    (Raffaele et al. 2016 refit).
    """
    p = physics or DEFAULT_PHYSICS
    d = _arr(d)
    return A * np.sqrt((p.rho_sand - p.rho_air) / p.rho_air * p.g * d + gamma / (p.rho_air * d))


def roughness_reynolds_number(ks, ustar, physics: Physics | None = None):
    """Roughness Reynolds number, Eq. (1.14): Re_r = k_s u* / nu_a [1]."""
    p = physics or DEFAULT_PHYSICS
    return _arr(ks) * _arr(ustar) / p.nu_air


def roughness_length_rough(ks):
    """Roughness length of an aerodynamically rough bed (Re_r > 60), Eq. (1.15): z0 = k_s / 30 [m]."""
    return _arr(ks) / 30.0


def roughness_length_smooth(ustar, physics: Physics | None = None):
    """Roughness length of an aerodynamically smooth bed (Re_r < 4), Eq. (1.16): z0 = nu_a / (9 u*) [m]."""
    p = physics or DEFAULT_PHYSICS
    return p.nu_air / (9.0 * _arr(ustar))
