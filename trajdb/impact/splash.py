"""An empirical splash function: the natural-sand impact experiment of You-Xing et al. (2019).

The fits reported in §1.3.3 of the reference thesis, Eqs. (1.8)-(1.12),
give the distributions of the rebound angle, the restitution coefficient,
the number of ejecta and their angle and speed, as functions of the impact
speed V_i [m s-1] and the impact angle theta_i [degree] **measured from the
horizontal**.  :class:`SplashYouXing2019` wraps them behind the same
``.impact(e0, theta0, phi0, rng, d0=None) -> ImpactResult`` face as
:class:`~trajdb.impact.model.ImpactModel`, converting from the thesis's
conventions (energies, theta from the vertical) and back.

The fits describe 1024 impacts of natural sand with 2.6 <= V_i <= 6.6 m/s and
21 <= theta_i <= 48 degree (Figs. 1.11-1.12); outside that range they are
extrapolations, and some of their standard deviations turn negative
(e.g. Eq. 1.8 beyond V_i = 18.4 m/s), see ``sigma_min``.  Unlike the
thesis's models, this splash function is not built on energy conservation:
the leaving grains may carry more energy than the impactor brought.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from trajdb.beds import DiracDiameter
from trajdb.impact.model import ImpactResult, empty_result, splash_inputs, to_thesis_angles
from trajdb.params import Params, interval, number, part
from trajdb.physics import DEFAULT_PHYSICS, Physics, particle_mass

__all__ = [
    "SplashYouXing2019",
    "rebound_angle_params_youxing2019",
    "restitution_params_youxing2019",
    "n_ejecta_params_youxing2019",
    "ejection_angle_params_youxing2019",
    "ejection_speed_params_youxing2019",
]

logger = logging.getLogger(__name__)

#: Ranges of the impact experiment behind Eqs. (1.8)-(1.12) (Fig. 1.11-a, 1.12-a).
EXPERIMENT_SPEED_RANGE = (2.6, 6.6)  # m/s, group means
EXPERIMENT_ANGLE_RANGE = (21.2, 47.5)  # degree from the horizontal, group means


def rebound_angle_params_youxing2019(v_i, theta_i):
    """(mu, sigma) of ln theta_r [ln degree], Eq. (1.8) (You-Xing et al. 2019, via the reference thesis).

    theta_r is lognormal with mu = 2.92 - 0.034 V_i + 0.02 theta_i and
    sigma = 0.9 - 0.049 V_i.

    Parameters
    ----------
    v_i : float or array [m s-1]
        Impact speed.
    theta_i : float or array [degree]
        Impact angle from the horizontal.
    """
    v_i = np.asarray(v_i, float)
    theta_i = np.asarray(theta_i, float)
    return 2.92 - 0.034 * v_i + 0.02 * theta_i, 0.9 - 0.049 * v_i


def restitution_params_youxing2019(v_i, theta_i):
    """(mu, sigma) of the restitution coefficient e = V_r / V_i [1], Eq. (1.9).

    e is normal with mu = 0.62 + 0.0084 V_i - 0.63 sin(theta_i) and
    sigma = 0.19 - 0.0035 V_i - 2.96e-5 theta_i^2 (theta_i in degree).
    """
    v_i = np.asarray(v_i, float)
    theta_i = np.asarray(theta_i, float)
    return (0.62 + 0.0084 * v_i - 0.63 * np.sin(np.deg2rad(theta_i)),
            0.19 - 0.0035 * v_i - 2.96e-5 * theta_i**2)


def n_ejecta_params_youxing2019(v_i, theta_i):
    """(mu, sigma) of ln n, n the number of ejecta (rebound excluded) [1], Eq. (1.10).

    n is lognormal with mu = -0.3 + 1.35 ln V_i - 0.01 theta_i and sigma = 0.55.
    """
    v_i = np.asarray(v_i, float)
    theta_i = np.asarray(theta_i, float)
    return -0.3 + 1.35 * np.log(v_i) - 0.01 * theta_i, np.full(np.broadcast(v_i, theta_i).shape, 0.55)


def ejection_angle_params_youxing2019(v_i, theta_i):
    """(mu, sigma) of ln theta_ej [ln degree], Eq. (1.11): mu = 3.94, sigma = 0.64 (no dependence)."""
    shape = np.broadcast(np.asarray(v_i), np.asarray(theta_i)).shape
    return np.full(shape, 3.94), np.full(shape, 0.64)


def ejection_speed_params_youxing2019(v_i, theta_i):
    """(mu, sigma) of ln V_ej [ln (m s-1)], Eq. (1.12).

    V_ej is lognormal with mu = -1.67 + 0.082 V_i - 0.003 theta_i and
    sigma = 0.616 (printed with units m^2/s^2 in the thesis; the sigma of a
    logarithm is dimensionless).
    """
    v_i = np.asarray(v_i, float)
    theta_i = np.asarray(theta_i, float)
    return -1.67 + 0.082 * v_i - 0.003 * theta_i, np.full(np.broadcast(v_i, theta_i).shape, 0.616)


def _lognormal_angle(mu, sigma, rng):
    """Lognormal angles from the horizontal [degree], truncated to (0, 180) by rejection."""
    a = np.exp(mu + sigma * rng.standard_normal(mu.shape))
    bad = a >= 180.0
    while bad.any():  # P(a >= 180) is a few per cent at most: a couple of rounds
        idx = np.flatnonzero(bad)
        a[idx] = np.exp(mu[idx] + sigma[idx] * rng.standard_normal(idx.size))
        bad[idx] = a[idx] >= 180.0
    return a


@dataclass(frozen=True)
class SplashYouXing2019(Params):
    """The empirical splash function of You-Xing et al. (2019), Eqs. (1.8)-(1.12) of the reference thesis.

    For an impact of energy e0, angle theta0 from the vertical and diameter d0:
    V_i = sqrt(2 e0 / m(d0)) (Eq. 2.2 for m) and theta_i = 90 - theta0.  Then

    * rebound: e ~ N(mu, sigma) of Eq. (1.9), V_r = e V_i, energy
      m(d0) V_r^2 / 2; angle theta_r from the horizontal, lognormal, Eq. (1.8);
      in the impact's vertical plane (phi1 = phi0).  If e <= 0 the impactor
      stays in the bed (no rebound).
    * ejecta: n = rint(lognormal of Eq. 1.10) grains (rebound excluded), each
      with a diameter from the bed, a speed V_ej lognormal (Eq. 1.12) and an
      angle theta_ej lognormal (Eq. 1.11) from the horizontal, in the plane
      phi0 + U(phi_spread).

    Angles from the horizontal are drawn truncated to (0, 180) degree; those
    beyond 90 degree are backward motion (theta1 = angle - 90, phi1 + 180).

    Attributes
    ----------
    diameters : DiameterDistribution
        The bed's diameter distribution (ejecta, and the impactor when ``d0``
        is not given).  Default: 5e-4 m, Dirac.
    physics : Physics
        For the grain mass, Eq. (2.2).
    phi_spread : (float, float) [degree]
        Horizontal spread of the ejecta's planes around phi0 (the experiment is
        two-dimensional and says nothing about it), within [-90, 90].  Default
        (-30, 30), the range of Eq. (4.7).  (0, 0) keeps every grain in the
        impact's plane.
    e_min : float [J]
        Grains (rebound included) with less energy are dropped, as e_min does in
        the thesis's ejection models.  Default 0: keep every grain.
    sigma_min : float [1]
        Floor for the fitted standard deviations of Eqs. (1.8) and (1.9), which
        turn negative far outside the experiment; impacts that reach it are
        counted in a logged warning.  Default 0.01.

    Notes
    -----
    The number of ejecta of Eq. (1.10) is a continuous lognormal fit; it is
    rounded to the nearest integer here (so draws below 0.5 give no ejecta).
    """

    PREFIX = "SplashYouXing2019"

    diameters: object = part(doc="the bed's diameter distribution", factory=DiracDiameter, method="sample",
                             must="have a sample(n, rng) method")
    physics: Physics = part(DEFAULT_PHYSICS, doc="for the grain mass, Eq. (2.2)", isa=Physics,
                            must="be a trajdb.physics.Physics")
    phi_spread: tuple[float, float] = interval((-30.0, 30.0), units="degree", lo=-90.0, hi=90.0,
                                               doc="spread of the ejecta's planes around phi0")
    e_min: float = number(0.0, units="J", lo=0.0, doc="grains with less energy are dropped")
    sigma_min: float = number(0.01, units="1", lo=0.0, lo_open=True, doc="floor of the fitted standard deviations")

    def _floor_sigma(self, name, sigma):
        low = sigma < self.sigma_min
        if low.any():
            logger.warning("SplashYouXing2019: sigma of %s below sigma_min = %g for %d of %d impacts "
                           "(far outside the experiment's range); raised to sigma_min",
                           name, self.sigma_min, int(low.sum()), low.size)
            sigma = np.where(low, self.sigma_min, sigma)
        return sigma

    def kernel_spec(self):
        """None: no compiled kernel (see :mod:`trajdb.impact.kernels`); simulators call :meth:`impact`."""
        return None

    def impact(self, e0, theta0, phi0, rng: np.random.Generator, d0=None) -> ImpactResult:
        """Rebound and ejecta of many impacts, Eqs. (1.8)-(1.12).

        Parameters
        ----------
        e0 : float or array [J]
            Impact energy, >= 0.
        theta0 : float or array [degree]
            Impact angle from the vertical, in [0, 90].
        phi0 : float or array [degree]
            Impact direction from the wind direction.
        rng : numpy.random.Generator
        d0 : float or array [m], optional
            Impactor diameter; drawn from the bed's distribution if omitted.

        Returns
        -------
        ImpactResult
            ``e_post`` is NaN (there is no dissipation stage).
        """
        e0, theta0, phi0, d0, m0, v_i = splash_inputs(self, e0, theta0, phi0, rng, d0)
        n = e0.size
        theta_i = 90.0 - theta0
        outside = ((v_i < EXPERIMENT_SPEED_RANGE[0]) | (v_i > EXPERIMENT_SPEED_RANGE[1])
                   | (theta_i < EXPERIMENT_ANGLE_RANGE[0]) | (theta_i > EXPERIMENT_ANGLE_RANGE[1]))
        if outside.any():
            logger.debug("SplashYouXing2019: %d of %d impacts outside the experiment's range", int(outside.sum()), n)

        # Rebound, Eqs. (1.8)-(1.9).
        mu_e, s_e = restitution_params_youxing2019(v_i, theta_i)
        s_e = self._floor_sigma("the restitution coefficient (Eq. 1.9)", s_e)
        e_rest = mu_e + s_e * rng.standard_normal(n)
        mu_r, s_r = rebound_angle_params_youxing2019(v_i, theta_i)
        s_r = self._floor_sigma("the rebound angle (Eq. 1.8)", s_r)
        ang_r = _lognormal_angle(mu_r, s_r, rng)
        e_reb = 0.5 * m0 * (np.maximum(e_rest, 0.0) * v_i) ** 2
        has_reb = (e_rest > 0) & (e_reb >= self.e_min) & (e_reb > 0)

        # Ejecta, Eqs. (1.10)-(1.12).
        mu_n, s_n = n_ejecta_params_youxing2019(v_i, theta_i)
        with np.errstate(over="ignore"):
            n_ej = np.rint(np.exp(mu_n + s_n * rng.standard_normal(n)))
        n_ej = np.minimum(n_ej, 1e7).astype(np.int64)
        par_ej = np.repeat(np.arange(n, dtype=np.int64), n_ej)
        k = par_ej.size
        d_ej = np.asarray(self.diameters.sample(k, rng), float)
        mu_v, s_v = ejection_speed_params_youxing2019(v_i[par_ej], theta_i[par_ej])
        v_ej = np.exp(mu_v + s_v * rng.standard_normal(k))
        e_ej = 0.5 * particle_mass(d_ej, self.physics) * v_ej**2
        mu_a, s_a = ejection_angle_params_youxing2019(v_i[par_ej], theta_i[par_ej])
        ang_ej = _lognormal_angle(mu_a, s_a, rng)
        plane = phi0[par_ej] + rng.uniform(self.phi_spread[0], self.phi_spread[1], k)
        keep = e_ej >= self.e_min

        # Assemble: per impact, the rebound (if any) then its ejecta.
        reb_idx = np.flatnonzero(has_reb)
        parent = np.concatenate([reb_idx, par_ej[keep]])
        flag = np.concatenate([np.ones(reb_idx.size, bool), np.zeros(int(keep.sum()), bool)])
        if parent.size == 0:
            return empty_result(n, np.full(n, np.nan))
        th_r, ph_r = to_thesis_angles(ang_r[reb_idx], phi0[reb_idx])
        th_e, ph_e = to_thesis_angles(ang_ej[keep], plane[keep])
        e1 = np.concatenate([e_reb[reb_idx], e_ej[keep]])
        theta1 = np.concatenate([th_r, th_e])
        phi1 = np.concatenate([ph_r, ph_e])
        d = np.concatenate([d0[reb_idx], d_ej[keep]])
        order = np.lexsort((~flag, parent))  # by impact, rebound first
        return ImpactResult(e1[order], theta1[order], phi1[order], d[order], parent[order].astype(np.int64),
                            flag[order], n, np.full(n, np.nan))

