"""Numba kernels of the discrete-event simulation with wind feedback (:mod:`trajdb.simulate.des_feedback`).

The compiled engine runs the slabs of :class:`~trajdb.simulate.des_feedback.FeedbackEventLoop` with the
same schedule, the same batches and the same random draws in the same order as its Python loop (kept as
``engine="reference"``), so a run is the same to the bit:

* per slab, first the fluid events of Eq. (3.7) in [t0, t1) while u*_s is at or above the fluid threshold
  (one lifted grain per event: e1, theta1, phi1 by :func:`trajdb.entrainment.fluid_draws`, as
  :meth:`~trajdb.entrainment.FluidEjection.sample` draws them, the bed of one diameter drawing nothing),
  each launched at once;
* then the impacts before t1 in passes: the grains in flight that land before t1, in the order they were
  launched, go through the splash in one call (:func:`trajdb.impact.kokrenno.impact_dirac_arrays`, the
  model's own kernel), their grains through the lookup in one call (:func:`trajdb.lookup_kernels.lookup`,
  the lookup's own kernel, at the family's current state; on a stochastic family
  :func:`trajdb.stochastic_kernels.draw_at_state`, the stochastic lookup's own steps, drawing from the run's
  Generator as :class:`~trajdb.stochastic_family.StochasticFamilyLookup` does), until no grain lands before t1;
* at the slab end the stress rules of :mod:`trajdb.simulate.feedback` (:func:`fold_interval`), the
  surface friction velocity (:func:`trajdb.wind.air_ustar`) and the family's state
  (:func:`trajdb.family.clamp_state`), then the caps.

The grains in flight sit in slots (``air``), each on the list of the slab its impact falls in
(:func:`slab_of`, the slab loop's own test t < t1), in launch order: a pass takes the current slab's list
(:func:`pop_slab`), which is exactly the set, and the order, the Python loop's ``pop_before`` gives, without
scanning every grain in flight.  The momentum sums are numpy's pairwise sums (:func:`pairwise_sum`, the
order of ``np.sum``), so the count is the Python loop's to the bit.  A launch the kernel cannot fly itself
(a batch large enough that the lookup would answer it from a pre-interpolated table, a query outside the
grid, no free slot) comes back to Python (``NEED_FLIGHTS``: its rows), which flies it with the trajectory
model, appends it with :func:`append_flights` and calls the kernel again: it goes on where it stopped.

Arrays: ``si`` (int64, ``I_*``), ``sf`` (float64, ``F_*``), ``air`` (``A_*`` rows x slots), ``ln`` and
``bk`` (the lists, :func:`new_store`), ``pf`` (the run's constants, ``P_*``), ``rec`` (3 x slabs: N,
u*_s, tau_p at the slab ends), ``lrec`` (4 x room: e1, theta1, phi1, d of the grains flown from a launch in
the sampling window, in launch order, while ``si[I_REC]`` is 1; ``si[I_NREC]`` rows filled; a launch that
finds no room goes back to Python like one the kernel cannot fly, and Python records it).
"""

from __future__ import annotations

import math

import numpy as np

from trajdb._jit import jit
from trajdb.entrainment import fluid_draws
from trajdb.family import clamp_state
from trajdb.impact.kokrenno import impact_dirac_arrays
from trajdb.lookup_kernels import lookup
from trajdb.simulate.feedback import fold_interval
from trajdb.stochastic_kernels import draw_at_state
from trajdb.wind import air_ustar

__all__ = ["run_slabs", "launch_grains", "records_launch", "append_flights", "pop_slab", "slab_of", "new_store",
           "grow_store", "pairwise_sum", "horizontal_speed", "horizontal_speeds", "SLABS_DONE", "NEED_FLIGHTS"]

SLABS_DONE = 0
NEED_FLIGHTS = 1
#: a stochastic family's outputs a flight keeps (e0, theta0, phi0, t_impact, x_impact: the first five of
#: trajdb.stochastic_kernels.OUTPUTS, des_feedback._FLIGHT_FIELDS): only those are drawn
N_DRAWN = 5

# si: integer state
I_NAIR, I_NIMP, I_NFLUID, I_SETTLED, I_PHASE, I_SLAB, I_STOP, I_NFREE, I_REC, I_NREC, I_NOIMPACT, I_NFLAT = range(12)
N_I = 12
# sf: float state
F_TFLUID, F_WINQ, F_FPEND, F_US, F_STATE, F_WTIME, F_TEND = range(7)
N_F = 7
# air: rows of a grain in flight
A_T, A_E0, A_TH0, A_PH0, A_D, A_MX, A_PIMP = range(7)
N_A = 7
# pf: constants of a run
(P_F0, P_NINF, P_E1LO, P_E1HI, P_THLO, P_THHI, P_PHLO, P_PHHI, P_D, P_M, P_M0, P_E1FLOOR, P_THFLOOR, P_Z0,
 P_FIXEDMIN, P_DT, P_TTRANS, P_TAU, P_RHO, P_UFT, P_AREA, P_W, P_SLO, P_SHI, P_MAXP, P_MAXE, P_STOCH, P_THTOP,
 P_G) = range(29)
N_P = 29
# phases within a slab
PH_FLUID, PH_FLUID_PENDING, PH_IMPACTS, PH_IMPACTS_PENDING = range(4)
# stop reasons
STOP_NONE, STOP_T_FINAL, STOP_PARTICLE_CAP, STOP_EVENT_CAP = range(4)


@jit
def _block_sum(a, lo, n):
    """numpy's sum of n <= 128 numbers a[lo:lo + n]: one by one below 8, else 8 accumulators."""
    if n < 8:
        r = 0.0
        for i in range(n):
            r += a[lo + i]
        return r
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    end = n - n % 8
    while i < end:
        j = lo + i
        r0 += a[j]
        r1 += a[j + 1]
        r2 += a[j + 2]
        r3 += a[j + 3]
        r4 += a[j + 4]
        r5 += a[j + 5]
        r6 += a[j + 6]
        r7 += a[j + 7]
        i += 8
    r = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        r += a[lo + i]
        i += 1
    return r


@jit
def pairwise_sum(a, lo, n):
    """a[lo] + ... + a[lo + n - 1] as ``np.sum`` adds them (numpy's pairwise summation: blocks of up to 128
    numbers, :func:`_block_sum`, halves of a multiple of 8 beyond), so the result is numpy's to the bit.
    The halves are walked with a stack (a recursive kernel would not load from numba's cache)."""
    if n <= 128:
        return _block_sum(a, lo, n)
    s_lo = np.empty(64, np.int64)
    s_n = np.empty(64, np.int64)
    s_st = np.zeros(64, np.int64)
    vals = np.empty(64)
    sp = 1
    s_lo[0], s_n[0], s_st[0] = lo, n, 0
    vp = 0
    while sp > 0:
        t = sp - 1
        m = s_n[t]
        if m <= 128:
            vals[vp] = _block_sum(a, s_lo[t], m)
            vp += 1
            sp -= 1
            continue
        n2 = m // 2
        n2 -= n2 % 8
        if s_st[t] == 0:
            s_st[t] = 1
            s_lo[sp], s_n[sp], s_st[sp] = s_lo[t], n2, 0
            sp += 1
        elif s_st[t] == 1:
            s_st[t] = 2
            s_lo[sp], s_n[sp], s_st[sp] = s_lo[t] + n2, m - n2, 0
            sp += 1
        else:
            vals[vp - 2] = vals[vp - 2] + vals[vp - 1]
            vp -= 1
            sp -= 1
    return vals[0]


@jit
def horizontal_speed(e, theta, phi, m):
    """Velocity along the wind [m s-1] of a grain of energy e [J], angles theta (from the vertical), phi
    [degree], mass m [kg]."""
    return math.sqrt(2.0 * e / m) * math.sin(math.radians(theta)) * math.cos(math.radians(phi))


@jit
def horizontal_speeds(e, theta, phi, m):
    """:func:`horizontal_speed` of arrays of as many grains [m s-1]."""
    out = np.empty(e.size)
    for i in range(e.size):
        out[i] = horizontal_speed(e[i], theta[i], phi[i], m[i])
    return out


# --------------------------------------------------------------------------
# The grains in flight: one slot each (``air``), a list per slab of their impact in launch order
# --------------------------------------------------------------------------
# ln (2 x capacity): the next slot of a slot's list; the free slots (a stack of si[I_NFREE])
# bk (3 x slabs + 1): head, tail, count of the list of each slab (the last: beyond t_final)

def no_stochastic_tables():
    """The ``sto`` argument of the kernels on a deterministic family (typed as a stochastic table, unused)."""
    return (np.zeros(1), np.zeros(6, np.int64), np.ones(6, np.int64), np.zeros(6, np.int64), np.zeros(6),
            np.zeros(6), np.zeros(6), False, np.zeros((1, 7, 2), np.float32), np.zeros((1, 1, 7), np.int16),
            np.zeros(1, np.bool_), np.zeros((1, 7)))


def new_store(capacity, n_slabs):
    """(air, ln, bk) of an empty store; ``si[I_NFREE]`` must be set to ``capacity``."""
    air = np.empty((N_A, capacity))
    ln = np.empty((2, capacity), np.int64)
    ln[1] = np.arange(capacity - 1, -1, -1)
    bk = np.zeros((3, n_slabs + 1), np.int64)
    bk[:2] = -1
    return air, ln, bk


def grow_store(si, air, ln, capacity):
    """The store with room for ``capacity`` grains (the new slots free)."""
    old = air.shape[1]
    air2 = np.empty((N_A, capacity))
    air2[:, :old] = air
    ln2 = np.empty((2, capacity), np.int64)
    ln2[0, :old] = ln[0]
    nf = int(si[I_NFREE])
    ln2[1, :nf] = ln[1, :nf]
    ln2[1, nf:nf + capacity - old] = np.arange(capacity - 1, old - 1, -1)
    si[I_NFREE] = nf + capacity - old
    return air2, ln2


@jit
def slab_of(t, dt, n_slabs, current):
    """The slab whose impacts include an impact at t [s]: the first k with t < (k + 1) dt (the test of the
    slab loop), not before the current slab; ``n_slabs`` beyond the last."""
    x = t / dt
    if not x < n_slabs + 1.0:
        return n_slabs
    k = int(x)
    while (k + 1) * dt <= t:
        k += 1
    while k > 0 and t < k * dt:
        k -= 1
    if k > n_slabs:
        k = n_slabs
    return k if k > current else current


@jit
def append_flights(si, air, ln, bk, pf, t0, e0, theta0, phi0, t_impact, x_impact, status, d, m):
    """The flights of launches (times t0 [s], diameters d [m], mass m [kg]) that land (status 0, finite e0
    and t_impact) join the grains in flight, at the end of the list of the slab of their impact: impact
    time, e0, theta0 clipped to [0, 90], phi0, d, m x_hop and m vx at the impact (the caller leaves
    room)."""
    dt = pf[P_DT]
    n_slabs = bk.shape[1] - 1
    cur = si[I_SLAB]
    for i in range(t0.size):
        e = e0[i]
        ti = t_impact[i]
        if status[i] == 0 and np.isfinite(e) and np.isfinite(ti):
            th = min(max(theta0[i], 0.0), 90.0)
            ph = phi0[i]
            nf = si[I_NFREE] - 1
            q = ln[1, nf]
            si[I_NFREE] = nf
            t = t0[i] + ti
            air[A_T, q] = t
            air[A_E0, q] = e
            air[A_TH0, q] = th
            air[A_PH0, q] = ph
            air[A_D, q] = d[i]
            air[A_MX, q] = m * x_impact[i]
            air[A_PIMP, q] = m * horizontal_speed(e, th, ph, m)
            k = slab_of(t, dt, n_slabs, cur)
            ln[0, q] = -1
            if bk[1, k] >= 0:
                ln[0, bk[1, k]] = q
            else:
                bk[0, k] = q
            bk[1, k] = q
            bk[2, k] += 1
            si[I_NAIR] += 1
        else:  # no impact (outside the model's grid, or a flight that did not land): not flown further
            si[I_NOIMPACT] += 1


@jit
def pop_slab(si, air, ln, bk, k):
    """The grains of slab k's list, in launch order (rows ``A_*``), taken out of the store."""
    nb = bk[2, k]
    b = np.empty((N_A, nb))
    q = bk[0, k]
    nf = si[I_NFREE]
    for j in range(nb):
        for r in range(N_A):
            b[r, j] = air[r, q]
        ln[1, nf] = q
        nf += 1
        q = ln[0, q]
    si[I_NFREE] = nf
    si[I_NAIR] -= nb
    bk[0, k] = -1
    bk[1, k] = -1
    bk[2, k] = 0
    return b


@jit
def records_launch(si, pf):
    """1 where the launches of the current slab are recorded: recording on and the slab in the sampling window
    (the slab loop's test)."""
    return si[I_REC] == 1 and si[I_SLAB] * pf[P_DT] >= pf[P_TTRANS] - 1e-12


@jit
def _record(si, lrec, q, k, rec):
    """The launch's rows e1, theta1, phi1, d into ``lrec`` where it is recorded."""
    if rec:
        r0 = si[I_NREC]
        for i in range(k):
            for r in range(4):
                lrec[r, r0 + i] = q[r + 1, i]
        si[I_NREC] = r0 + k


@jit
def launch_grains(si, sf, air, ln, bk, t0, e1, th1, ph1, d, pf, flux, mirror, ip, fp, axis, bins, table, rows,
                  which, act, lrec, rng, sto):
    """New grains leave the bed (as ``FeedbackEventLoop.launch``): their momentum leaves the count, those
    below the model's energy range settle, the others are flown by the lookup (and recorded in ``lrec``,
    :func:`records_launch`); returns the rows (t0, e1, theta1, phi1, d) of a launch left to Python, or an
    empty array.  On a stochastic family (``pf[P_STOCH]``) the lookup is
    :func:`trajdb.stochastic_kernels.draw_at_state` (the stochastic table ``sto``, its center the grid
    arguments, ``which`` the rows of its outputs) drawing from ``rng``, a launch flatter than ``pf[P_THTOP]``
    flown at that edge (counted in ``si[I_NFLAT]``), as :class:`trajdb.stochastic_family.StochasticFamilyLookup`
    flies it."""
    n = e1.size
    m = pf[P_M]
    mv = np.empty(n)
    for i in range(n):
        mv[i] = m * horizontal_speed(e1[i], th1[i], ph1[i], m)
    flux[0] -= pairwise_sum(mv, 0, n)  # np.sum's order
    floor = pf[P_E1FLOOR]
    thf = pf[P_THFLOOR]
    q = np.empty((5, n))
    k = 0
    for i in range(n):
        if e1[i] >= floor:
            q[0, k] = t0[i]
            q[1, k] = e1[i]
            th = th1[i]
            q[2, k] = th if th >= thf else thf
            q[3, k] = ph1[i]
            q[4, k] = d[i]
            k += 1
    si[I_SETTLED] += n - k
    if k == 0:
        return q[:, :0]
    rec = records_launch(si, pf)
    if k >= pf[P_FIXEDMIN] or si[I_NFREE] < k or (rec and si[I_NREC] + k > lrec.shape[1]):
        return q[:, :k].copy()
    if pf[P_STOCH] > 0.0:
        top = pf[P_THTOP]
        thq = q[2, :k].copy()
        for i in range(k):
            if thq[i] > top:
                thq[i] = top
                si[I_NFLAT] += 1
        res = np.empty((7, k))
        status = np.empty(k, np.int8)
        draw_at_state(rng, q[1, :k].copy(), thq, q[3, :k].copy(), pf[P_D], sf[F_STATE], pf[P_Z0], m, pf[P_G], sto,
                      (True, mirror, ip, fp, axis, bins, table, rows, which, act), res, status, N_DRAWN)
        _record(si, lrec, q, k, rec)
        append_flights(si, air, ln, bk, pf, q[0, :k], res[0], res[1], res[2], res[3], res[4], status, q[4, :k], m)
        return q[:, :0]
    out = np.empty((5, k))
    status = np.empty(k, np.int8)
    steps = np.array([1, 1, 1, 0, 0, 0], np.int64)
    dd = np.array([pf[P_D]])
    us = np.array([sf[F_STATE]])
    z0 = np.array([pf[P_Z0]])
    e1q = q[1, :k].copy()
    thq = q[2, :k].copy()
    phq = q[3, :k].copy()
    n_out = lookup(e1q, thq, phq, dd, us, z0, steps, mirror, ip, fp, axis, bins, table, rows, out, status, 0, k,
                   act)
    if n_out > 0:
        return q[:, :k].copy()
    _record(si, lrec, q, k, rec)
    append_flights(si, air, ln, bk, pf, q[0, :k], out[which[0]], out[which[1]], out[which[2]], out[which[3]],
                   out[which[4]], status, q[4, :k], m)
    return q[:, :0]


@jit
def run_slabs(si, sf, air, ln, bk, rec, n_slabs, pf, splash, rng, flux, tau_p, window_sum, mirror, ip, fp, axis,
              bins, table, rows, which, act, lrec, sto):
    """Run slabs from ``si[I_SLAB]`` to ``n_slabs`` or a cap (see the module docstring); returns
    (``SLABS_DONE``, empty) or (``NEED_FLIGHTS``, rows t0, e1, theta1, phi1, d of the launch to fly)."""
    dt = pf[P_DT]
    none = np.empty((5, 0))
    m0 = pf[P_M0]
    while si[I_SLAB] < n_slabs:
        k = si[I_SLAB]
        t0 = k * dt
        t1 = (k + 1) * dt
        in_window = t0 >= pf[P_TTRANS] - 1e-12
        # -- fluid entrainment, Eq. (3.7), while u*_s is at or above the threshold
        if si[I_PHASE] == PH_FLUID_PENDING:
            si[I_NFLUID] += 1
            sf[F_TFLUID] += 1.0 / sf[F_FPEND]
            si[I_PHASE] = PH_FLUID
        if si[I_PHASE] == PH_FLUID:
            if sf[F_US] < pf[P_UFT]:
                sf[F_TFLUID] = max(sf[F_TFLUID], t1)
            else:
                while sf[F_TFLUID] < t1:
                    f = pf[P_F0] * math.exp(-si[I_NAIR] / pf[P_NINF])
                    if f <= 0:
                        sf[F_TFLUID] = math.inf
                        break
                    e1, th1, ph1 = fluid_draws(rng, 1, pf[P_E1LO], pf[P_E1HI], pf[P_THLO], pf[P_THHI], pf[P_PHLO],
                                               pf[P_PHHI])
                    pend = launch_grains(si, sf, air, ln, bk, np.array([max(sf[F_TFLUID], t0)]), e1, th1, ph1,
                                         np.array([pf[P_D]]), pf, flux, mirror, ip, fp, axis, bins, table, rows,
                                         which, act, lrec, rng, sto)
                    if pend.shape[1]:
                        sf[F_FPEND] = f
                        si[I_PHASE] = PH_FLUID_PENDING
                        return NEED_FLIGHTS, pend
                    si[I_NFLUID] += 1
                    sf[F_TFLUID] += 1.0 / f
            si[I_PHASE] = PH_IMPACTS
        # -- the impacts before t1, and those of the grains they launch that land before it too
        si[I_PHASE] = PH_IMPACTS
        while bk[2, k] > 0:
            b = pop_slab(si, air, ln, bk, k)
            nb = b.shape[1]
            si[I_NIMP] += nb
            flux[0] += pairwise_sum(b[A_PIMP], 0, nb)
            if in_window:
                sf[F_WINQ] += pairwise_sum(b[A_MX], 0, nb)
            e1, theta, phi, d, parent, _ = impact_dirac_arrays(rng, b[A_E0], b[A_TH0], b[A_PH0], b[A_D],
                                                               np.full(nb, m0), splash)
            if parent.size:
                tl = np.empty(parent.size)
                for g in range(parent.size):
                    tl[g] = b[A_T, parent[g]]
                pend = launch_grains(si, sf, air, ln, bk, tl, e1, theta, phi, d, pf, flux, mirror, ip, fp, axis, bins,
                                     table, rows, which, act, lrec, rng, sto)
                if pend.shape[1]:
                    si[I_PHASE] = PH_IMPACTS_PENDING
                    return NEED_FLIGHTS, pend
        # -- the slab's end: the wind follows the stress
        fold_interval(flux, tau_p, window_sum, pf[P_AREA], dt, pf[P_W], in_window)
        if in_window:
            sf[F_WTIME] += dt
        us = air_ustar(pf[P_TAU], tau_p[0], pf[P_RHO])
        sf[F_US] = us
        sf[F_STATE] = clamp_state(us, pf[P_SLO], pf[P_SHI])
        rec[0, k] = si[I_NAIR]
        rec[1, k] = us
        rec[2, k] = tau_p[0]
        si[I_SLAB] = k + 1
        si[I_PHASE] = PH_FLUID
        if si[I_NAIR] > pf[P_MAXP]:
            si[I_STOP] = STOP_PARTICLE_CAP
            sf[F_TEND] = t1
            return SLABS_DONE, none
        if si[I_NIMP] > pf[P_MAXE]:
            si[I_STOP] = STOP_EVENT_CAP
            sf[F_TEND] = t1
            return SLABS_DONE, none
    si[I_STOP] = STOP_T_FINAL
    return SLABS_DONE, none
