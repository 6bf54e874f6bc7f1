"""Dissipation models, §4.1 of the reference thesis: e0_post = alpha e0.

The *energetic coefficient of restitution* alpha = e0_post / e0 in [0, 1)
(Eq. 4.1) is the fraction of the impact energy left after friction, to be
shared among the grains that leave the bed.  Two models:

* :class:`DissipationUniform` (Dissipation Model 1, Eq. 4.2):
  alpha ~ U(alpha_inf, alpha_sup), fixed bounds.
* :class:`DissipationEnergyAngle` (Dissipation Model 2, Eqs. 4.3-4.4): the
  bounds grow with the impact energy and with the impact angle from the
  vertical, alpha_k = alpha0_k (1 - exp(-e0 / e_k)) sin(theta0).
* :class:`DissipationSpeedAngle`: Model 2 with the impact measured in grain
  units instead of joules, alpha_k = alpha0_k (1 - exp(-V / V_k)) sin(theta0),
  V = v_I / sqrt(g d) -- the "dependence of the dissipation model on the
  particle diameter" the thesis asks for (§5.2 and §5.3, last paragraphs): the
  same V means the same dissipation for every grain size, where Model 2's
  fixed e_k in joules makes a 0.2 mm grain (8 times lighter than a 0.4 mm one)
  dissipate like a slow one.  The impact model supplies V.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from trajdb.checks import check_array, check_rng
from trajdb.impact.kernels import DISSIPATION_UNIFORM, alpha_between, rng_pointers
from trajdb.params import Params, number
from trajdb.signals import deferred_signals

__all__ = [
    "DissipationUniform",
    "DissipationEnergyAngle",
    "DissipationSpeedAngle",
    "alpha_bound_energy_angle",
]


def alpha_bound_energy_angle(e0, theta0, alpha0, e_k):
    """One bound of alpha of Dissipation Model 2, Eq. (4.3) of the reference thesis [1].

    alpha_k(e0, theta0) = alpha0_k (1 - exp(-e0 / e_k)) sin(theta0).

    Parameters
    ----------
    e0 : float or array [J]
        Impact energy, >= 0.
    theta0 : float or array [degree]
        Impact angle from the vertical.
    alpha0 : float [1]
        Asymptotic value alpha0_k (high energy, grazing impact).
    e_k : float [J]
        Energy scale e_k at which the bound reaches 1 - 1/e of its asymptote.
    """
    e0 = np.asarray(e0, float)
    return alpha0 * (-np.expm1(-e0 / e_k)) * np.sin(np.deg2rad(theta0))


def _alpha0_field(which: str):
    return number(units="1", lo=0.0, hi=1.0, lo_open=True, doc=f"asymptote of the {which} bound of alpha")


def _scale_field(units: str, which: str):
    return number(units=units, lo=0.0, lo_open=True, doc=f"{'energy' if units == 'J' else 'speed'} scale of the "
                                                        f"{which} bound")


def _check_model2_bounds(model, scale: str, units: str) -> None:
    """Eq. (4.4) for a Model-2-like dissipation (each field already checked): alpha0_inf < alpha0_sup and
    <scale>_inf >= <scale>_sup (the energy scales e_k [J] or the speed scales v_k [1])."""
    c = type(model).__name__
    k_inf, k_sup = f"{scale}_inf", f"{scale}_sup"
    a_inf, a_sup, s_inf, s_sup = model.alpha0_inf, model.alpha0_sup, getattr(model, k_inf), getattr(model, k_sup)
    u = "" if units == "1" else f" {units}"
    if not a_inf < a_sup:
        raise ValueError(f"{c}: Eq. (4.4) needs alpha0_inf < alpha0_sup, got alpha0_inf = {a_inf!r} >= "
                         f"alpha0_sup = {a_sup!r}")
    if not s_inf >= s_sup:
        raise ValueError(f"{c}: Eq. (4.4) needs {k_inf} >= {k_sup}, got {k_inf} = {s_inf!r}{u} < "
                         f"{k_sup} = {s_sup!r}{u}")


def _alpha(lo, hi, rng):
    """alpha ~ U(lo, hi) of each impact (:func:`trajdb.impact.kernels.alpha_between`, in C order): alpha < hi."""
    lo, hi = np.broadcast_arrays(lo, hi)
    shape = lo.shape
    with deferred_signals():
        a = alpha_between(np.ascontiguousarray(lo, float).ravel(), np.ascontiguousarray(hi, float).ravel(),
                          *rng_pointers(rng))
    return a.reshape(shape) if shape else a[0]


class _UniformAlpha:
    """alpha ~ U(lo, hi) between the model's :meth:`bounds`: the draw and Eq. (4.1), shared."""

    _uses_theta = True

    def kernel_spec(self):
        """None: the bounds depend on the impact, no compiled kernel (the draw is compiled,
        :func:`trajdb.impact.kernels.alpha_between`)."""
        return None

    def mean_alpha(self, e0, theta0):
        """Mean of alpha, (lo + hi) / 2 of the model's bounds [1]."""
        lo, hi = self.bounds(e0, theta0)
        return 0.5 * (lo + hi)

    def alpha(self, e0, theta0, rng: np.random.Generator) -> np.ndarray:
        """Draw alpha for each impact [1] (one uniform draw per impact)."""
        check_rng(rng)
        lo, hi = self.bounds(e0, theta0)
        return _alpha(lo, hi, rng)

    def dissipate(self, e0, theta0, rng: np.random.Generator, v_star=None) -> np.ndarray:
        """Energy left after dissipation, e0_post = alpha e0 [J], Eq. (4.1).

        Parameters
        ----------
        e0 : float or array [J]
        theta0 : float or array [degree]
            Impact angle from the vertical, in [0, 90] (unused by Model 1).
        rng : numpy.random.Generator
        v_star : float or array [1], optional
            Impact speed in grain units, v_I / sqrt(g d); unused here (see
            :class:`DissipationSpeedAngle`).
        """
        e0 = check_array("e0", e0, 0.0, math.inf, units="J")
        if self._uses_theta:
            theta0 = check_array("theta0", theta0, 0.0, 90.0, units="degree")
        return self.alpha(e0, theta0, rng) * e0


@dataclass(frozen=True)
class DissipationUniform(_UniformAlpha, Params):
    """Dissipation Model 1, Eq. (4.2) of the reference thesis: alpha ~ U(alpha_inf, alpha_sup).

    Attributes
    ----------
    alpha_inf : float [1]
        Lower bound of alpha, 0 <= alpha_inf < alpha_sup.
    alpha_sup : float [1]
        Upper bound of alpha, alpha_inf < alpha_sup < 1.

    Examples
    --------
    Table 5.1 uses [0.2, 0.7], Table 5.2 [0.4, 0.6], Table 5.3 [0.2, 0.6].
    """

    PREFIX = "DissipationUniform"

    alpha_inf: float = number(units="1", lo=0.0, hi=1.0, hi_open=True, doc="lower bound of alpha")
    alpha_sup: float = number(units="1", lo=0.0, hi=1.0, hi_open=True, doc="upper bound of alpha")

    def check(self) -> None:
        lo, hi = self.alpha_inf, self.alpha_sup
        if not lo < hi:
            raise ValueError(f"DissipationUniform: Eq. (4.2) needs 0 <= alpha_inf < alpha_sup < 1, got "
                             f"alpha_inf = {lo!r} >= alpha_sup = {hi!r}")

    def bounds(self, e0, theta0):
        """(alpha_inf, alpha_sup) for each impact [1] (constant here)."""
        shape = np.broadcast_shapes(np.shape(e0), np.shape(theta0))
        return np.full(shape, self.alpha_inf), np.full(shape, self.alpha_sup)

    _uses_theta = False

    def kernel_spec(self):
        """(:data:`~trajdb.impact.kernels.DISSIPATION_UNIFORM`, (alpha_inf, alpha_sup)) of the compiled
        kernel (:func:`trajdb.impact.kernels.dissipate`)."""
        return DISSIPATION_UNIFORM, np.array([float(self.alpha_inf), float(self.alpha_sup)])


@dataclass(frozen=True)
class DissipationEnergyAngle(_UniformAlpha, Params):
    """Dissipation Model 2, Eqs. (4.3)-(4.4) of the reference thesis.

    alpha ~ U(alpha_inf(e0, theta0), alpha_sup(e0, theta0)) with
    alpha_k = alpha0_k (1 - exp(-e0 / e_k)) sin(theta0), k in {inf, sup}
    (:func:`alpha_bound_energy_angle`): grazing, energetic impacts keep more
    energy than vertical or weak ones.

    Attributes
    ----------
    alpha0_inf : float [1]
        Asymptote of the lower bound, 0 < alpha0_inf < alpha0_sup.
    alpha0_sup : float [1]
        Asymptote of the upper bound, alpha0_inf < alpha0_sup <= 1 (so that
        alpha < 1, Eq. 4.1).
    e_inf : float [J]
        Energy scale of the lower bound, e_inf >= e_sup > 0.
    e_sup : float [J]
        Energy scale of the upper bound, 0 < e_sup <= e_inf.

    Notes
    -----
    Eq. (4.4), alpha0_inf < alpha0_sup and e_inf >= e_sup, all strictly
    positive, makes alpha_inf < alpha_sup for every e0 > 0 and 0 < theta0.
    At e0 = 0 or theta0 = 0 both bounds vanish and alpha = 0.

    Fig. 4.2 uses alpha0_inf = 0.3, alpha0_sup = 0.8, e_inf = e_sup = 1e-8 J;
    §5.2 (Fig. 5.18) uses alpha0_inf = 0.4, alpha0_sup = 0.9.
    """

    PREFIX = "DissipationEnergyAngle"

    alpha0_inf: float = _alpha0_field("lower")
    alpha0_sup: float = _alpha0_field("upper")
    e_inf: float = _scale_field("J", "lower")
    e_sup: float = _scale_field("J", "upper")

    def check(self) -> None:
        _check_model2_bounds(self, "e", "J")

    def bounds(self, e0, theta0):
        """(alpha_inf, alpha_sup) of Eq. (4.3) for each impact [1].

        Parameters
        ----------
        e0 : float or array [J]
        theta0 : float or array [degree]
            Impact angle from the vertical.
        """
        lo = alpha_bound_energy_angle(e0, theta0, self.alpha0_inf, self.e_inf)
        hi = alpha_bound_energy_angle(e0, theta0, self.alpha0_sup, self.e_sup)
        return np.broadcast_arrays(lo, hi)

    def mean_alpha(self, e0, theta0):
        """Mean of alpha, (alpha_inf + alpha_sup) / 2 [1].

        With e_inf = e_sup = e_bar this is
        (alpha0_inf + alpha0_sup) / 2 (1 - exp(-e0 / e_bar)) sin(theta0):
        Eq. (4.5) as printed in the thesis has a minus sign between the
        alpha0's, a misprint (the mean of U(a, b) is (a + b) / 2).
        """
        lo, hi = self.bounds(e0, theta0)
        return 0.5 * (lo + hi)


@dataclass(frozen=True)
class DissipationSpeedAngle(_UniformAlpha, Params):
    """Dissipation Model 2 in grain units: alpha ~ U(alpha_inf, alpha_sup) with
    alpha_k = alpha0_k (1 - exp(-V / V_k)) sin(theta0), V = v_I / sqrt(g d), k in {inf, sup}.

    The thesis's Model 2 (:class:`DissipationEnergyAngle`) with the impact
    energy in joules replaced by the impact speed in units of sqrt(g d), d the
    impactor's diameter, so that the model is the same for every grain size
    (module docstring).  ``ImpactModel`` computes V from the impact energy and
    diameter and passes it as ``v_star``.

    Attributes
    ----------
    alpha0_inf : float [1]
        Asymptote of the lower bound, 0 < alpha0_inf < alpha0_sup.
    alpha0_sup : float [1]
        Asymptote of the upper bound, alpha0_inf < alpha0_sup <= 1.
    v_inf : float [1]
        Speed scale of the lower bound (in units of sqrt(g d)), v_inf >= v_sup > 0.
    v_sup : float [1]
        Speed scale of the upper bound, 0 < v_sup <= v_inf.

    Notes
    -----
    The ordering conditions are those of Eq. (4.4) with e_k -> V_k; they make
    alpha_inf < alpha_sup for every V > 0 and theta0 > 0.  A 242 um grain
    hitting at 3 m/s has V = 62.
    """

    PREFIX = "DissipationSpeedAngle"

    alpha0_inf: float = _alpha0_field("lower")
    alpha0_sup: float = _alpha0_field("upper")
    v_inf: float = _scale_field("1", "lower")
    v_sup: float = _scale_field("1", "upper")

    needs_speed = True

    def check(self) -> None:
        _check_model2_bounds(self, "v", "1")

    def bounds(self, v_star, theta0):
        """(alpha_inf, alpha_sup) for each impact [1].

        Parameters
        ----------
        v_star : float or array [1]
            Impact speed in grain units, v_I / sqrt(g d).
        theta0 : float or array [degree]
            Impact angle from the vertical.
        """
        lo = alpha_bound_energy_angle(v_star, theta0, self.alpha0_inf, self.v_inf)
        hi = alpha_bound_energy_angle(v_star, theta0, self.alpha0_sup, self.v_sup)
        return np.broadcast_arrays(lo, hi)

    def dissipate(self, e0, theta0, rng: np.random.Generator, v_star=None) -> np.ndarray:
        """e0_post = alpha e0 [J] with the bounds at the impact speed ``v_star`` = v_I / sqrt(g d) [1]."""
        if v_star is None:
            raise ValueError("DissipationSpeedAngle.dissipate needs v_star = v_I / sqrt(g d) of every impact "
                             "(ImpactModel supplies it)")
        e0 = check_array("e0", e0, 0.0, math.inf, units="J")
        theta0 = check_array("theta0", theta0, 0.0, 90.0, units="degree")
        v_star = check_array("v_star", v_star, 0.0, math.inf, units="1")
        check_rng(rng)
        lo, hi = self.bounds(v_star, theta0)
        return _alpha(lo, hi, rng) * e0
