"""The compiled steps of a stochastic lookup (:mod:`trajdb.stochastic_lookup`), in one place.

Every step of a draw is one kernel here, composed both by
:meth:`trajdb.stochastic_lookup.StochasticLookup.impact_arrays` (any query) and by the compiled DES with
wind feedback on a stochastic wind family (:func:`draw_at_state`, called from
:mod:`trajdb.simulate.des_feedback_kernels` with the run's Generator), so both give the same numbers to the
bit:

* :func:`scale_channels` / :func:`unscale_channels`: the seven vacuum-scaled channels of
  :data:`trajdb.stochastic_db.CHANNELS` and back (the drag-free flight of the ejection, :func:`vacuum_scale`);
  :func:`trajdb.stochastic_db.to_scaled` and ``from_scaled`` are these kernels, so a database is built and
  read with one rule;
* :func:`prepare_queries`: the phi1 mirror, the inside test (a relative tolerance of the axis span) and the
  interpolation coordinates (log e1, theta1, |phi1|, log d, u*, log z0);
* :func:`draw_rows` (:data:`draw_kernel`, :data:`draw_kernel_serial`): the corner, the realisation and its
  levels from a query's uniforms, then the displacement interpolation of the node quantile functions
  (steps 2-4 of :mod:`trajdb.stochastic_lookup`);
* :func:`finish_rows`: the status rules (a channel not finite: 1; outside: 3, NaN), the mirror back, the
  outputs.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from trajdb._jit import jit, jit_parallel
from trajdb.lookup_ir import prefetch
from trajdb.lookup_kernels import lookup
from trajdb.physics import Physics, particle_mass

__all__ = ["CHANNELS", "OUTPUTS", "vacuum_scales", "to_scaled", "from_scaled", "vacuum_scale", "scale_channels",
           "unscale_channels", "prepare_queries", "kernel_quantiles", "draw_kernel", "draw_kernel_serial",
           "finish_rows", "draw_at_state", "N_CH", "N_UNIFORMS", "STATUS_OUTSIDE", "LOG_AXES", "KERNEL_DTYPE"]

#: The seven channels (scaled outputs, :mod:`trajdb.stochastic_db`) and the output each one carries.
CHANNELS = ("log_gain", "theta0", "phi0", "t_over_tvac", "x_over_lvac", "y_over_lvac", "zmax_over_hvac")
OUTPUTS = ("e0", "theta0", "phi0", "t_impact", "x_impact", "y_impact", "z_max")
#: channels of a draw, and the uniforms of one query (the corner, the realisation, one jitter per channel)
N_CH = 7
N_UNIFORMS = 2 + N_CH
STATUS_OUTSIDE = 3
#: the quantile table's type in the draws (:func:`kernel_quantiles`): float32 halves the table the draws read
#: at random (their cost is its cache misses); each node's quantile function is held from its first level
#: (float64), so the rounding is 2**-24 of the node's own range (tests/test_stochastic_lookup.py)
KERNEL_DTYPE = np.float32
#: the axes interpolated in log (e1, d, z0), in the order of trajdb.grid.AXES
LOG_AXES = (True, False, False, True, False, True)


@jit
def vacuum_scale(e1, theta1, m, g):
    """(T [s], L [m], H [m]): time, horizontal range and apex of the drag-free flight of an ejection of energy
    e1 [J] at theta1 [degree] from the vertical, of a grain of mass m [kg] under gravity g [m s-2]."""
    v = math.sqrt(2.0 * e1 / m)
    th = theta1 * (math.pi / 180.0)
    c = math.cos(th)
    tvac = 2.0 * v * c / g
    return tvac, v * math.sin(th) * tvac, (v * c) * (v * c) / (2.0 * g)


@jit
def scale_channels(e0, theta0, phi0, t, x, y, zmax, e1, theta1, m, g, out):
    """The channels ``out`` (7, n) of the outputs of n ejections (e1, theta1, mass m: arrays of n)."""
    for i in range(e0.size):
        tv, lv, hv = vacuum_scale(e1[i], theta1[i], m[i], g)
        out[0, i] = math.log(e0[i] / e1[i])
        out[1, i] = theta0[i]
        out[2, i] = phi0[i]
        out[3, i] = t[i] / tv
        out[4, i] = x[i] / lv
        out[5, i] = y[i] / lv
        out[6, i] = zmax[i] / hv


@jit
def unscale_channels(ch, e1, theta1, m, g, out):
    """The outputs ``out`` (7, n: e0, theta0, phi0, t_impact, x_impact, y_impact, z_max) of the channels ``ch``
    (7, n) of n ejections: the inverse of :func:`scale_channels`."""
    for i in range(e1.size):
        tv, lv, hv = vacuum_scale(e1[i], theta1[i], m[i], g)
        out[0, i] = math.exp(ch[0, i]) * e1[i]
        out[1, i] = ch[1, i]
        out[2, i] = ch[2, i]
        out[3, i] = ch[3, i] * tv
        out[4, i] = ch[4, i] * lv
        out[5, i] = ch[5, i] * lv
        out[6, i] = ch[6, i] * hv


@jit
def prepare_queries(cols, lo, hi, tol, phi_mirror, q, inside, mirror, xs):
    """For the queries ``cols`` (6, n: e1, theta1, phi1, d, u*, z0 in SI units and degrees): ``xs`` (6, n) the
    same with phi1 wrapped to [-180, 180) and, where the grid holds phi1 >= 0 only and it is negative, mirrored
    (``mirror``); ``inside`` (every coordinate within [lo[k] - tol[k], hi[k] + tol[k]], the bounds of axis k)
    and ``q`` (6, n) the interpolation coordinates (:data:`LOG_AXES` in log; a query outside on any axis gets
    the first nodes: its draw is not used)."""
    n = cols.shape[1]
    for r in range(n):
        for k in range(6):
            xs[k, r] = cols[k, r]
        p = (xs[2, r] + 180.0) % 360.0 - 180.0
        mr = phi_mirror and p < 0.0
        mirror[r] = mr
        xs[2, r] = -p if mr else p
        ok = True
        for k in range(6):
            ok = ok and xs[k, r] >= lo[k] - tol[k] and xs[k, r] <= hi[k] + tol[k]
        inside[r] = ok
        for k in range(6):
            v = xs[k, r] if ok else lo[k]
            q[k, r] = math.log(v) if LOG_AXES[k] else v


#: rows of a batch drawn by one task of the threaded kernel (its work arrays set up once)
_CHUNK = 64
#: rows located together before their sums (:func:`draw_rows`)
_GROUP = 8


@jit
def _cell(x, a, lo, L):
    """Lower node i (0 .. L-2) of the cell of x on the axis a[lo:lo + L] (the last node with a[i] <= x,
    clamped) and the weight of its upper node, clamped to [0, 1]."""
    i, j = 0, L
    while j - i > 1:  # a[i] <= x < a[j], with a[L] = +inf
        h = (i + j) >> 1
        if a[lo + h] <= x:
            i = h
        else:
            j = h
    if i > L - 2:
        i = L - 2
    w = (x - a[lo + i]) / (a[lo + i + 1] - a[lo + i])
    return i, min(max(w, 0.0), 1.0)


@jit
def draw_rows(q, ax_vals, ax_off, lengths, strides, qtab, ranks, node_bad, off, cq, v, out, status, r0, r1):
    """Channels ``out`` (n, C) and ``status`` (n,) of the queries ``q`` (6, n; :func:`prepare_queries`) for the
    uniforms ``v`` (n, 2 + 7; C <= 7: the first C channels are drawn, each from its own uniform): steps 2-4
    of :mod:`trajdb.stochastic_lookup`.  Node k's quantile function of channel i at level l is
    ``off[k, i] + qtab[k, i, l]`` (:func:`kernel_quantiles`: ``qtab`` (nodes, C, Q) of any float type, the
    sums float64), the center's channels at the node already subtracted in ``off`` (nodes, C); ``cq``
    (n, C): the center's channels at the queries (zeros: no center).  Rows r0 <= r < r1.

    The corners of a query's cell are those of the axes of more than one node (an axis of one node has weight
    1 on it), in the order of their bits (axis k: bit k), each of weight the product over those axes in axis
    order; a corner of weight 0 is not read.  Rows go in groups of :data:`_GROUP`: each row's corners and
    levels first, the table's lines they will read prefetched, then the group's sums (a table larger than
    the caches is read with its misses overlapping; each row's arithmetic is the same)."""
    nc = cq.shape[1]
    nq = qtab.shape[2]
    m = ranks.shape[1]
    flat = qtab.reshape(-1)
    act = np.empty(6, np.int64)
    n_act = 0
    for k in range(6):
        if lengths[k] > 1:
            act[n_act] = k
            n_act += 1
    n_c = 1 << n_act
    wt = np.empty(n_act)
    cw = np.empty((_GROUP, n_c))
    cn = np.empty((_GROUP, n_c), np.int64)
    nzs = np.empty(_GROUP, np.int64)
    pos = np.empty((_GROUP, nc), np.int64)
    frac = np.empty((_GROUP, nc))
    for g0 in range(r0, r1, _GROUP):
        g1 = min(r1, g0 + _GROUP)
        for r in range(g0, g1):
            s = r - g0
            node0 = 0
            for a in range(n_act):
                k = act[a]
                i, w = _cell(q[k, r], ax_vals, ax_off[k], lengths[k])
                wt[a] = w
                node0 += i * strides[k]
            bad = False
            cum = 0.0
            sel = -1
            last = 0
            nz = 0
            for c in range(n_c):
                w = 1.0
                node = node0
                for a in range(n_act):
                    if (c >> a) & 1:
                        w *= wt[a]
                        node += strides[act[a]]
                    else:
                        w *= 1.0 - wt[a]
                if w == 0.0:
                    continue
                if node_bad[node]:
                    bad = True
                    break
                cw[s, nz] = w
                cn[s, nz] = node
                nz += 1
                cum += w
                if sel < 0 and v[r, 0] < cum:
                    sel = node
                last = node
            if bad:
                nzs[s] = -1
                status[r] = 1
                for i in range(nc):
                    out[r, i] = np.nan
                continue
            nzs[s] = nz
            if sel < 0:  # v0 above the rounded sum of the weights
                sel = last
            j = min(int(v[r, 1] * m), m - 1)
            for i in range(nc):
                x = (ranks[sel, j, i] + v[r, 2 + i]) / m * (nq - 1)
                jj = min(int(x), nq - 2)
                pos[s, i] = jj
                frac[s, i] = x - jj
            for c in range(nz):
                for i in range(nc):
                    prefetch(flat, (cn[s, c] * nc + i) * nq + pos[s, i])
        for r in range(g0, g1):
            s = r - g0
            if nzs[s] < 0:
                continue
            for i in range(nc):
                out[r, i] = cq[r, i]
            for c in range(nzs[s]):
                w = cw[s, c]
                node = cn[s, c]
                for i in range(nc):
                    jj = pos[s, i]
                    out[r, i] += w * ((1.0 - frac[s, i]) * qtab[node, i, jj] + frac[s, i] * qtab[node, i, jj + 1]
                                      + off[node, i])
            status[r] = 0


def kernel_quantiles(qtab, cnode):
    """(qk, off): the quantile table ``qtab`` (nodes, C, Q, float64) as the draws read it (:func:`draw_rows`):
    each node's quantile function less its first level, of type :data:`KERNEL_DTYPE` (``qk``), and that level
    less the center's channels at the node ``cnode`` (nodes, C; zeros: no center) in float64 (``off``)."""
    base = qtab[:, :, 0]
    return (np.ascontiguousarray(qtab - base[:, :, None], dtype=KERNEL_DTYPE),
            np.ascontiguousarray(base - cnode, dtype=np.float64))


@jit_parallel
def draw_kernel(q, ax_vals, ax_off, lengths, strides, qtab, ranks, node_bad, off, cq, v, out, status):
    """:func:`draw_rows` of every row, in tasks of :data:`_CHUNK` rows on all threads."""
    n = cq.shape[0]
    for t in prange((n + _CHUNK - 1) // _CHUNK):
        draw_rows(q, ax_vals, ax_off, lengths, strides, qtab, ranks, node_bad, off, cq, v, out, status, t * _CHUNK,
                  min(n, (t + 1) * _CHUNK))


@jit
def draw_kernel_serial(q, ax_vals, ax_off, lengths, strides, qtab, ranks, node_bad, off, cq, v, out, status):
    """:func:`draw_rows` of every row on one thread: a small batch (the DES's launches) costs less than waking
    the threads, and the numbers are the same."""
    draw_rows(q, ax_vals, ax_off, lengths, strides, qtab, ranks, node_bad, off, cq, v, out, status, 0,
              cq.shape[0])


@jit
def finish_rows(ch, status, inside, mirror, e1, theta1, m, g, out):
    """The outputs ``out`` (7, n; :func:`unscale_channels`) of the drawn channels ``ch`` (n, C; C <= 7: the
    first C, the outputs of the others NaN), and their status: 1 where a drawn channel is not finite (the
    center did not land there), :data:`STATUS_OUTSIDE` and NaN outside the grid; phi0 and y_impact change
    sign where the query was mirrored."""
    n = e1.size
    nd = ch.shape[1]
    cht = np.empty((N_CH, n))
    for r in range(n):
        fin = True
        for i in range(nd):
            fin = fin and np.isfinite(ch[r, i])
        if status[r] == 0 and not fin:
            status[r] = 1
        if not inside[r]:
            status[r] = STATUS_OUTSIDE
        for i in range(N_CH):
            cht[i, r] = ch[r, i] if (inside[r] and i < nd) else np.nan
        if mirror[r]:
            cht[2, r] = -cht[2, r]
            cht[5, r] = -cht[5, r]
    unscale_channels(cht, e1, theta1, m, g, out)


@jit
def draw_at_state(rng, e1, theta1, phi1, d, ustar, z0, m, g, sto, center, out, status, n_draw=N_CH):
    """One random impact of each of n ejections (e1 [J], theta1, phi1 [degree]: arrays of n) at one (d, u*,
    z0) [m, m s-1, m] and grain mass m [kg], as :meth:`~trajdb.stochastic_lookup.StochasticLookup.impact_arrays`
    draws it: uniforms ``rng.random((n, 9))`` first, then the steps of this module, the center's channels
    from its own lookup kernel (:func:`trajdb.lookup_kernels.lookup` on its packed grid, :func:`scale_channels`).

    ``sto``: (ax_vals, ax_off, lengths, strides, lo, hi, tol, phi_mirror, qtab, ranks, node_bad, off) of the
    stochastic table (``qtab``, ``off``: :func:`kernel_quantiles`); ``center``: (has_center, mirror, ip, fp,
    axis, bins, table, rows, cidx, act) of its center (``cidx``: the rows of e0 ... z_max in the center
    lookup's outputs).  Fills ``out`` (7, n) and ``status`` (n).  ``n_draw``: the first outputs drawn (the
    DES keeps five: the others' table reads are skipped, NaN; the uniforms and the drawn outputs are the same
    to the bit as with all seven)."""
    ax_vals, ax_off, lengths, strides, lo, hi, tol, phi_mirror, qtab, ranks, node_bad, off = sto
    has_center, c_mirror, ip, fp, axis, bins, table, rows, cidx, act = center
    n = e1.size
    v = rng.random(n * N_UNIFORMS).reshape(n, N_UNIFORMS)  # the draw order: one block per query, in query order
    cols = np.empty((6, n))
    for r in range(n):
        cols[0, r] = e1[r]
        cols[1, r] = theta1[r]
        cols[2, r] = phi1[r]
        cols[3, r] = d
        cols[4, r] = ustar
        cols[5, r] = z0
    q = np.empty((6, n))
    inside = np.empty(n, np.bool_)
    mirror = np.empty(n, np.bool_)
    prepare_queries(cols, lo, hi, tol, phi_mirror, q, inside, mirror, cols)  # in place: cols is this call's
    mm = np.full(n, m)
    cq = np.zeros((n, n_draw))
    if has_center:
        ph = q[2].copy()  # phi1 wrapped and mirrored (the phi1 axis is not in log)
        res = np.empty((rows.size, n))
        cst = np.empty(n, np.int8)
        steps = np.array([1, 1, 1, 0, 0, 0], np.int64)
        lookup(e1, theta1, ph, np.array([d]), np.array([ustar]), np.array([z0]), steps, c_mirror, ip, fp, axis,
               bins, table, rows, res, cst, 0, n, act)
        sc = np.empty((N_CH, n))
        scale_channels(res[cidx[0]], res[cidx[1]], res[cidx[2]], res[cidx[3]], res[cidx[4]], res[cidx[5]],
                       res[cidx[6]], e1, theta1, mm, g, sc)
        for r in range(n):
            if inside[r]:
                for i in range(n_draw):
                    cq[r, i] = sc[i, r] if cst[r] == 0 else np.nan
    ch = np.empty((n, n_draw))
    draw_kernel_serial(q, ax_vals, ax_off, lengths, strides, qtab, ranks, node_bad, off, cq, v, ch, status)
    finish_rows(ch, status, inside, mirror, e1, theta1, mm, g, out)


# -- numpy in, numpy out ---------------------------------------------------------
def _columns(*arrays):
    """The arrays broadcast together, each a contiguous 1-D float column, and their common shape."""
    b = np.broadcast_arrays(*(np.asarray(a, float) for a in arrays))
    return [np.ascontiguousarray(a).ravel() for a in b], b[0].shape


def vacuum_scales(e1, theta1, d, physics: Physics):
    """(T [s], L [m], H [m]): time, horizontal range and apex of the drag-free flight of the ejection
    (:func:`vacuum_scale`)."""
    (e, th, dd), shape = _columns(e1, theta1, d)
    out = np.empty((3, e.size))
    _vacuum_rows(e, th, particle_mass(dd, physics), physics.g, out)
    return tuple(o.reshape(shape) for o in out)


@jit
def _vacuum_rows(e1, theta1, m, g, out):
    for i in range(e1.size):
        out[0, i], out[1, i], out[2, i] = vacuum_scale(e1[i], theta1[i], m[i], g)


def to_scaled(out: dict, e1, theta1, d, physics: Physics) -> np.ndarray:
    """The channels (:data:`CHANNELS`, first axis) of the outputs ``out`` of ejections (e1, theta1, d)
    (:func:`trajdb.stochastic_kernels.scale_channels`)."""
    cols, shape = _columns(*(out[k] for k in OUTPUTS), e1, theta1, d)
    ch = np.empty((len(CHANNELS), cols[0].size))
    scale_channels(*cols[:9], particle_mass(cols[9], physics), physics.g, ch)
    return ch.reshape((len(CHANNELS), *shape))


def from_scaled(ch: np.ndarray, e1, theta1, d, physics: Physics) -> dict[str, np.ndarray]:
    """The outputs of channels ``ch`` (:data:`CHANNELS` on the first axis): the inverse of :func:`to_scaled`
    (:func:`trajdb.stochastic_kernels.unscale_channels`)."""
    ch = np.asarray(ch, float)
    cols, shape = _columns(*ch, e1, theta1, d)
    out = np.empty((len(OUTPUTS), cols[0].size))
    unscale_channels(np.ascontiguousarray(cols[:len(CHANNELS)]), *cols[len(CHANNELS):len(CHANNELS) + 2],
                        particle_mass(cols[-1], physics), physics.g, out)
    return {k: out[i].reshape(shape) for i, k in enumerate(OUTPUTS)}
