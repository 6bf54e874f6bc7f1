"""Numba kernels of the discrete-event simulation (:mod:`trajdb.simulate.des`).

The engine's schedule and random stream are those of the pure-Python event
loop it replaced (same seed, same run, to the bit); only where the work is
done moved:

* the **event loop** (:func:`run_events`): a binary heap of pending events in
  arrays keyed on (absolute time, sequence number), the streams of impact
  events of every root grain as linked lists in one flat store, the event log
  in preallocated arrays.  It runs until it needs Python (a pool of roots to
  grow or to draw, the lifetime table or the log to extend) and says which
  (``NEED_*``); all its state is in the arrays it is given, so the next call
  goes on where it stopped;
* one **generation** of a pool's growth: the flights' landing and selection
  (:func:`land_select`) and, for the thesis's impact model (Dissipation
  Model 1, Ejection Model 2, Dirac bed), the impacts themselves
  (:func:`impact_uniform_sequential`), with the random draws of
  :meth:`trajdb.impact.ImpactModel.impact` in its order (dissipation of every
  impact, the extractions impact after impact, theta1 then phi1 of every
  grain), taken from the Generator's bit generator (:func:`rng_pointers`:
  the same stream as ``rng.random()``), all in one call (:func:`generation`);
* the **end of a growth** (:func:`finish_growth`): its events in (root,
  time) order appended to the streams, waiting roots queued
  (:func:`append_streams`), the rest kept back.

One difference from the Python loop, in runs it never finished: once every
started root's stream is complete up to T_final the loop ends (the Python
loop kept asking for a growth that could not come when the next event lay
beyond T_final); every run that ended is unchanged.

Array layouts (``g`` is a root's index over the run, ``q`` an event's index in
the store):

* ``rf[0, g]`` launch time t0 of root g (NaN before it starts), ``rf[1, g]``
  the relative time up to which its stream is complete;
* ``ri[0, g]`` first event (-1: none yet), ``ri[1, g]`` last event, ``ri[2, g]``
  last consumed event (-1: none), ``ri[3, g]`` 1 while the root waits for its
  stream to grow, ``ri[4, g]`` its pool;
* ``pi[0, p]`` 1 when pool p is fully grown, ``pi[1, p]`` roots started,
  ``pi[2, p]`` its first root, ``pi[3, p]`` its number of roots;
* ``s_t[q]`` event time relative to its root's launch, ``s_i[q, 0]`` N_ej,
  ``s_i[q, 1]`` the root's next event (-1: none yet);
* heap entry h: ``h_t[h]`` absolute time, ``h_i[h, 0]`` sequence number,
  ``h_i[h, 1]`` root (-1: the fluid event), ``h_i[h, 2]`` event in the store;
* the scalars in ``si`` / ``sf`` (indices ``I_*`` / ``F_*`` below).
"""

from __future__ import annotations

import numpy as np

from trajdb._jit import jit
from trajdb.impact.ejection import grow_ejecta

# integer state
I_N = 0  # number of grains
I_SEQ = 1  # next sequence number
I_NEV = 2  # events handled
I_NREC = 3  # events recorded (= I_NEV)
I_HEAP = 4  # heap size
I_POOL = 5  # current pool (-1: none)
I_NEXT = 6  # next root of the current pool to start
I_STORE = 7  # events in the store
I_STOP = 8  # 0 t_final, 1 particle cap, 2 event cap
N_I = 9
# float state
F_FLUID = 0  # time of the pending fluid event
F_CHECK = 1  # time up to which every started root's stream is complete
F_TEND = 2  # end of the run
N_F = 3

# what run_events returns
DONE = 0
NEED_GROW = 1
NEED_POOL = 2
NEED_LIFE = 3
NEED_SPACE = 4

STOP_T_FINAL = 0
STOP_PARTICLE_CAP = 1
STOP_EVENT_CAP = 2


def rng_pointers(rng):
    """(next_double, state address) of a Generator's bit generator, for the kernels: the Generator's own
    stream (``nd(st)`` is its next ``random()``), passed for a fraction of what a Generator argument costs
    to unbox.  The Generator must outlive their use."""
    c = rng.bit_generator.ctypes
    return c.next_double, c.state_address


# --------------------------------------------------------------------------
# The heap: entries ordered by (time, sequence number), unique keys
# --------------------------------------------------------------------------

@jit
def _sift_up(h_t, h_i, pos):
    """Move the entry at ``pos`` up to its place (a hole moves down instead of swaps)."""
    t = h_t[pos]
    q0 = h_i[pos, 0]
    q1 = h_i[pos, 1]
    q2 = h_i[pos, 2]
    while pos > 0:
        up = (pos - 1) >> 1
        tu = h_t[up]
        if t < tu or (t == tu and q0 < h_i[up, 0]):
            h_t[pos] = tu
            h_i[pos, 0] = h_i[up, 0]
            h_i[pos, 1] = h_i[up, 1]
            h_i[pos, 2] = h_i[up, 2]
            pos = up
        else:
            break
    h_t[pos] = t
    h_i[pos, 0] = q0
    h_i[pos, 1] = q1
    h_i[pos, 2] = q2


@jit
def _sift_down(h_t, h_i, pos, size):
    """Move the entry at ``pos`` down to its place."""
    t = h_t[pos]
    q0 = h_i[pos, 0]
    q1 = h_i[pos, 1]
    q2 = h_i[pos, 2]
    while True:
        c = 2 * pos + 1
        if c >= size:
            break
        tc = h_t[c]
        if c + 1 < size:
            tr = h_t[c + 1]
            if tr < tc or (tr == tc and h_i[c + 1, 0] < h_i[c, 0]):
                c += 1
                tc = tr
        if tc < t or (tc == t and h_i[c, 0] < q0):
            h_t[pos] = tc
            h_i[pos, 0] = h_i[c, 0]
            h_i[pos, 1] = h_i[c, 1]
            h_i[pos, 2] = h_i[c, 2]
            pos = c
        else:
            break
    h_t[pos] = t
    h_i[pos, 0] = q0
    h_i[pos, 1] = q1
    h_i[pos, 2] = q2


@jit
def heap_push(h_t, h_i, si, t, g, q):
    """Push (t, next sequence number, root g, store index q)."""
    pos = si[I_HEAP]
    h_t[pos] = t
    h_i[pos, 0] = si[I_SEQ]
    h_i[pos, 1] = g
    h_i[pos, 2] = q
    si[I_SEQ] += 1
    si[I_HEAP] = pos + 1
    _sift_up(h_t, h_i, pos)


# --------------------------------------------------------------------------
# Roots and their streams
# --------------------------------------------------------------------------

@jit
def start_roots(si, sf, t0, count, rf, ri, pi, s_t, h_t, h_i):
    """Launch up to ``count`` roots of the current pool at ``t0`` (stops when the pool is used up).

    Each gets its first known event queued (or waits for its stream to grow);
    ``sf[F_CHECK]`` becomes the min with the time up to which its stream is
    complete.  Returns the number launched.
    """
    p = si[I_POOL]
    done = 0
    while done < count and p >= 0 and si[I_NEXT] < pi[3, p]:
        j = si[I_NEXT]
        si[I_NEXT] = j + 1
        g = pi[2, p] + j
        rf[0, g] = t0
        pi[1, p] = j + 1
        valid = np.inf if pi[0, p] else t0 + rf[1, g]
        if valid < sf[F_CHECK]:
            sf[F_CHECK] = valid
        first = ri[0, g]
        if first >= 0:
            heap_push(h_t, h_i, si, t0 + s_t[first], g, first)
        elif not pi[0, p]:
            ri[3, g] = 1
            ri[2, g] = -1
        done += 1
    return done


@jit
def append_streams(si, g0, r, t, n, rf, ri, s_t, s_i, h_t, h_i):
    """Append a growth's new events (pool-local roots ``r`` ascending, then times) to the streams of the
    roots ``g0 + r``; a root that was waiting is queued at its next event, in ascending root order."""
    m = r.size
    used = si[I_STORE]
    for a in range(m):
        g = g0 + r[a]
        q = used
        used += 1
        s_t[q] = t[a]
        s_i[q, 0] = n[a]
        s_i[q, 1] = -1
        tail = ri[1, g]
        if tail >= 0:
            s_i[tail, 1] = q
        else:
            ri[0, g] = q
        ri[1, g] = q
        if (a == m - 1 or r[a + 1] != r[a]) and ri[3, g]:
            pos = ri[2, g]
            nxt = s_i[pos, 1] if pos >= 0 else ri[0, g]
            ri[3, g] = 0
            heap_push(h_t, h_i, si, rf[0, g] + s_t[nxt], g, nxt)
    si[I_STORE] = used


# --------------------------------------------------------------------------
# The event loop
# --------------------------------------------------------------------------

@jit
def run_events(si, sf, life, t_final, cap, max_events, rf, ri, pi, s_t, s_i, h_t, h_i, rec_t, rec_c):
    """Handle events in time order until the run ends (``DONE``) or Python is needed (``NEED_*``).

    An impact changes N by N_ej - 1 and moves its root to the next event of
    its stream (or leaves it waiting for a growth); a fluid event adds a grain,
    schedules the next one 1 / f_wind(N) later and launches the next root.
    """
    N = si[I_N]
    n_rec = si[I_NREC]
    n_ev = si[I_NEV]
    check = sf[F_CHECK]
    code = DONE
    while True:
        t = h_t[0]
        if t > check and check < t_final:  # (every event up to T_final known once check >= T_final)
            code = NEED_GROW
            break
        if t > t_final:
            si[I_STOP] = STOP_T_FINAL
            sf[F_TEND] = t_final
            code = DONE
            break
        if n_rec >= rec_t.size:
            code = NEED_SPACE
            break
        g = h_i[0, 1]
        if g >= 0:  # an impact
            q = h_i[0, 2]
            k = s_i[q, 0]
            N += k - 1
            rec_t[n_rec] = t
            rec_c[n_rec] = k
            n_rec += 1
            nxt = s_i[q, 1]
            if nxt >= 0:
                h_t[0] = rf[0, g] + s_t[nxt]
                h_i[0, 0] = si[I_SEQ]
                si[I_SEQ] += 1
                h_i[0, 2] = nxt
                _sift_down(h_t, h_i, 0, si[I_HEAP])
            else:
                size = si[I_HEAP] - 1
                si[I_HEAP] = size
                if size > 0:
                    h_t[0] = h_t[size]
                    for r in range(3):
                        h_i[0, r] = h_i[size, r]
                    _sift_down(h_t, h_i, 0, size)
                if not pi[0, ri[4, g]]:
                    ri[3, g] = 1
                    ri[2, g] = q
        else:  # the fluid event
            if N + 1 >= life.size:
                code = NEED_LIFE
                break
            p = si[I_POOL]
            if p < 0 or si[I_NEXT] >= pi[3, p]:
                code = NEED_POOL
                break
            N += 1
            rec_t[n_rec] = t
            rec_c[n_rec] = -1
            n_rec += 1
            t_fluid = t + life[N]
            sf[F_FLUID] = t_fluid
            h_t[0] = t_fluid
            h_i[0, 0] = si[I_SEQ]
            si[I_SEQ] += 1
            _sift_down(h_t, h_i, 0, si[I_HEAP])
            sf[F_CHECK] = check
            start_roots(si, sf, t, 1, rf, ri, pi, s_t, h_t, h_i)
            check = sf[F_CHECK]
        n_ev += 1
        if N >= cap:
            si[I_STOP] = STOP_PARTICLE_CAP
            sf[F_TEND] = t
            code = DONE
            break
        if n_ev >= max_events:
            si[I_STOP] = STOP_EVENT_CAP
            sf[F_TEND] = t
            code = DONE
            break
    si[I_N] = N
    si[I_NREC] = n_rec
    si[I_NEV] = n_ev
    sf[F_CHECK] = check
    return code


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
def _eject(e_post, e_min, i, m, energies, parent, n_ej, nd, st, fs, js):
    """Ejection Model 2 for impacts i, i+1, ... into ``energies``/``parent`` from entry m, until done or out
    of room; returns (next impact, m).  Out of room within an impact, its state is left in ``fs``/``js``
    (``js[0] = 1``) and the next call goes on from there, before any further draw (as
    :func:`trajdb.impact.ejection._sequential_into`, drawing with ``nd(st)``)."""
    n = e_post.size
    cap = energies.size
    while i < n:
        if js[0]:
            r, emax, start, imax = fs[0], fs[1], js[1], js[2]
            js[0] = 0
        else:
            r, emax, start, imax = e_post[i], -1.0, m, -1
        while r >= e_min:
            if m == cap:
                fs[0], fs[1], js[0], js[1], js[2] = r, emax, 1, start, imax
                return i, m
            r_new = r * nd(st)  # residual ~ U(0, r), Eq. (4.15)
            ex = r - r_new  # extraction, Eq. (4.11)
            if ex >= e_min:
                energies[m] = ex
                parent[m] = i
                if ex > emax:
                    emax = ex
                    imax = m
                m += 1
            r = r_new
        if imax > start:  # the largest is the rebound, Eq. (4.13), and goes first
            tmp = energies[start]
            energies[start] = energies[imax]
            energies[imax] = tmp
        n_ej[i] = m - start
        i += 1
    return i, m


@jit
def _launch(s_i, s_f, energies, parent, m, par, nd, st):
    """Angles (Eq. 4.7: theta1 of every grain, then phi1) and diameters of the m grains leaving the bed:
    (roots, rows: launch time, e1, theta1, phi1, d)."""
    th_lo, th_span, ph_lo, ph_span, d_bed = par[3], par[4], par[5], par[6], par[7]
    uf = np.empty((5, m))
    for k in range(m):
        uf[2, k] = th_lo + th_span * nd(st)
    for k in range(m):
        uf[3, k] = ph_lo + ph_span * nd(st)
    ui = np.empty(m, np.int64)
    prev = -1
    for k in range(m):
        i = parent[k]
        ui[k] = s_i[i]
        uf[0, k] = s_f[0, i]
        uf[1, k] = energies[k]
        uf[4, k] = s_f[4, i] if i != prev else d_bed  # the rebound keeps its diameter
        prev = i
    return ui, uf


@jit
def impact_uniform_sequential(s_i, s_f, par, nd, st):
    """The impacts of the selected grains (roots ``s_i``, rows ``s_f``: time, e0, theta0, phi0, d) with the
    thesis's impact model, in one pass.

    Dissipation Model 1 (alpha = a_lo + a_span u, e_post = alpha e0, Eq. 4.2),
    Ejection Model 2 (consecutive extractions, the largest first, as
    :func:`trajdb.impact.ejection._sequential_kernel`), angles of Eq. (4.7)
    (theta1 = th_lo + th_span u for every grain, then phi1), the rebound
    keeping its diameter and the ejecta the Dirac bed's ``d_bed``: the draws
    and the arithmetic of :meth:`trajdb.impact.ImpactModel.impact`.  Returns
    the grains launched (roots, rows: launch time, e1, theta1, phi1, d) and
    N_ej of each impact.

    ``par`` = (a_lo, a_span, e_min, th_lo, th_span, ph_lo, ph_span, d_bed);
    ``nd(st)`` is the Generator's next double (:func:`rng_pointers`).
    """
    a_lo, a_span, e_min = par[0], par[1], par[2]
    n = s_i.size
    e_post = np.empty(n)
    for i in range(n):
        e_post[i] = (a_lo + a_span * nd(st)) * s_f[1, i]
    cap = max(64, 4 * n)
    energies = np.empty(cap)
    parent = np.empty(cap, np.int64)
    n_ej = np.zeros(n, np.int64)
    fs = np.zeros(2)
    js = np.zeros(3, np.int64)
    i, m = _eject(e_post, e_min, 0, 0, energies, parent, n_ej, nd, st, fs, js)
    while i < n:  # out of room: twice as much, and on
        energies, parent = grow_ejecta(energies, parent, m)
        i, m = _eject(e_post, e_min, i, m, energies, parent, n_ej, nd, st, fs, js)
    ui, uf = _launch(s_i, s_f, energies, parent, m, par, nd, st)
    return ui, uf, n_ej


@jit
def generation(fe0, fth0, fph0, ft, fst, ui, uf, horizon, bound, pi_, pf, par, nd, st, ev_r, ev_t, ev_n, count):
    """:func:`land_select` then :func:`impact_uniform_sequential` of the selected grains, in one call; the
    impacts (root, time, N_ej) are written to ``ev_*`` from ``count`` on (room for every grain in flight
    is the caller's).  Returns (in flight: roots, rows), the number of impacts, (launched: roots, rows)."""
    sel, pend = land_select(fe0, fth0, fph0, ft, fst, ui, uf, horizon, bound, pi_, pf)
    s_i, s_f = sel
    li, lf, n_ej = impact_uniform_sequential(s_i, s_f, par, nd, st)
    h = s_i.size
    for a in range(h):
        ev_r[count + a] = s_i[a]
        ev_t[count + a] = s_f[0, a]
        ev_n[count + a] = n_ej[a]
    return pend[0], pend[1], h, li, lf


# --------------------------------------------------------------------------
# The end of a growth
# --------------------------------------------------------------------------

@jit
def _merge_sort(key, order, lo, hi, tk, to):
    """Stable sort of key[lo:hi] (with order[lo:hi] alongside): insertion sort of runs of 16, then
    bottom-up merges through the buffers tk, to."""
    run = 16
    for a in range(lo, hi, run):
        b = min(a + run, hi)
        for x in range(a + 1, b):
            v = order[x]
            kv = key[x]
            y = x - 1
            while y >= a and key[y] > kv:
                order[y + 1] = order[y]
                key[y + 1] = key[y]
                y -= 1
            order[y + 1] = v
            key[y + 1] = kv
    width = run
    n = hi - lo
    src_k, src_o, dst_k, dst_o = key, order, tk, to
    while width < n:
        for a in range(lo, hi, 2 * width):
            mid = min(a + width, hi)
            b = min(a + 2 * width, hi)
            i, j, w = a, mid, a
            while i < mid and j < b:
                if src_k[j] < src_k[i]:
                    dst_k[w] = src_k[j]
                    dst_o[w] = src_o[j]
                    j += 1
                else:
                    dst_k[w] = src_k[i]
                    dst_o[w] = src_o[i]
                    i += 1
                w += 1
            while i < mid:
                dst_k[w] = src_k[i]
                dst_o[w] = src_o[i]
                i += 1
                w += 1
            while j < b:
                dst_k[w] = src_k[j]
                dst_o[w] = src_o[j]
                j += 1
                w += 1
        src_k, src_o, dst_k, dst_o = dst_k, dst_o, src_k, src_o
        width *= 2
    if src_k is not key:
        for x in range(lo, hi):
            key[x] = src_k[x]
            order[x] = src_o[x]


@jit
def _sort_by_root_then_time(r, t, k):
    """The permutation that sorts (r, t) by root then time, ties kept in their order
    (``np.lexsort((t, r))``): a counting sort on the roots 0 .. k-1, then a stable sort of each root's
    times (insertion for a few, merge sort beyond)."""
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
    tk = np.empty(0)
    to = np.empty(0, np.int64)
    for j in range(k):
        lo = count[j]
        hi = count[j + 1]
        if hi - lo <= 48:  # most roots: a few events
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
            if tk.size < m:
                tk = np.empty(m)
                to = np.empty(m, np.int64)
            _merge_sort(key, order, lo, hi, tk, to)
    return order


@jit
def finish_growth(si, g0, k, ev_r, ev_t, ev_n, count, bound, horizon, ui, utl, pi_, pf, rf, ri, s_t, s_i, h_t,
                  h_i):
    """The end of a growth of the pool of roots g0 .. g0 + k - 1.

    Its streams are complete up to ``bound``, or to a root's first launch not
    flown (roots ``ui``, launch times ``utl``: the growth stopped at the
    budget), which becomes ``rf[1]``.  The ``count`` events in ``ev_*``
    (pool-local roots, relative times, N_ej) within that are appended to the
    streams in (root, time) order (:func:`append_streams`); the others are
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
    order = _sort_by_root_then_time(rn, tn, k)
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
