"""Whole Newmark flights in a turbulent wind: the Langevin fluctuations of :mod:`trajdb.turbulence`.

The flights of :mod:`trajdb.integrators.newmark` with the fluid velocity seen
U(z) + u', w' in the drag.  Each step is the shared step
(:func:`~trajdb.integrators.newmark_step.newmark_step_seen`: the position
update, the exact Ornstein-Uhlenbeck update of the grain's normalised
fluctuations, one normal pair, then the drag in the fluid velocity seen; the
same two halves that Algorithm 1 runs a block of grains at a time) and, at the
end, the shared crossing of the bed.  A flight starts with a fresh
stationary draw.  The grains are flown one after another, in order, each
drawing from the Generator (``nd(st)``) as it flies: a grain's numbers
depend on the seed and on the grains before it, never on threads (the loop
is serial).
"""

from __future__ import annotations

import math

import numpy as np

from trajdb._jit import jit
from trajdb.integrators.newmark import LANDED, PATH_CAP, unlanded
from trajdb.integrators.newmark_step import hermite_apex, impact_in_step_seen, newmark_step_seen, start_seen
from trajdb.physics import wind_state_kernel
from trajdb.turbulence import fluctuation_seen, normal_pair

__all__ = ["newmark_one_turb", "newmark_batch_turb", "newmark_batch_turb_streams", "newmark_path_turb"]


@jit
def _seen(au, aw, z, ustar, z0, kappa, wind, tp):
    return fluctuation_seen(au, aw, wind_state_kernel(z, ustar, z0, kappa, wind)[1], tp)


@jit
def _start(z, vx, vy, vz, d, ustar, z0, wind, kdrag, nu, kappa, g, tp, nd, st):
    """A fresh stationary draw (au, aw) and the acceleration of the start state."""
    au, aw = normal_pair(nd, st)
    ax, ay, az = start_seen(au, aw, z, vx, vy, vz, d, ustar, z0, wind, kdrag, nu, kappa, g, tp)
    return au, aw, ax, ay, az


@jit
def newmark_one_turb(x, y, z, vx, vy, vz, d, ustar, z0, wind, dt, kdrag, nu, kappa, g, t_max, max_steps, tp,
                     nd, st, out):
    """:func:`trajdb.integrators.newmark.newmark_one` with turbulent fluctuations (``out`` the same 9 fields)."""
    au, aw, ax, ay, az = _start(z, vx, vy, vz, d, ustar, z0, wind, kdrag, nu, kappa, g, tp, nd, st)
    z_max = z
    n_time = math.ceil(t_max / dt)
    n_max = int(min(n_time, max_steps))
    for n in range(n_max):
        xu, xw = normal_pair(nd, st)
        x1, y1, z1, vx1, vy1, vz1, ax1, ay1, az1, au1, aw1 = newmark_step_seen(
            x, y, z, vx, vy, vz, ax, ay, az, au, aw, dt, tp, xu, xw, d, ustar, z0, wind, kdrag, nu, kappa, g)
        if vz > 0.0 and vz1 <= 0.0:
            z_max = max(z_max, hermite_apex(z, vz, z1, vz1, dt))
        if z1 <= 0.0:
            s, out[1], out[2], out[3], out[4], out[5] = impact_in_step_seen(
                x, y, z, vx, vy, vz, ax, ay, az, x1, y1, vx1, vy1, z1, vz1, dt, au1, aw1, tp,
                d, ustar, z0, wind, kdrag, nu, kappa, g)
            out[0] = (n + s) * dt
            out[6] = max(z_max, z)
            out[7] = LANDED
            out[8] = n + 1
            return
        x, y, z, vx, vy, vz, ax, ay, az, au, aw = x1, y1, z1, vx1, vy1, vz1, ax1, ay1, az1, au1, aw1
        if z > z_max:
            z_max = z
    unlanded(out, z_max, n_time, max_steps, n_max)


@jit
def newmark_batch_turb(state, d, ustar, z0, wind, dt, kdrag, nu, kappa, g, t_max, max_steps, tp, nd, st):
    """The flights of ``state`` (n, 6) one after another, in order; returns (n, 9) as ``newmark_batch``."""
    n = state.shape[0]
    out = np.empty((n, 9))
    for i in range(n):
        newmark_one_turb(state[i, 0], state[i, 1], state[i, 2], state[i, 3], state[i, 4], state[i, 5],
                         d[i], ustar[i], z0[i], wind, dt[i], kdrag[i], nu, kappa, g, t_max, max_steps, tp,
                         nd, st, out[i])
    return out


@jit
def newmark_path_turb(x, y, z, vx, vy, vz, d, ustar, z0, wind, dt, kdrag, nu, kappa, g, t_max, tp, nd, st,
                      stop_at_bed):
    """Every step of one flight in a turbulent wind: (n_points, 9) = t, x, y, z, vx, vy, vz, u', w'.

    u', w' [m s-1] are the fluctuations of the fluid velocity seen at each point.  With ``stop_at_bed``
    the path ends at the crossing of the bed (as :func:`trajdb.integrators.newmark.newmark_path`);
    without, it runs to t_max through any height (for the statistics of the velocity seen).
    """
    n_max = min(int(math.ceil(t_max / dt)), PATH_CAP - 2)
    rec = np.empty((n_max + 2, 9))
    au, aw, ax, ay, az = _start(z, vx, vy, vz, d, ustar, z0, wind, kdrag, nu, kappa, g, tp, nd, st)
    up, wp = _seen(au, aw, z, ustar, z0, kappa, wind, tp)
    rec[0] = (0.0, x, y, z, vx, vy, vz, up, wp)
    for n in range(n_max):
        xu, xw = normal_pair(nd, st)
        x1, y1, z1, vx1, vy1, vz1, ax1, ay1, az1, au1, aw1 = newmark_step_seen(
            x, y, z, vx, vy, vz, ax, ay, az, au, aw, dt, tp, xu, xw, d, ustar, z0, wind, kdrag, nu, kappa, g)
        if stop_at_bed and z1 <= 0.0:
            s, xi, yi, vxi, vyi, vzi = impact_in_step_seen(
                x, y, z, vx, vy, vz, ax, ay, az, x1, y1, vx1, vy1, z1, vz1, dt, au1, aw1, tp,
                d, ustar, z0, wind, kdrag, nu, kappa, g)
            up, wp = _seen(au1, aw1, 0.0, ustar, z0, kappa, wind, tp)
            rec[n + 1] = ((n + s) * dt, xi, yi, 0.0, vxi, vyi, vzi, up, wp)
            return rec[: n + 2].copy()
        x, y, z, vx, vy, vz, ax, ay, az, au, aw = x1, y1, z1, vx1, vy1, vz1, ax1, ay1, az1, au1, aw1
        up, wp = _seen(au, aw, z, ustar, z0, kappa, wind, tp)
        rec[n + 1] = ((n + 1) * dt, x, y, z, vx, vy, vz, up, wp)
    return rec[: n_max + 1].copy()


@jit
def newmark_batch_turb_streams(state, d, ustar, z0, wind, dt, kdrag, nu, kappa, g, t_max, max_steps, tp, nd,
                               streams):
    """:func:`newmark_batch_turb` with a stream of its own per flight: flight i draws from the bit generator
    whose state is at address ``streams[i]`` (``nd`` the next-double function all of them share:
    :func:`trajdb.impact.kernels.rng_pointers`).  The flights of one stream, in order, draw exactly what
    :func:`newmark_batch_turb` gives them with that stream alone (the flights of many Generators in one call)."""
    n = state.shape[0]
    out = np.empty((n, 9))
    for i in range(n):
        newmark_one_turb(state[i, 0], state[i, 1], state[i, 2], state[i, 3], state[i, 4], state[i, 5],
                         d[i], ustar[i], z0[i], wind, dt[i], kdrag[i], nu, kappa, g, t_max, max_steps, tp,
                         nd, streams[i], out[i])
    return out
