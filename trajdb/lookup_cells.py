"""Cells of the lookup's grid and the set-up around the kernel: the cell of a value on an axis, the order
of a batch by cell (and back), the table at a fixed (d, u*, z0), the log transform and a constant check."""

from __future__ import annotations

import math

import numpy as np

from trajdb._jit import jit
from trajdb.lookup_ir import prefetch
from trajdb.lookup_layout import (AX_D, AX_E1, AX_PHI1, AX_THETA1, AX_USTAR, AX_Z0, FP_INV, FP_T0, IP_AOFF,
                                  IP_BOFF, IP_LEN, IP_NB, N_CHANNELS)


@jit
def wrap_phi(ph, mirror):
    """phi1 into (-180, 180]; mirrored onto [0, 180] when the grid holds phi1 >= 0 only: (phi, flipped)."""
    if ph < -180.0 or ph > 180.0:
        ph = (ph + 180.0) % 360.0 - 180.0
    if ph == -180.0:
        ph = 180.0
    flip = mirror and ph < 0.0
    if flip:
        ph = -ph
    return ph, flip


@jit
def locate(axis, bins, ip, fp, k, x):
    """Cell index i and upper weight w of ``x`` on axis ``k``: axis[i] <= x < axis[i+1], clamped at the ends
    (the same cell and weight, bit for bit, as a binary search).  For setup code: the kernels inline it."""
    n = ip[IP_LEN + k]
    lo = ip[IP_AOFF + k]
    i = 0
    w = 0.0
    if n > 1 and x > axis[lo]:
        if x >= axis[lo + n - 1]:
            i = n - 2
            w = 1.0
        else:
            u = (x - fp[FP_T0 + k]) * fp[FP_INV + k]
            nb = ip[IP_NB + k]
            j = 0
            if u >= nb:
                j = nb - 1
            elif u > 0.0:  # (False for NaN)
                j = int(u)
            i = bins[ip[IP_BOFF + k] + j]
            if axis[lo + i + 1] <= x:
                i += 1
            if axis[lo + i] > x or axis[lo + i + 1] <= x:  # never on the shipped grids: binary search
                a = lo
                b = lo + n - 1
                while b - a > 1:
                    mid = (a + b) >> 1
                    if axis[mid] <= x:
                        a = mid
                    else:
                        b = mid
                i = a - lo
            a0 = axis[lo + i]
            w = (x - a0) / (axis[lo + i + 1] - a0)
    return i, w


@jit
def sort_queries(e1, th, ph, d, us, z0, steps, mirror, ip, fp, bins, sorted_q, where):
    """Counting sort (stable) of the queries by their (e1, theta1, phi1) cell (as the bin index finds it, to
    a node; phi1 as the kernel wraps and mirrors it): ``sorted_q[k]`` the k-th input (rows e1, theta1,
    phi1, d, u*, z0; those of step 0 are left alone) in that order, ``where[i]`` the position of query i.
    A large batch taken in this order reads the table a few slabs at a time, from cache."""
    n = e1.shape[0]
    nb0 = ip[IP_NB + AX_E1]
    nb1 = ip[IP_NB + AX_THETA1]
    bo0 = ip[IP_BOFF + AX_E1]
    bo1 = ip[IP_BOFF + AX_THETA1]
    nb2 = ip[IP_NB + AX_PHI1]
    bo2 = ip[IP_BOFF + AX_PHI1]
    n_c1 = max(ip[IP_LEN + AX_THETA1] - 1, 1)
    n_c2 = max(ip[IP_LEN + AX_PHI1] - 1, 1)
    t0, inv0 = fp[FP_T0 + AX_E1], fp[FP_INV + AX_E1]
    t1, inv1 = fp[FP_T0 + AX_THETA1], fp[FP_INV + AX_THETA1]
    t2, inv2 = fp[FP_T0 + AX_PHI1], fp[FP_INV + AX_PHI1]
    n_keys = max(ip[IP_LEN + AX_E1] - 1, 1) * n_c1 * n_c2
    cnt = np.zeros(n_keys + 1, dtype=np.int64)
    for i in range(n):
        u0 = (math.log(e1[i]) - t0) * inv0
        u1 = (th[i] - t1) * inv1
        j0 = 0
        if u0 >= nb0:
            j0 = nb0 - 1
        elif u0 > 0.0:  # (False for NaN)
            j0 = int(u0)
        j1 = 0
        if u1 >= nb1:
            j1 = nb1 - 1
        elif u1 > 0.0:
            j1 = int(u1)
        u2 = (wrap_phi(ph[i], mirror)[0] - t2) * inv2
        j2 = 0
        if u2 >= nb2:
            j2 = nb2 - 1
        elif u2 > 0.0:
            j2 = int(u2)
        key = (bins[bo0 + j0] * n_c1 + bins[bo1 + j1]) * n_c2 + bins[bo2 + j2]
        where[i] = key
        cnt[key + 1] += 1
    for k in range(n_keys):
        cnt[k + 1] += cnt[k]
    s3, s4, s5 = steps[AX_D], steps[AX_USTAR], steps[AX_Z0]
    for i in range(n):
        pos = cnt[where[i]]
        cnt[where[i]] = pos + 1
        where[i] = pos
        sorted_q[AX_E1, pos] = e1[i]
        sorted_q[AX_THETA1, pos] = th[i]
        sorted_q[AX_PHI1, pos] = ph[i]
        if s3:
            sorted_q[AX_D, pos] = d[i]
        if s4:
            sorted_q[AX_USTAR, pos] = us[i]
        if s5:
            sorted_q[AX_Z0, pos] = z0[i]


@jit
def unsort_results(rows_sorted, status_sorted, where, out, status, start):
    """``out[:, start + i] = rows_sorted[where[i], :]`` (one cache line a query), ``status[start + i] =
    status_sorted[where[i]]``: a piece of a batch, from its ``start``-th query on, gathered back."""
    n = where.shape[0]
    m = out.shape[0]
    flat = rows_sorted.reshape(-1)
    stride = rows_sorted.shape[1]
    for i in range(n):
        if i + 64 < n:
            prefetch(flat, where[i + 64] * stride)
        p = where[i]
        for r in range(m):
            out[r, start + i] = rows_sorted[p, r]
        status[start + i] = status_sorted[p]


@jit
def reduce_fixed(table, strides, n_keep, bases, weights, out):
    """``out[r] = sum_c weights[c] table[r' + bases[c]]`` over the kept nodes r (their flat index r' in the
    full table from ``strides``/``n_keep``, the kept axes e1, theta1, phi1): the table at fixed (d, u*, z0).
    Corners of zero weight are skipped (a NaN node there does not matter, as in the query kernels)."""
    n0, n1, n2 = n_keep[0], n_keep[1], n_keep[2]
    nc = bases.shape[0]
    r = 0
    for i0 in range(n0):
        for i1 in range(n1):
            for i2 in range(n2):
                src = i0 * strides[0] + i1 * strides[1] + i2 * strides[2]
                for ch in range(N_CHANNELS):
                    acc = 0.0
                    for c in range(nc):
                        w = weights[c]
                        if w == 0.0:
                            continue
                        acc += w * table[src + bases[c], ch]
                    out[r, ch] = acc
                r += 1


@jit
def log_array(x):
    """``math.log`` of a 1-D array (the transform of the log axes: the kernels' own log, so that a query at
    a node has weight 0 there exactly)."""
    out = np.empty(x.shape[0])
    for i in range(x.shape[0]):
        out[i] = math.log(x[i])
    return out


@jit
def all_equal(x):
    """True when every element of the 1-D array ``x`` equals the first (and is not NaN)."""
    n = x.shape[0]
    if n == 0:
        return True
    v = x[0]
    for i in range(n):
        if x[i] != v:  # (True for NaN): stops at the first difference
            return False
    return True
