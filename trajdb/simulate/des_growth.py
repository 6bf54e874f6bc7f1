"""One growth of a pool of root grains, compiled (:mod:`trajdb.simulate.des`, :mod:`trajdb.simulate.des_kernels`).

* the flights' landing and selection (:func:`land_select`) and, for an
  impact model with compiled kernels (its ``kernel_spec()``, e.g. the
  thesis's Dissipation Model 1, Ejection Model 2, Eq. (4.7) angles and a
  Dirac bed), the impacts themselves (:func:`launch_impacts`, composing the
  model's own kernels, :func:`trajdb.impact.kernels.impact_grains`, drawing
  from the Generator's bit generator: the same stream as ``rng.random()``),
  all in one call (:func:`generation`);
* for a lookup pre-interpolated at the run's (d, u*, z0) (``FixedLookup.kernel_grid``), a growth's
  generations one after another, the flights by the lookup's own kernel
  (:func:`trajdb.lookup_kernels.lookup`) (:func:`grow_generations`), and the whole growth, its window,
  generations and end, in one call (:func:`grow_pool`);
* the end of a growth (:func:`finish_growth`): its events in (root, time)
  order appended to the streams, waiting roots queued
  (:func:`~trajdb.simulate.des_queue.append_streams`), the rest kept back.

The array layouts are those of :mod:`trajdb.simulate.des_queue`.
"""

from __future__ import annotations

import numpy as np

from trajdb._jit import jit
from trajdb.impact.kernels import impact_grains
from trajdb.lookup_kernels import lookup
from trajdb.simulate.des_queue import I_STORE, append_streams


# --------------------------------------------------------------------------
# One generation of a pool's growth
# --------------------------------------------------------------------------

@jit
def growth_window(rf, g0, k, s, t_next, min_life, t_final, need, slab):
    """(horizon, bound) of a growth of the pool of roots g0 .. g0 + k - 1 (``s`` of them started) past the
    absolute time ``need``: the starts to come bounded below by the next fluid event, then one 1/f0 per root;
    nothing past T_final; a slab past ``need`` (times relative to each root)."""
    horizon = np.empty(k)
    bound = np.empty(k)
    for j in range(k):
        start = rf[0, g0 + j] if j < s else t_next + float(j - s) * min_life
        h = t_final - start
        if not h > 0.0:
            h = 0.0
        b = need - start + slab
        grown = rf[1, g0 + j]
        if grown > b:
            b = grown
        if h < b:
            b = h
        horizon[j] = h
        bound[j] = b
    return horizon, bound


@jit
def land_select(fe0, fth0, fph0, ft, fst, ui, uf, horizon, bound, pi_, pf):
    """Land the flights just computed and pick the impacts to make now.

    The launches are ``ui`` (roots) and ``uf`` (rows: launch time, e1,
    theta1, phi1, d), the grains in flight ``pi_`` (roots) and ``pf`` (rows:
    impact time, e0, theta0, phi0, d).  In flight then are the old ones, then
    the new flights that land (status 0, finite e0, t_impact and theta0)
    before their root's horizon, theta0 clipped to [0, 90] (as
    :func:`trajdb.simulate.common.trajectory_flights`); those that impact
    within their root's ``bound`` are selected, in that order, the others
    stay in flight.  Returns (selected: roots, rows), (in flight: roots, rows).
    """
    n_old = pi_.size
    nf = ui.size
    total = n_old + nf
    s_i = np.empty(total, np.int64)
    s_f = np.empty((5, total))
    r_i = np.empty(total, np.int64)
    r_f = np.empty((5, total))
    a = 0
    b = 0
    for i in range(n_old):
        j = pi_[i]
        if pf[0, i] <= bound[j]:
            s_i[a] = j
            for c in range(5):
                s_f[c, a] = pf[c, i]
            a += 1
        else:
            r_i[b] = j
            for c in range(5):
                r_f[c, b] = pf[c, i]
            b += 1
    for i in range(nf):
        e0 = fe0[i]
        th = fth0[i]
        ti = ft[i]
        if not (fst[i] == 0 and np.isfinite(e0) and np.isfinite(ti) and np.isfinite(th)):
            continue
        j = ui[i]
        t_imp = uf[0, i] + ti
        if not t_imp <= horizon[j]:
            continue
        if th < 0.0:
            th = 0.0
        elif th > 90.0:
            th = 90.0
        if t_imp <= bound[j]:
            s_i[a] = j
            s_f[0, a] = t_imp
            s_f[1, a] = e0
            s_f[2, a] = th
            s_f[3, a] = fph0[i]
            s_f[4, a] = uf[4, i]
            a += 1
        else:
            r_i[b] = j
            r_f[0, b] = t_imp
            r_f[1, b] = e0
            r_f[2, b] = th
            r_f[3, b] = fph0[i]
            r_f[4, b] = uf[4, i]
            b += 1
    return (s_i[:a], s_f[:, :a].copy()), (r_i[:b], r_f[:, :b].copy())


@jit
def launch_impacts(s_i, s_f, kinds, pars, nd, st):
    """The impacts of the selected grains (roots ``s_i``, rows ``s_f``: time, e0, theta0, phi0, d) with the
    impact model's compiled kernels (``kinds``, ``pars``: its ``kernel_spec()``), in the draws and
    arithmetic of :meth:`trajdb.impact.ImpactModel.impact` (:func:`trajdb.impact.kernels.impact_grains`).
    Returns the grains launched (roots, rows: launch time, e1, theta1, phi1, d) and N_ej of each impact;
    ``nd(st)`` is the Generator's next double (:func:`trajdb.impact.kernels.rng_pointers`)."""
    uf, parent, n_ej = impact_grains(kinds, pars, s_f[1], s_f[4], nd, st)
    m = parent.size
    ui = np.empty(m, np.int64)
    for k in range(m):
        i = parent[k]
        ui[k] = s_i[i]
        uf[0, k] = s_f[0, i]
    return ui, uf, n_ej


@jit
def generation(fe0, fth0, fph0, ft, fst, ui, uf, horizon, bound, pi_, pf, kinds, pars, nd, st, ev_r, ev_t, ev_n,
               count):
    """:func:`land_select` then :func:`launch_impacts` of the selected grains, in one call; the
    impacts (root, time, N_ej) are written to ``ev_*`` from ``count`` on (room for every grain in flight
    is the caller's).  Returns (in flight: roots, rows), the number of impacts, (launched: roots, rows)."""
    sel, pend = land_select(fe0, fth0, fph0, ft, fst, ui, uf, horizon, bound, pi_, pf)
    s_i, s_f = sel
    li, lf, n_ej = launch_impacts(s_i, s_f, kinds, pars, nd, st)
    h = s_i.size
    for a in range(h):
        ev_r[count + a] = s_i[a]
        ev_t[count + a] = s_f[0, a]
        ev_n[count + a] = n_ej[a]
    return pend[0], pend[1], h, li, lf


#: what :func:`grow_generations` returns: the growth is over (no impact left before the bounds), it stopped at
#: the budget, or a batch of launches needs the trajectory model in Python (a query outside the lookup's grid)
GROWN = 0
GROWN_BUDGET = 1
NEED_FLIGHTS = 2


@jit
def _wider_events(ev_r, ev_t, ev_n, count, n):
    """The growth's event arrays with room for ``n`` events, the first ``count`` kept (as ``_Engine.room_events``:
    twice the room, at least ``n``)."""
    if n <= ev_t.size:
        return ev_r, ev_t, ev_n
    m = max(n, 2 * ev_t.size)
    r = np.zeros(m, np.int64)
    t = np.zeros(m)
    k = np.zeros(m, np.int64)
    r[:count] = ev_r[:count]
    t[:count] = ev_t[:count]
    k[:count] = ev_n[:count]
    return r, t, k


@jit
def grow_generations(ui, uf, pi_, pf, horizon, bound, budget, calls, fl, fst, given, kinds, pars, nd, st, ev_r,
                     ev_t, ev_n, count, grid, rows, which, d, us, z0):
    """The generations of one growth (the loop of ``Pool.grow``), flights and impacts compiled.

    Each generation flies the launches ``ui``/``uf`` with the lookup's kernel
    (:func:`trajdb.lookup_kernels.lookup` on ``grid`` = (phi mirror, packed
    grid and table, active axes) at the one (d, u*, z0) ``d``, ``us``, ``z0``,
    the outputs ``rows``, ``which`` their rows in the order e0, theta0, phi0,
    t_impact), then lands them and impacts what lands within the bounds
    (:func:`generation`), until no impact is left (``GROWN``), or the flights
    would pass ``budget`` (``GROWN_BUDGET``, the launches not flown), or a
    launch lies outside the grid (``NEED_FLIGHTS``: the caller flies the batch
    with the trajectory model and calls again with its flights ``fl`` (rows
    e0, theta0, phi0, t_impact), ``fst`` and ``given`` true).  ``calls``: the
    flights so far.  Returns (code, launches: roots, rows, in flight: roots,
    rows, events, flights, ev_r, ev_t, ev_n).
    """
    mirror, ip, fp, axis, bins, table, act = grid
    steps = np.array([1, 1, 1, 0, 0, 0], np.int64)
    e0 = fl[0]
    th0 = fl[1]
    ph0 = fl[2]
    ti = fl[3]
    st0 = fst
    while True:
        n = ui.size
        if n and not given:
            if calls and calls + n > budget:
                return GROWN_BUDGET, ui, uf, pi_, pf, count, calls, ev_r, ev_t, ev_n
            out = np.empty((which.size, n))
            st0 = np.empty(n, np.int8)
            if lookup(uf[1], uf[2], uf[3], d, us, z0, steps, mirror, ip, fp, axis, bins, table, rows, out, st0, 0, n,
                      act):  # (the kernel reads its queries only: the launches' rows as they are)
                return NEED_FLIGHTS, ui, uf, pi_, pf, count, calls, ev_r, ev_t, ev_n
            e0 = out[which[0]]
            th0 = out[which[1]]
            ph0 = out[which[2]]
            ti = out[which[3]]
        elif not n:
            e0 = np.empty(0)
            th0 = np.empty(0)
            ph0 = np.empty(0)
            ti = np.empty(0)
            st0 = np.empty(0, np.int8)
        given = False
        calls += n
        ev_r, ev_t, ev_n = _wider_events(ev_r, ev_t, ev_n, count, count + pi_.size + n)
        pi_, pf, hits, ui, uf = generation(e0, th0, ph0, ti, st0, ui, uf, horizon, bound, pi_, pf, kinds, pars,
                                           nd, st, ev_r, ev_t, ev_n, count)
        if not hits:
            return GROWN, ui, uf, pi_, pf, count, calls, ev_r, ev_t, ev_n
        count += hits


# --------------------------------------------------------------------------
# The end of a growth
# --------------------------------------------------------------------------

@jit
def sort_by_root_then_time(r, t, k):
    """The permutation that sorts (r, t) by root then time, ties kept in their order
    (``np.lexsort((t, r))``): a counting sort on the roots 0 .. k-1, then a stable sort of each root's
    times (insertion for a few, most roots; numba's stable ``argsort`` beyond, which alone would cost
    several times more on the many small groups)."""
    m = r.size
    count = np.zeros(k + 1, np.int64)
    for a in range(m):
        count[r[a] + 1] += 1
    for j in range(k):
        count[j + 1] += count[j]
    order = np.empty(m, np.int64)
    fill = count[:k].copy()
    for a in range(m):
        j = r[a]
        order[fill[j]] = a
        fill[j] += 1
    key = np.empty(m)
    for x in range(m):
        key[x] = t[order[x]]
    for j in range(k):
        lo = count[j]
        hi = count[j + 1]
        if hi - lo <= 48:
            for x in range(lo + 1, hi):
                v = order[x]
                kv = key[x]
                y = x - 1
                while y >= lo and key[y] > kv:
                    order[y + 1] = order[y]
                    key[y + 1] = key[y]
                    y -= 1
                order[y + 1] = v
                key[y + 1] = kv
        else:
            order[lo:hi] = order[lo:hi][np.argsort(key[lo:hi], kind="mergesort")]
    return order


@jit
def finish_growth(si, g0, k, ev_r, ev_t, ev_n, count, bound, horizon, ui, utl, pi_, pf, rf, ri, s_t, s_i, h_t,
                  h_i):
    """The end of a growth of the pool of roots g0 .. g0 + k - 1.

    Its streams are complete up to ``bound``, or to a root's first launch not
    flown (roots ``ui``, launch times ``utl``: the growth stopped at the
    budget), which becomes ``rf[1]``.  The ``count`` events in ``ev_*``
    (pool-local roots, relative times, N_ej) within that are appended to the
    streams in (root, time) order (:func:`~trajdb.simulate.des_queue.append_streams`); the others are
    kept back, and so are the grains in flight (``pi_``, ``pf``) that land
    within their root's horizon.  Returns (kept events: root, time, N_ej),
    (in flight: roots, rows).
    """
    grown = bound
    for a in range(ui.size):
        j = ui[a]
        if utl[a] < grown[j]:
            grown[j] = utl[a]
    n_now = 0
    for a in range(count):
        if ev_t[a] <= grown[ev_r[a]]:
            n_now += 1
    rn = np.empty(n_now, np.int64)
    tn = np.empty(n_now)
    nn = np.empty(n_now, np.int64)
    rl = np.empty(count - n_now, np.int64)
    tl = np.empty(count - n_now)
    nl = np.empty(count - n_now, np.int64)
    a_now = 0
    a_later = 0
    for a in range(count):
        if ev_t[a] <= grown[ev_r[a]]:
            rn[a_now] = ev_r[a]
            tn[a_now] = ev_t[a]
            nn[a_now] = ev_n[a]
            a_now += 1
        else:
            rl[a_later] = ev_r[a]
            tl[a_later] = ev_t[a]
            nl[a_later] = ev_n[a]
            a_later += 1
    order = sort_by_root_then_time(rn, tn, k)
    append_streams(si, g0, rn[order], tn[order], nn[order], rf, ri, s_t, s_i, h_t, h_i)
    for j in range(k):
        rf[1, g0 + j] = grown[j]
    # what is left in flight beyond a root's horizon is never needed: drop it
    m = pi_.size
    nk = 0
    for a in range(m):
        if pf[0, a] <= horizon[pi_[a]]:
            nk += 1
    ki = np.empty(nk, np.int64)
    kf = np.empty((5, nk))
    b = 0
    for a in range(m):
        if pf[0, a] <= horizon[pi_[a]]:
            ki[b] = pi_[a]
            for c in range(5):
                kf[c, b] = pf[c, a]
            b += 1
    return (rl, tl, nl), (ki, kf)


@jit
def valid_until(rf, pi, p):
    """Absolute time up to which every started root of pool p has its stream complete (inf when the pool is
    fully grown or none started) [s]."""
    s = pi[1, p]
    if pi[0, p] or s == 0:
        return np.inf
    g0 = pi[2, p]
    v = np.inf
    for j in range(s):
        x = rf[0, g0 + j] + rf[1, g0 + j]
        if x < v:
            v = x
    return v


@jit
def grow_pool(si, rf, ri, pi, s_t, s_i, h_t, h_i, pid, t_next, min_life, t_final, need, slab, resume, horizon,
              bound, staged_r, staged_t, staged_n, ui, uf, pi_, pf, budget, calls, count, fl, fst, kinds, pars, nd,
              st, ev_r, ev_t, ev_n, grid, rows, which, d, us, z0):
    """One growth of pool ``pid`` in one call (``Pool.grow`` with the lookup's kernel): its window
    (:func:`growth_window`), the events kept back (``staged_*``) first, its generations
    (:func:`grow_generations`), its end (:func:`finish_growth`, the store made larger as needed).  Where a
    batch needs the trajectory model (``NEED_FLIGHTS``) the call returns in the middle, and the next one
    (``resume`` true, with the window, events and flights it returned and the batch's flights ``fl``,
    ``fst``) goes on.  Returns (code, horizon, bound, events, flights, launches: roots, rows, in flight:
    roots, rows, kept back: roots, times, N_ej, ev_r, ev_t, ev_n, s_t, s_i)."""
    if not resume:
        g0 = pi[2, pid]
        horizon, bound = growth_window(rf, g0, pi[3, pid], pi[1, pid], t_next, min_life, t_final, need, slab)
        count = staged_r.size
        ev_r, ev_t, ev_n = _wider_events(ev_r, ev_t, ev_n, 0, count)
        ev_r[:count] = staged_r
        ev_t[:count] = staged_t
        ev_n[:count] = staged_n
    code, ui, uf, pi_, pf, count, calls, ev_r, ev_t, ev_n = grow_generations(
        ui, uf, pi_, pf, horizon, bound, budget, calls, fl, fst, resume, kinds, pars, nd, st, ev_r, ev_t, ev_n,
        count, grid, rows, which, d, us, z0)
    if code == NEED_FLIGHTS:
        return (code, horizon, bound, count, calls, ui, uf, pi_, pf, np.empty(0, np.int64), np.empty(0),
                np.empty(0, np.int64), ev_r, ev_t, ev_n, s_t, s_i)
    used = si[I_STORE] + count
    if used > s_t.size:  # as _Engine.finish: twice the room, at least what is needed
        m = max(used, 2 * s_t.size)
        t2 = np.zeros(m)
        i2 = np.full((m, 2), -1, np.int64)
        t2[:s_t.size] = s_t
        i2[:s_t.size] = s_i
        s_t, s_i = t2, i2
    (kr, kt, kn), (ki, kf) = finish_growth(si, pi[2, pid], pi[3, pid], ev_r, ev_t, ev_n, count, bound, horizon, ui,
                                           uf[0], pi_, pf, rf, ri, s_t, s_i, h_t, h_i)
    return code, horizon, bound, count, calls, ui, uf, ki, kf, kr, kt, kn, ev_r, ev_t, ev_n, s_t, s_i
