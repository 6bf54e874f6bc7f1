"""The thesis's explicit Newmark scheme and the Table 2.2 time-step rule.

Scheme (Newmark 1959 with beta = 0, gamma = 1/2, as used in §2.1 of the
reference thesis), for x'' = a(x, x') with the velocity-dependent drag of
Eq. (2.1) handled by an explicit predictor:

    x_{n+1} = x_n + dt v_n + dt^2 / 2 a_n             (beta = 0)
    v*      = v_n + dt a_n                            (explicit predictor)
    a_{n+1} = a(x_{n+1}, v*)
    v_{n+1} = v_n + dt / 2 (a_n + a_{n+1})            (gamma = 1/2)

One evaluation of the acceleration per step; a_{n+1} is carried to the next
step.  Because v* - v_{n+1} = O(dt^2), the scheme is second-order accurate
in position and velocity (tested: halving dt divides the error by about 4),
and exact for a constant acceleration (the vacuum parabola).

The ground crossing z = 0 is located inside the last step: z(t) is the cubic
Hermite interpolant of (z_n, vz_n, z_{n+1}, vz_{n+1}) (exact for a parabola),
its root s (fraction of the step) found by bisection to machine precision;
x and y use the same interpolant, and the impact velocity is that of a
Newmark sub-step of length s dt from the start of the step.

The step and the crossing are in :mod:`trajdb.integrators.newmark_step`, the
one kernel module this integrator shares with Algorithm 1's box.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from numba import prange

from trajdb._jit import jit, jit_parallel, jit_serial_twin
from trajdb.integrators.newmark_step import hermite_apex, impact_in_step, newmark_step
from trajdb.params import Params, choice, number
from trajdb.physics import acceleration_kernel

__all__ = ["TimeStepRule", "THESIS_RULE", "newmark_batch", "newmark_batch_serial", "newmark_path"]

# Status codes shared by every integrator (meanings: trajdb.trajectory.STATUS_ATTRS).
LANDED = 0
NOT_LANDED = 1  # still airborne at t_max
STEP_FAILURE = 2  # still airborne after max_steps steps (before t_max)


# --------------------------------------------------------------------------
# Time-step rule (Table 2.2, Fig. 2.4)
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class TimeStepRule(Params):
    """Bilinear time step over (d, e1): Table 2.2 and Fig. 2.4 of the thesis.

    The thesis builds dt(d, e1) as "a finite linear element on rectangle"
    from the four corner values of Table 2.2.  Outside the rectangle the
    arguments are clamped to it.

    Attributes
    ----------
    d_min, d_max : float [m]
        Diameter edges of the rectangle (2e-4, 1e-3).
    e_min, e_max : float [J]
        Ejection-energy edges (1e-9, 1e-5).
    dt_dmin_emin, dt_dmin_emax, dt_dmax_emin, dt_dmax_emax : float [s]
        Corner time steps (1e-5, 1e-4, 1e-6, 1e-5).
    e_axis : {"linear", "log10"}
        Coordinate of the element along e1.  ``"linear"`` (default) is the
        bilinear element on the rectangle exactly as written: dt varies
        linearly in e1, so almost the whole Table 2.1 energy range (which is
        logarithmic) sits close to the e_min edge and gets the small steps.
        ``"log10"`` interpolates in log10(e1) instead, which spreads the four
        corners evenly over the decades of Table 2.1 and is about an order of
        magnitude cheaper for the same grid.
    """

    PREFIX = "TimeStepRule"

    d_min: float = number(2.0e-4, units="m", lo=0.0, lo_open=True, doc="smallest diameter of the rectangle")
    d_max: float = number(1.0e-3, units="m", lo="d_min", lo_open=True, doc="largest diameter of the rectangle")
    e_min: float = number(1.0e-9, units="J", lo=0.0, lo_open=True, doc="smallest energy of the rectangle")
    e_max: float = number(1.0e-5, units="J", lo="e_min", lo_open=True, doc="largest energy of the rectangle")
    dt_dmin_emin: float = number(1.0e-5, units="s", lo=0.0, lo_open=True, doc="time step at (d_min, e_min)")
    dt_dmin_emax: float = number(1.0e-4, units="s", lo=0.0, lo_open=True, doc="time step at (d_min, e_max)")
    dt_dmax_emin: float = number(1.0e-6, units="s", lo=0.0, lo_open=True, doc="time step at (d_max, e_min)")
    dt_dmax_emax: float = number(1.0e-5, units="s", lo=0.0, lo_open=True, doc="time step at (d_max, e_max)")
    e_axis: str = choice("linear", ("linear", "log10"), doc="coordinate of the element along e1")

    def __call__(self, d, e1):
        """Time step [s] for diameter ``d`` [m] and ejection energy ``e1`` [J]."""
        d = np.clip(np.asarray(d, dtype=float), self.d_min, self.d_max)
        e = np.clip(np.asarray(e1, dtype=float), self.e_min, self.e_max)
        u = (d - self.d_min) / (self.d_max - self.d_min)
        if self.e_axis == "linear":
            v = (e - self.e_min) / (self.e_max - self.e_min)
        else:
            v = (np.log10(e) - math.log10(self.e_min)) / (math.log10(self.e_max) - math.log10(self.e_min))
        return ((1 - u) * (1 - v) * self.dt_dmin_emin + (1 - u) * v * self.dt_dmin_emax
                + u * (1 - v) * self.dt_dmax_emin + u * v * self.dt_dmax_emax)

    def as_dict(self):
        return asdict(self)


THESIS_RULE = TimeStepRule()


# --------------------------------------------------------------------------
# One trajectory, a batch, a recorded path
# --------------------------------------------------------------------------

@jit
def unlanded(out, z_max, n_time, max_steps, n_max):
    """Fill ``out`` (9,) for a flight that did not land: NaN outputs but ``z_max``, the status (not landed
    within ``max_steps``, or a step failure) and ``n_max`` steps."""
    for k in range(7):
        out[k] = np.nan
    out[6] = z_max
    out[7] = NOT_LANDED if n_time <= max_steps else STEP_FAILURE
    out[8] = n_max


@jit
def newmark_one(x, y, z, vx, vy, vz, d, ustar, z0, wind, dt, kdrag, nu, kappa, g, t_max, max_steps, out):
    """Integrate one grain from (x, y, z, v) until it reaches z <= 0.

    Writes into ``out`` (length 9): t_impact, x, y, vx, vy, vz at impact,
    z_max, status, number of steps.  At most ``max_steps`` steps: a grain
    still airborne then gets status 2 (step cap) if t_max was not reached,
    status 1 (not landed within t_max) if it was.
    """
    ax, ay, az = acceleration_kernel(z, vx, vy, vz, ustar, z0, wind, kdrag, d, nu, kappa, g)
    z_max = z
    n_time = math.ceil(t_max / dt)
    n_max = int(min(n_time, max_steps))
    for n in range(n_max):
        x1, y1, z1, vx1, vy1, vz1, ax1, ay1, az1 = newmark_step(
            x, y, z, vx, vy, vz, ax, ay, az, dt, d, ustar, z0, wind, kdrag, nu, kappa, g)
        if vz > 0.0 and vz1 <= 0.0:
            z_max = max(z_max, hermite_apex(z, vz, z1, vz1, dt))
        if z1 <= 0.0:
            s, out[1], out[2], out[3], out[4], out[5] = impact_in_step(
                x, y, z, vx, vy, vz, ax, ay, az, x1, y1, vx1, vy1, z1, vz1, dt,
                d, ustar, z0, wind, kdrag, nu, kappa, g)
            out[0] = (n + s) * dt
            out[6] = max(z_max, z)
            out[7] = LANDED
            out[8] = n + 1
            return
        x, y, z, vx, vy, vz, ax, ay, az = x1, y1, z1, vx1, vy1, vz1, ax1, ay1, az1
        if z > z_max:
            z_max = z
    unlanded(out, z_max, n_time, max_steps, n_max)


def _batch(state, d, ustar, z0, wind, dt, kdrag, nu, kappa, g, t_max, max_steps):
    n = state.shape[0]
    out = np.empty((n, 9))
    for i in prange(n):
        newmark_one(state[i, 0], state[i, 1], state[i, 2], state[i, 3], state[i, 4], state[i, 5],
                    d[i], ustar[i], z0[i], wind, dt[i], kdrag[i], nu, kappa, g, t_max, max_steps, out[i])
    return out


#: Parallel batch over trajectories (all cores).  ``state`` is (n, 6):
#: x, y, z, vx, vy, vz; the others are length-n arrays; returns (n, 9).
newmark_batch = jit_parallel(_batch)
#: The same, serial: for use inside dask tasks, which parallelise themselves.
newmark_batch_serial = jit_serial_twin(_batch)

#: Most points a recorded path may hold (about 0.2 GB).
PATH_CAP = 1 << 22


@jit
def newmark_path(x, y, z, vx, vy, vz, d, ustar, z0, wind, dt, kdrag, nu, kappa, g, t_max):
    """Every step of one trajectory up to and including the impact point.

    Returns an array (n_points, 7): t, x, y, z, vx, vy, vz.
    """
    n_max = min(int(math.ceil(t_max / dt)), PATH_CAP - 2)
    rec = np.empty((n_max + 2, 7))
    rec[0] = (0.0, x, y, z, vx, vy, vz)
    ax, ay, az = acceleration_kernel(z, vx, vy, vz, ustar, z0, wind, kdrag, d, nu, kappa, g)
    for n in range(n_max):
        x1, y1, z1, vx1, vy1, vz1, ax1, ay1, az1 = newmark_step(
            x, y, z, vx, vy, vz, ax, ay, az, dt, d, ustar, z0, wind, kdrag, nu, kappa, g)
        if z1 <= 0.0:
            s, xi, yi, vxi, vyi, vzi = impact_in_step(
                x, y, z, vx, vy, vz, ax, ay, az, x1, y1, vx1, vy1, z1, vz1, dt,
                d, ustar, z0, wind, kdrag, nu, kappa, g)
            rec[n + 1] = ((n + s) * dt, xi, yi, 0.0, vxi, vyi, vzi)
            return rec[: n + 2].copy()
        x, y, z, vx, vy, vz, ax, ay, az = x1, y1, z1, vx1, vy1, vz1, ax1, ay1, az1
        rec[n + 1] = ((n + 1) * dt, x, y, z, vx, vy, vz)
    return rec[: n_max + 1].copy()
