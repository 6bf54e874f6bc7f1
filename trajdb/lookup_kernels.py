"""Numba kernels of :class:`trajdb.surrogate.TrajectoryLookup`: multilinear interpolation in a database.

The packed arrays are those of :mod:`trajdb.lookup_layout`.  One kernel,
:func:`lookup`, serves the whole database (2^n corners, n the axes of more
than one node: 32 for ``data/surrogate.nc``) and the tables that
:meth:`TrajectoryLookup.fixed` pre-interpolates at one (d, u*, z0) (8
corners, a table that stays in cache).  Per query, in two stages a few
queries apart: locate the cell and prefetch its corners; then sum the
corners (:func:`~trajdb.lookup_ir.corner_sum`: a node's eight channels as
one vector).  The outputs of a block of 64 queries are then computed in
loops over the block (:func:`block_outputs`), only those asked
for; atan2 there is the branch-free :func:`~trajdb.lookup_vmath.vatan2`,
which LLVM vectorises (exp, log, sin and cos are libm's).  Large
batches on a table larger than the caches are first sorted by cell
(:func:`~trajdb.lookup_cells.sort_queries`).

Scalar helpers only (inlined): a helper taking arrays is not inlined by LLVM
and pays an atomic reference count per array and call, more than the
interpolation itself.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from trajdb._jit import jit, jit_parallel
from trajdb.lookup_cells import (all_equal, locate, log_array, reduce_fixed, sort_queries,  # noqa: F401
                                 unsort_results, wrap_phi)
from trajdb.lookup_ir import corner_sum, prefetch
from trajdb.lookup_layout import (AX_D, AX_E1, AX_PHI1, AX_THETA1, AX_USTAR, AX_Z0, FP_G, FP_HI,  # noqa: F401
                                  FP_INV, FP_LO, FP_RHO, FP_SIZE, FP_T0, IP_AOFF, IP_BOFF, IP_LEN, IP_NB,
                                  IP_SIZE, IP_STRIDE, N_AXES, N_CHANNELS, STATUS_OUTSIDE, active_axes,
                                  aligned_empty, axis_bins, pack_grid)
from trajdb.lookup_vmath import vatan2
from trajdb.physics import particle_mass_kernel

# --------------------------------------------------------------------------
# The kernel
# --------------------------------------------------------------------------

#: queries in flight: the corners of query k + _AHEAD are prefetched while query k is interpolated
_AHEAD = 3
_RING = 8  # a power of two > _AHEAD
#: queries whose channels are interpolated (scalar code) before their outputs are computed (vector code)
BLOCK = 64
#: tables larger than this are prefetched
PREFETCH_BYTES = 1 << 20
#: rows of the block buffer after the eight channels: the vacuum flight time T, v sin(theta1), the apex H
B_TVAC, B_VSIN, B_HVAC = N_CHANNELS, N_CHANNELS + 1, N_CHANNELS + 2
N_BUF = N_CHANNELS + 3


@jit
def block_outputs(e1, th, buf, mass, s, m, g, rows, out):
    """Outputs of queries s <= i < s + m from their interpolated channels ``buf[:, i - s]`` (flipped already),
    grain masses ``mass[i - s]``: one loop per output asked for (``rows[c] >= 0``)."""
    r0, r1, r2, r3, r4, r5, r6 = rows[0], rows[1], rows[2], rows[3], rows[4], rows[5], rows[6]
    if r0 >= 0:
        o = out[r0]
        for j in range(m):
            o[s + j] = e1[s + j] * math.exp(buf[0, j])
    if r1 >= 0:
        o = out[r1]
        for j in range(m):
            a1 = buf[1, j]
            a2 = buf[2, j]
            o[s + j] = math.degrees(vatan2(math.sqrt(a1 * a1 + a2 * a2), buf[3, j]))
    if r2 >= 0:
        o = out[r2]
        for j in range(m):
            p0 = math.degrees(vatan2(buf[2, j], buf[1, j]))
            o[s + j] = p0 + 360.0 if p0 <= -180.0 else p0
    if r3 >= 0 or r4 >= 0 or r5 >= 0 or r6 >= 0:
        # the vacuum flight of the ejection: speed v, flight time tvac, apex hvac (rows B_TVAC, B_VSIN, B_HVAC of buf)
        for j in range(m):
            v = math.sqrt(2.0 * e1[s + j] / mass[j])
            t = math.radians(th[s + j])
            vz = v * math.cos(t)
            buf[B_TVAC, j] = 2.0 * vz / g
            buf[B_VSIN, j] = v * math.sin(t)
            buf[B_HVAC, j] = vz * vz / (2.0 * g)
        if r3 >= 0:
            o = out[r3]
            for j in range(m):
                o[s + j] = buf[4, j] * buf[B_TVAC, j]
        if r4 >= 0:
            o = out[r4]
            for j in range(m):
                o[s + j] = buf[5, j] * buf[B_VSIN, j] * buf[B_TVAC, j]
        if r5 >= 0:
            o = out[r5]
            for j in range(m):
                o[s + j] = buf[6, j] * buf[B_VSIN, j] * buf[B_TVAC, j]
        if r6 >= 0:
            o = out[r6]
            for j in range(m):
                o[s + j] = buf[7, j] * buf[B_HVAC, j]


@jit
def lookup(e1, th, ph, d, us, z0, steps, mirror, ip, fp, axis, bins, table, rows, out, status, i0, i1, act_t):
    """Interpolate queries i0 <= i < i1: the outputs asked for (``rows[c] >= 0``: output c into
    ``out[rows[c]]``) and the status.

    ``steps[k]`` is 0 where input k (3, 4, 5: d, u*, z0) is a single value (a length-1 array), 1 otherwise.
    ``act_t``: :func:`active_axes` of the grid; axes of one node are not interpolated (2^n_active corners).
    A query with a NaN input gets NaN outputs and status 1 (as at a node that did not land).  A query is
    located and its corners prefetched ``_AHEAD`` queries before it is interpolated, so that the memory
    latency of a table larger than the caches overlaps the arithmetic; its channels go to a block buffer,
    and the outputs of a block are computed in loops over the block (:func:`block_outputs`).  Returns the
    number of queries outside the grid (status 3, NaN outputs).
    """
    rho_s = fp[FP_RHO]
    g = fp[FP_G]
    # per call: the active axes, the corners' offsets from the cell's base node
    n_act = len(act_t) - 1  # a compile-time constant: one specialisation per number of active axes
    act = np.empty(N_AXES, dtype=np.int64)
    for a in range(n_act):
        act[a] = act_t[a]
    n_c = 1 << n_act
    off = np.zeros(n_c, dtype=np.int64)
    for j in range(n_c):
        for a in range(n_act):
            if (j >> a) & 1:
                off[j] += ip[IP_STRIDE + act[a]]
    # the active axes' parameters, side by side (one load each in the query loop)
    a_lo = np.empty(n_act, dtype=np.int64)
    a_n = np.empty(n_act, dtype=np.int64)
    a_boff = np.empty(n_act, dtype=np.int64)
    a_nb = np.empty(n_act, dtype=np.int64)
    a_stride = np.empty(n_act, dtype=np.int64)
    a_t0 = np.empty(n_act)
    a_inv = np.empty(n_act)
    a_first = np.empty(n_act)
    a_last = np.empty(n_act)
    for a in range(n_act):
        k = act[a]
        a_lo[a] = ip[IP_AOFF + k]
        a_n[a] = ip[IP_LEN + k]
        a_boff[a] = ip[IP_BOFF + k]
        a_nb[a] = ip[IP_NB + k]
        a_stride[a] = ip[IP_STRIDE + k]
        a_t0[a] = fp[FP_T0 + k]
        a_inv[a] = fp[FP_INV + k]
        a_first[a] = axis[a_lo[a]]
        a_last[a] = axis[a_lo[a] + a_n[a] - 1]
    log_d = ip[IP_LEN + AX_D] > 1
    log_z0 = ip[IP_LEN + AX_Z0] > 1
    lo_bound = fp[FP_LO:FP_LO + N_AXES].copy()
    hi_bound = fp[FP_HI:FP_HI + N_AXES].copy()
    s3, s4, s5 = steps[AX_D], steps[AX_USTAR], steps[AX_Z0]
    flat = table.reshape(-1)
    n_ch = table.shape[1]
    big_table = table.shape[0] * n_ch * 8 > PREFETCH_BYTES  # a table that fits in L2 is not prefetched
    ring_base = np.zeros(_RING, dtype=np.int64)
    ring_bad = np.zeros(_RING, dtype=np.int64)
    ring_flip = np.zeros(_RING, dtype=np.bool_)
    ring_w = np.zeros((_RING, N_AXES))
    wc = np.empty(n_c)
    xs = np.empty(N_AXES)
    buf = np.empty((N_BUF, BLOCK))
    mass = np.empty(BLOCK)
    logs = np.zeros((3, BLOCK))  # log e1, log d, log z0 of the block stage 1 is in (a vectorised loop)
    count = i1 - i0
    n_out = 0
    for p in range(-_AHEAD, count):
        # -- stage 1: locate query p + _AHEAD, prefetch its corners
        q = p + _AHEAD
        if q < count:
            slot = q & (_RING - 1)
            i = i0 + q
            jq = q % BLOCK
            if jq == 0:
                m = min(BLOCK, count - q)
                for j in range(m):
                    logs[0, j] = math.log(e1[i + j])
                if log_d:
                    if s3:
                        for j in range(m):
                            logs[1, j] = math.log(d[i + j])
                    else:
                        logs[1, :m] = math.log(d[0])
                if log_z0:
                    if s5:
                        for j in range(m):
                            logs[2, j] = math.log(z0[i + j])
                    else:
                        logs[2, :m] = math.log(z0[0])
            q_p, flip = wrap_phi(ph[i], mirror)
            ring_flip[slot] = flip
            xs[AX_E1] = e1[i]
            xs[AX_THETA1] = th[i]
            xs[AX_PHI1] = q_p
            xs[AX_D] = d[i * s3]
            xs[AX_USTAR] = us[i * s4]
            xs[AX_Z0] = z0[i * s5]
            # bit 0: outside the grid (status 3); bit 1: a NaN input (NaN outputs, status 1, as a NaN node)
            bad = 0
            for k in range(N_AXES):
                x = xs[k]
                bad |= (x < lo_bound[k]) | (x > hi_bound[k]) | ((x != x) << 1)
            ring_bad[slot] = bad
            if bad == 0:
                # the axes' transforms (log e1, log d, log z0), then the cells
                xs[AX_E1] = logs[0, jq]
                xs[AX_D] = logs[1, jq]
                xs[AX_Z0] = logs[2, jq]
                base = 0
                for a in range(n_act):
                    x = xs[act[a]]
                    # locate(), inlined
                    n = a_n[a]
                    lo = a_lo[a]
                    c = 0
                    w = 0.0
                    if x > a_first[a]:
                        if x >= a_last[a]:
                            c = n - 2
                            w = 1.0
                        else:
                            u = (x - a_t0[a]) * a_inv[a]
                            nb = a_nb[a]
                            jb = 0
                            if u >= nb:
                                jb = nb - 1
                            elif u > 0.0:
                                jb = int(u)
                            c = bins[a_boff[a] + jb]
                            if axis[lo + c + 1] <= x:
                                c += 1
                            if axis[lo + c] > x or axis[lo + c + 1] <= x:
                                lo_ = lo
                                hi_ = lo + n - 1
                                while hi_ - lo_ > 1:
                                    mid = (lo_ + hi_) >> 1
                                    if axis[mid] <= x:
                                        lo_ = mid
                                    else:
                                        hi_ = mid
                                c = lo_ - lo
                            ax0 = axis[lo + c]
                            w = (x - ax0) / (axis[lo + c + 1] - ax0)
                    base += c * a_stride[a]
                    ring_w[slot, a] = w
                ring_base[slot] = base
                if big_table:
                    for j in range(n_c):
                        prefetch(flat, (base + off[j]) * n_ch)
        if p < 0:
            continue
        # -- stage 2: interpolate query p into column jb of the block buffer
        slot = p & (_RING - 1)
        i = i0 + p
        jb = p % BLOCK
        mass[jb] = particle_mass_kernel(d[i * s3], rho_s)
        if ring_bad[slot]:
            for c in range(N_CHANNELS):
                buf[c, jb] = np.nan
            if ring_bad[slot] & 1:
                status[i] = STATUS_OUTSIDE
                n_out += 1
            else:
                status[i] = 1
        else:
            # corner weights, one active axis at a time (bit a of a corner: the upper node of active axis a)
            wc[0] = 1.0
            cnt = 1
            for a in range(n_act):
                w = ring_w[slot, a]
                for j in range(cnt):
                    wc[j + cnt] = wc[j] * w
                    wc[j] *= 1.0 - w
                cnt *= 2
            a0, a1, a2, a3, a4, a5, a6, a7 = corner_sum(flat, ring_base[slot], off, wc, n_c)
            if ring_flip[slot]:  # mirror symmetry: y and phi0 change sign
                a2 = -a2
                a6 = -a6
            buf[0, jb] = a0
            buf[1, jb] = a1
            buf[2, jb] = a2
            buf[3, jb] = a3
            buf[4, jb] = a4
            buf[5, jb] = a5
            buf[6, jb] = a6
            buf[7, jb] = a7
            status[i] = 1 if math.isnan(a0) else 0
        if jb == BLOCK - 1 or p == count - 1:
            block_outputs(e1, th, buf, mass, i - jb, jb + 1, g, rows, out)
    return n_out


_CHUNK = 4096


def _chunks(e1, th, ph, d, us, z0, steps, mirror, ip, fp, axis, bins, table, rows, out, status, act_t):
    n = e1.shape[0]
    n_chunks = (n + _CHUNK - 1) // _CHUNK
    cnt = np.zeros(n_chunks, dtype=np.int64)
    for c in prange(n_chunks):
        cnt[c] = lookup(e1, th, ph, d, us, z0, steps, mirror, ip, fp, axis, bins, table, rows, out, status,
                        c * _CHUNK, min(n, (c + 1) * _CHUNK), act_t)
    return cnt.sum()


#: all cores (``TrajectoryLookup(..., parallel=True)``)
lookup_parallel = jit_parallel(_chunks)
