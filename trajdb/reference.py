"""An independent reference: Eq. (2.1) with scipy's ``solve_ivp``.

The right-hand side here is written again from the thesis equations in plain
Python (it does not call the numba kernels), so that comparing the kernels
with it checks the drag law, the wind profile and the integrators together.
Used by the tests, the benchmarks and (later) ``trajdb validate``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from trajdb.physics import DEFAULT_PHYSICS, Physics

__all__ = ["reference_impact"]


def _rhs_factory(d, ustar, z0, p: Physics):
    m = p.rho_sand * math.pi / 6.0 * d**3  # Eq. (2.2)
    area = math.pi * d * d / 8.0 * p.rho_air  # prefactor of Eq. (1.4)

    def rhs(t, y):
        z = y[2]
        u = ustar / p.kappa * math.log((z + z0) / z0) if z > 0 else 0.0  # Eq. (1.13)
        rx, ry, rz = u - y[3], -y[4], -y[5]
        speed = math.sqrt(rx * rx + ry * ry + rz * rz)
        if speed > 0 and p.rho_air > 0:
            re = speed * d / p.nu_air  # Eq. (1.5)
            cd = 24.0 / re * (1 + 0.15 * re**0.687) + 0.42 / (1 + 42500.0 / re**1.16)  # Eq. (1.6)
            f = area * cd * speed / m
        else:
            f = 0.0
        return [y[3], y[4], y[5], f * rx, f * ry, f * rz - p.g]

    return rhs, m


def _ground(t, y):
    return y[2]


_ground.terminal = True
_ground.direction = -1


def reference_impact(e1, theta1, phi1, d, ustar, z0, *, rtol=1e-11, atol=1e-14, t_max=20.0,
                     physics: Physics | None = None, method="DOP853"):
    """Impact state of each ejection by ``solve_ivp`` (DOP853, terminal event z = 0).

    Parameters are 1-D arrays (or scalars) in SI units and degrees.

    Returns
    -------
    dict of arrays: e0 [J], theta0, phi0 [degree], t_impact [s], x_impact,
    y_impact, hop_length [m], nfev.
    """
    p = physics or DEFAULT_PHYSICS
    args = np.broadcast_arrays(*(np.atleast_1d(np.asarray(a, float)) for a in
                                 (e1, theta1, phi1, d, ustar, z0)))
    n = args[0].size
    out = {k: np.full(n, np.nan) for k in ("e0", "theta0", "phi0", "t_impact", "x_impact", "y_impact",
                                            "hop_length", "nfev")}
    for i, (e, th, ph, dd, us, zz) in enumerate(zip(*(a.ravel() for a in args))):
        rhs, m = _rhs_factory(float(dd), float(us), float(zz), p)
        speed = math.sqrt(2 * e / m)
        th_r, ph_r = math.radians(th), math.radians(ph)
        y0 = [0.0, 0.0, 0.0, speed * math.cos(ph_r) * math.sin(th_r),
              speed * math.sin(ph_r) * math.sin(th_r), speed * math.cos(th_r)]
        sol = solve_ivp(rhs, (0.0, t_max), y0, method=method, rtol=rtol, atol=atol, events=_ground)
        out["nfev"][i] = sol.nfev
        if sol.status != 1 or len(sol.t_events[0]) == 0:
            continue
        yi = sol.y_events[0][0]
        vx, vy, vz = yi[3], yi[4], yi[5]
        out["e0"][i] = 0.5 * m * (vx * vx + vy * vy + vz * vz)
        out["theta0"][i] = math.degrees(math.atan2(math.hypot(vx, vy), abs(vz)))
        out["phi0"][i] = math.degrees(math.atan2(vy, vx))
        out["t_impact"][i] = sol.t_events[0][0]
        out["x_impact"][i] = yi[0]
        out["y_impact"][i] = yi[1]
        out["hop_length"][i] = math.hypot(yi[0], yi[1])
    return out
