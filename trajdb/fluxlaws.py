"""Published saltation flux laws, Q = C rho_a / g f(u*, u*_t), one function per relation.

Each returns the steady horizontal mass flux Q [kg m-1 s-1] (0 at and below
the threshold it uses) for shear velocities u* [m s-1]; rho_a [kg m-3] and g
[m s-2] come from a :class:`~trajdb.physics.Physics`.  Constants and forms as
collected in ``../shared/reference/experiments.json`` (``flux_laws``), with
the codes they were read from named there.

* :func:`bagnold1941`: Q = C sqrt(d / D) rho/g u*^3, D = 250 um, C = 1.5-1.8
  (no threshold; Bagnold 1941);
* :func:`kawamura1951`: Q = C rho/g (u* - u*t) (u* + u*t)^2, C = 2.78;
* :func:`lettau1978`: Q = C rho/g u*^2 (u* - u*t), C = 6.7 (Lettau & Lettau 1978);
* :func:`white1979`: Q = C rho/g u*^3 (1 - r)(1 + r)^2, r = u*t / u*, C = 2.61;
* :func:`kok2012`: Q = C_DK rho/g u*it (u*^2 - u*it^2), C_DK = 5 (Kok et al. 2012,
  after Duran et al. 2011), with the *impact* threshold u*it.

The fluid threshold u*t is that of Eq. (1.2) or (1.3) (:mod:`trajdb.physics`);
:data:`IMPACT_FLUID_RATIO` = 0.8 (the thesis, after Raffaele et al. 2016;
field values 0.80-0.85, Martin & Kok 2018) gives u*it = 0.8 u*t where a law
needs it and no better value is known.
"""

from __future__ import annotations

import numpy as np

from trajdb.physics import DEFAULT_PHYSICS, Physics, threshold_bagnold

__all__ = ["bagnold1941", "kawamura1951", "lettau1978", "white1979", "kok2012", "FLUX_LAWS",
           "IMPACT_FLUID_RATIO", "flux_law_table"]

#: u*it / u*t used where a law needs the impact threshold and none is given.
IMPACT_FLUID_RATIO = 0.8
#: Reference diameter of Bagnold's grain-size factor [m].
BAGNOLD_D_REF = 250e-6


def _scale(physics):
    p = physics or DEFAULT_PHYSICS
    return p.rho_air / p.g


def bagnold1941(ustar, d, C: float = 1.8, physics: Physics | None = None):
    """Q = C sqrt(d / 250 um) rho_a / g u*^3 [kg m-1 s-1] (Bagnold 1941; C = 1.5-1.8)."""
    u = np.asarray(ustar, float)
    return C * np.sqrt(np.asarray(d, float) / BAGNOLD_D_REF) * _scale(physics) * u ** 3


def kawamura1951(ustar, ustar_t, C: float = 2.78, physics: Physics | None = None):
    """Q = C rho_a / g (u* - u*t)(u* + u*t)^2 for u* > u*t, else 0 [kg m-1 s-1] (Kawamura 1951)."""
    u, t = np.broadcast_arrays(np.asarray(ustar, float), np.asarray(ustar_t, float))
    return np.where(u > t, C * _scale(physics) * (u - t) * (u + t) ** 2, 0.0)


def lettau1978(ustar, ustar_t, C: float = 6.7, physics: Physics | None = None):
    """Q = C rho_a / g u*^2 (u* - u*t) for u* > u*t, else 0 [kg m-1 s-1] (Lettau & Lettau 1978)."""
    u, t = np.broadcast_arrays(np.asarray(ustar, float), np.asarray(ustar_t, float))
    return np.where(u > t, C * _scale(physics) * u * u * (u - t), 0.0)


def white1979(ustar, ustar_t, C: float = 2.61, physics: Physics | None = None):
    """Q = C rho_a / g u*^3 (1 - r)(1 + r)^2, r = u*t / u*, for u* > u*t, else 0 [kg m-1 s-1] (White 1979)."""
    u, t = np.broadcast_arrays(np.asarray(ustar, float), np.asarray(ustar_t, float))
    with np.errstate(divide="ignore", invalid="ignore"):
        r = t / u
        q = C * _scale(physics) * u ** 3 * (1 - r) * (1 + r) ** 2
    return np.where(u > t, q, 0.0)


def kok2012(ustar, ustar_it, C: float = 5.0, physics: Physics | None = None):
    """Q = C_DK rho_a / g u*it (u*^2 - u*it^2) for u* > u*it, else 0 [kg m-1 s-1] (Kok et al. 2012)."""
    u, t = np.broadcast_arrays(np.asarray(ustar, float), np.asarray(ustar_it, float))
    return np.where(u > t, C * _scale(physics) * t * (u * u - t * t), 0.0)


#: name -> (function, constant and its published range, the threshold it takes)
FLUX_LAWS = {
    "Bagnold 1941": (bagnold1941, "C = 1.8 (1.5-1.8)", "none"),
    "Kawamura 1951": (kawamura1951, "C = 2.78", "fluid"),
    "Lettau & Lettau 1978": (lettau1978, "C = 6.7", "fluid"),
    "White 1979": (white1979, "C = 2.61", "fluid"),
    "Kok et al. 2012": (kok2012, "C_DK = 5", "impact"),
}


def flux_law_table(ustar, d: float, ustar_t: float | None = None, ustar_it: float | None = None,
                   physics: Physics | None = None) -> dict[str, np.ndarray]:
    """Q(u*) of every law for grains of diameter d [m].

    ``ustar_t`` defaults to Bagnold's fluid threshold, Eq. (1.2) (A = 0.1);
    ``ustar_it`` to :data:`IMPACT_FLUID_RATIO` times it.
    """
    t = float(threshold_bagnold(d, physics=physics)) if ustar_t is None else float(ustar_t)
    it = IMPACT_FLUID_RATIO * t if ustar_it is None else float(ustar_it)
    out = {}
    for name, (fn, _, kind) in FLUX_LAWS.items():
        if kind == "none":
            out[name] = fn(ustar, d, physics=physics)
        else:
            out[name] = fn(ustar, t if kind == "fluid" else it, physics=physics)
    return out
