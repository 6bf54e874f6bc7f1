"""Ejection and impact states: (e, theta, phi) <-> velocity, Eqs. (2.3)-(2.4).

Angles are in degrees here (a public boundary): theta from the vertical,
phi from the wind direction (x axis), positive towards +y.
"""

from __future__ import annotations

import numpy as np

__all__ = ["ejection_velocity", "impact_state"]


def ejection_velocity(e1, theta1, phi1, m):
    """Ejection velocity from energy and angles, Eq. (2.3).

    Parameters
    ----------
    e1 : float or array [J]
        Ejection kinetic energy.
    theta1 : float or array [degree]
        Angle from the vertical.
    phi1 : float or array [degree]
        Angle from the wind direction.
    m : float or array [kg]
        Grain mass, Eq. (2.2).

    Returns
    -------
    vx, vy, vz : arrays [m s-1]
    """
    speed = np.sqrt(2.0 * np.asarray(e1, float) / np.asarray(m, float))
    th = np.deg2rad(theta1)
    ph = np.deg2rad(phi1)
    return speed * np.cos(ph) * np.sin(th), speed * np.sin(ph) * np.sin(th), speed * np.cos(th)


def impact_state(vx, vy, vz, m):
    """Impact energy and angles from the impact velocity, Eq. (2.4).

    theta0 = atan2(sqrt(vx^2 + vy^2), |vz|) in [0, 90] degrees and
    phi0 = atan2(vy, vx) in (-180, 180] degrees (atan2 rather than the
    arctan of Eq. 2.4, so that grains moving against the wind keep their
    quadrant).

    Returns
    -------
    e0 [J], theta0 [degree], phi0 [degree]
    """
    vx = np.asarray(vx, float)
    vy = np.asarray(vy, float)
    vz = np.asarray(vz, float)
    e0 = 0.5 * np.asarray(m, float) * (vx * vx + vy * vy + vz * vz)
    theta0 = np.rad2deg(np.arctan2(np.hypot(vx, vy), np.abs(vz)))
    phi0 = np.rad2deg(np.arctan2(vy, vx))
    phi0 = np.where(phi0 <= -180.0, phi0 + 360.0, phi0)
    return e0, theta0, phi0
