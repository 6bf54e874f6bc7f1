"""Adaptive Dormand-Prince 5(4) integration of Eq. (2.1) with event location.

An embedded explicit Runge-Kutta pair (Dormand & Prince 1980, the 5(4) pair
with first-same-as-last stage, as in MATLAB's ode45 and scipy's RK45) with
the standard error-per-step controller: the scaled RMS of the embedded error
estimate, with weights ``atol + rtol max(|y_n|, |y_{n+1}|)``, is kept below 1.

Events.  After each accepted step the kernel checks whether the grain went
below the bed (z <= 0) or passed its apex (vz from + to -).  The crossing is
first estimated from the 4th-order dense output of the pair (Shampine 1986,
the interpolant of scipy's RK45), then refined by Newton iteration on the
step length: a fresh RK step of length h* from the last accepted state, with
h* <- h* - z(h*) / vz(h*) (for the apex, vz / az).  The impact state is thus
as accurate as any accepted step, not limited by the interpolant.

The state is y = (x, y, z, vx, vy, vz); the right-hand side is
:func:`trajdb.physics.acceleration_kernel`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from trajdb._jit import jit, jit_parallel, jit_serial_twin
from trajdb.physics import acceleration_kernel

__all__ = ["adaptive_batch", "adaptive_batch_serial", "adaptive_path", "DEFAULT_RTOL", "DEFAULT_ATOL"]

LANDED = 0
NOT_LANDED = 1
STEP_FAILURE = 2  # step size underflow or too many steps

#: Default relative tolerance (error per step).  Chosen so that the impact
#: state agrees with DOP853 at rtol 1e-11 to ~1e-9 relative (see benchmarks).
DEFAULT_RTOL = 1e-10
#: Default absolute tolerance [m and m s-1].
DEFAULT_ATOL = 1e-13

# Dormand-Prince 5(4) tableau, exact fractions (Dormand & Prince 1980).
_C = np.array([0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0])
_A = np.array([
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [1 / 5, 0.0, 0.0, 0.0, 0.0, 0.0],
    [3 / 40, 9 / 40, 0.0, 0.0, 0.0, 0.0],
    [44 / 45, -56 / 15, 32 / 9, 0.0, 0.0, 0.0],
    [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0.0, 0.0],
    [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656, 0.0],
    [35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84],
])
_B = np.array([35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84, 0.0])
# Difference between the 5th- and 4th-order weights.
_E = np.array([71 / 57600, 0.0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40])
# Dense output (Shampine 1986): y(t + th h) = y + h sum_j K_j sum_k P[j, k] th^(k+1).
_P = np.array([
    [1.0, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432],
    [0.0, 0.0, 0.0, 0.0],
    [0.0, 131558114200 / 32700410799, -68118460800 / 10900136933, 87487479700 / 32700410799],
    [0.0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072],
    [0.0, 127303824393 / 49829197408, -318862633887 / 49829197408, 701980252875 / 199316789632],
    [0.0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844],
    [0.0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423],
])


@jit
def _rhs(y, f, ustar, z0, wind, kdrag, d, nu, kappa, g):
    f[0] = y[3]
    f[1] = y[4]
    f[2] = y[5]
    f[3], f[4], f[5] = acceleration_kernel(y[2], y[3], y[4], y[5], ustar, z0, wind, kdrag, d, nu, kappa, g)


@jit
def _step(y, h, K, ynew, tmp, ustar, z0, wind, kdrag, d, nu, kappa, g):
    """One DP5 step of length h from y, with K[0] = f(y) given.

    Fills K[1..6] (K[6] = f(ynew), first-same-as-last) and ynew.
    """
    for s in range(1, 7):
        for i in range(6):
            acc = 0.0
            for j in range(s):
                acc += _A[s, j] * K[j, i]
            tmp[i] = y[i] + h * acc
        if s < 6:
            _rhs(tmp, K[s], ustar, z0, wind, kdrag, d, nu, kappa, g)
    for i in range(6):
        ynew[i] = tmp[i]  # stage 7 argument is the 5th-order solution (row 7 of A = B)
    _rhs(ynew, K[6], ustar, z0, wind, kdrag, d, nu, kappa, g)


@jit
def _error_norm(y, ynew, K, h, rtol, atol):
    acc = 0.0
    for i in range(6):
        e = 0.0
        for j in range(7):
            e += _E[j] * K[j, i]
        sc = atol + rtol * max(abs(y[i]), abs(ynew[i]))
        r = h * e / sc
        acc += r * r
    return math.sqrt(acc / 6.0)


@jit
def _dense(y, K, h, theta, i):
    """Component i of the dense-output interpolant at fraction theta of the step."""
    acc = 0.0
    th = theta
    for k in range(4):
        q = 0.0
        for j in range(7):
            q += K[j, i] * _P[j, k]
        acc += q * th
        th *= theta
    return y[i] + h * acc


@jit
def _dense_root(y, K, h, i, lo_val_positive):
    """Fraction theta in (0, 1] where dense component i crosses zero downwards."""
    lo = 0.0
    hi = 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        v = _dense(y, K, h, mid, i)
        if v > 0.0:
            lo = mid
        else:
            hi = mid
    return hi


@jit
def _refine(y, K0, h_guess, h_full, comp, K, ynew, tmp, ustar, z0, wind, kdrag, d, nu, kappa, g):
    """Newton on the step length so that component ``comp`` of ynew is 0.

    ``comp`` is 2 (z, derivative vz) or 5 (vz, derivative az).  K[0] must be
    f(y).  Leaves ynew = state at the crossing and returns its step length.
    """
    h = h_guess
    for _ in range(8):
        for i in range(6):
            K[0, i] = K0[i]
        _step(y, h, K, ynew, tmp, ustar, z0, wind, kdrag, d, nu, kappa, g)
        deriv = K[6, comp]
        if deriv == 0.0:
            break
        dh = -ynew[comp] / deriv
        h_new = h + dh
        if not (0.0 < h_new <= h_full * (1.0 + 1e-12)):
            break
        h = h_new
        if abs(dh) <= 1e-15 * h + 1e-300:
            break
    for i in range(6):
        K[0, i] = K0[i]
    _step(y, h, K, ynew, tmp, ustar, z0, wind, kdrag, d, nu, kappa, g)
    return h


@jit
def _initial_step(y, f0, rtol, atol, ustar, z0, wind, kdrag, d, nu, kappa, g):
    """Hairer, Norsett & Wanner (1993) II.4 starting step for order 5."""
    tmp = np.empty(6)
    f1 = np.empty(6)
    d0 = 0.0
    d1 = 0.0
    for i in range(6):
        sc = atol + abs(y[i]) * rtol
        d0 += (y[i] / sc) ** 2
        d1 += (f0[i] / sc) ** 2
    d0 = math.sqrt(d0 / 6)
    d1 = math.sqrt(d1 / 6)
    h0 = 1e-6 if (d0 < 1e-5 or d1 < 1e-5) else 0.01 * d0 / d1
    for i in range(6):
        tmp[i] = y[i] + h0 * f0[i]
    _rhs(tmp, f1, ustar, z0, wind, kdrag, d, nu, kappa, g)
    d2 = 0.0
    for i in range(6):
        sc = atol + abs(y[i]) * rtol
        d2 += ((f1[i] - f0[i]) / sc) ** 2
    d2 = math.sqrt(d2 / 6) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / 5.0)
    return min(100.0 * h0, h1)


@jit
def adaptive_one(x, y0, z, vx, vy, vz, d, ustar, z0, wind, kdrag, nu, kappa, g, t_max, rtol, atol,
                 max_steps, out, rec):
    """Integrate one grain until z <= 0.  Same ``out`` layout as Newmark's.

    If ``rec`` has rows, accepted step points (t, x, y, z, vx, vy, vz) are
    written into it (at most its length); returns the number written.
    """
    y = np.empty(6)
    ynew = np.empty(6)
    tmp = np.empty(6)
    K = np.empty((7, 6))
    K0 = np.empty(6)
    ev = np.empty(6)
    y[0] = x
    y[1] = y0
    y[2] = z
    y[3] = vx
    y[4] = vy
    y[5] = vz
    _rhs(y, K[0], ustar, z0, wind, kdrag, d, nu, kappa, g)
    h = _initial_step(y, K[0], rtol, atol, ustar, z0, wind, kdrag, d, nu, kappa, g)
    t = 0.0
    z_max = z
    n_rec = 0
    if rec.shape[0] > 0:
        rec[0, 0] = 0.0
        rec[0, 1:] = y
        n_rec = 1
    nsteps = 0
    status = NOT_LANDED
    while t < t_max:
        if nsteps >= max_steps:
            status = STEP_FAILURE
            break
        h = min(h, t_max - t)
        if h < 1e-14 * max(t, 1e-3):
            status = STEP_FAILURE
            break
        for i in range(6):
            K0[i] = K[0, i]
        _step(y, h, K, ynew, tmp, ustar, z0, wind, kdrag, d, nu, kappa, g)
        err = _error_norm(y, ynew, K, h, rtol, atol)
        if err > 1.0:
            h *= max(0.2, 0.9 * err ** -0.2)
            for i in range(6):
                K[0, i] = K0[i]
            continue
        nsteps += 1
        # Apex inside the step.
        if y[5] > 0.0 and ynew[5] <= 0.0:
            th = _dense_root(y, K, h, 5, True)
            _refine(y, K0, th * h, h, 5, K, ev, tmp, ustar, z0, wind, kdrag, d, nu, kappa, g)
            z_max = max(z_max, ev[2])
            # _refine overwrote K; redo the accepted step (cheap, once per trajectory).
            for i in range(6):
                K[0, i] = K0[i]
            _step(y, h, K, ynew, tmp, ustar, z0, wind, kdrag, d, nu, kappa, g)
        if ynew[2] <= 0.0:
            if y[2] > 0.0:
                th = _dense_root(y, K, h, 2, True)
            else:  # leaving the bed in this very step: bracket away from 0
                th = 1.0
            hi = _refine(y, K0, th * h, h, 2, K, ev, tmp, ustar, z0, wind, kdrag, d, nu, kappa, g)
            out[0] = t + hi
            out[1] = ev[0]
            out[2] = ev[1]
            out[3] = ev[3]
            out[4] = ev[4]
            out[5] = ev[5]
            out[6] = max(z_max, y[2])
            out[7] = LANDED
            out[8] = nsteps
            if n_rec < rec.shape[0]:
                rec[n_rec, 0] = t + hi
                rec[n_rec, 1:] = ev
                rec[n_rec, 3] = 0.0
                n_rec += 1
            return n_rec
        t += h
        for i in range(6):
            y[i] = ynew[i]
            K[0, i] = K[6, i]
        if y[2] > z_max:
            z_max = y[2]
        if n_rec < rec.shape[0]:
            rec[n_rec, 0] = t
            rec[n_rec, 1:] = y
            n_rec += 1
        fac = 10.0 if err == 0.0 else min(10.0, 0.9 * err ** -0.2)
        h *= fac
    for k in range(7):
        out[k] = np.nan
    out[6] = z_max
    out[7] = status
    out[8] = nsteps
    return n_rec


def _batch(state, d, ustar, z0, wind, kdrag, nu, kappa, g, t_max, rtol, atol, max_steps):
    n = state.shape[0]
    out = np.empty((n, 9))
    rec = np.empty((0, 7))
    for i in prange(n):
        adaptive_one(state[i, 0], state[i, 1], state[i, 2], state[i, 3], state[i, 4], state[i, 5],
                     d[i], ustar[i], z0[i], wind, kdrag[i], nu, kappa, g, t_max, rtol, atol,
                     max_steps, out[i], rec)
    return out


#: Parallel batch over trajectories; same layout as the Newmark batch.
adaptive_batch = jit_parallel(_batch)
#: The same, serial, for use inside dask tasks.
adaptive_batch_serial = jit_serial_twin(_batch)


@jit
def adaptive_path(x, y, z, vx, vy, vz, d, ustar, z0, wind, kdrag, nu, kappa, g, t_max, rtol, atol,
                  max_steps):
    """Accepted step points of one trajectory, impact included: (n, 7) t, x, y, z, vx, vy, vz."""
    out = np.empty(9)
    rec = np.empty((max_steps + 2, 7))
    n = adaptive_one(x, y, z, vx, vy, vz, d, ustar, z0, wind, kdrag, nu, kappa, g, t_max, rtol, atol,
                     max_steps, out, rec)
    return rec[:n].copy()
