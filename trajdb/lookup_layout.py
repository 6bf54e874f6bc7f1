"""The packed arrays of the lookup's kernels (:mod:`trajdb.lookup_kernels`), built by
:mod:`trajdb.surrogate`.

* ``table``: float64 (n_nodes, 8), 64-byte aligned: the eight channels of
  one node side by side, one cache line;
* ``axis``: the transformed nodes of every axis, concatenated;
* ``bins``: per axis, a uniform index over the transformed axis (bins of at
  most half the smallest node spacing, each holding the cell its left edge
  lies in): a cell is found with a multiply, a load and at most one step,
  the same cell and weight, bit for bit, as a binary search (which remains
  as the fallback where rounding would defeat the index);
* ``ip`` (int64) and ``fp`` (float64): the small per-axis parameters, at the
  offsets named below (``ip[IP_LEN + AX_D]``: the number of d nodes).
"""

from __future__ import annotations

import math

import numpy as np

N_CHANNELS = 8
STATUS_OUTSIDE = 3

#: the axes, in the order of the table and of ``ip``/``fp``: e1, theta1, phi1, d, u*, z0
AX_E1, AX_THETA1, AX_PHI1, AX_D, AX_USTAR, AX_Z0 = range(6)
N_AXES = 6
# offsets into ip (int64): per axis k (0..5) lengths, strides, axis offsets, bin offsets, bin counts
IP_LEN, IP_STRIDE, IP_AOFF, IP_BOFF, IP_NB = (k * N_AXES for k in range(5))
IP_SIZE = 5 * N_AXES
# offsets into fp (float64): per axis lo, hi (raw bounds), bin origin, 1 / bin width; then rho_s, g
FP_LO, FP_HI, FP_T0, FP_INV = (k * N_AXES for k in range(4))
FP_RHO, FP_G = 4 * N_AXES, 4 * N_AXES + 1
FP_SIZE = 4 * N_AXES + 2

_MAX_BINS = 1 << 16


def aligned_empty(shape, dtype=np.float64, align: int = 64) -> np.ndarray:
    """An empty C-contiguous array whose data start on an ``align``-byte boundary."""
    dtype = np.dtype(dtype)
    n = int(np.prod(shape)) * dtype.itemsize
    raw = np.empty(n + align, dtype=np.uint8)
    start = (-raw.ctypes.data) % align
    return raw[start:start + n].view(dtype).reshape(shape)


def axis_bins(t: np.ndarray):
    """The uniform bin index of one transformed axis: (bins, origin, 1 / width)."""
    t = np.asarray(t, float)
    n = t.size
    if n < 2:
        return np.zeros(1, dtype=np.int64), (float(t[0]) if n else 0.0), 0.0
    span = float(t[-1] - t[0])
    h = float(np.min(np.diff(t))) / 2.0
    nb = int(min(_MAX_BINS, max(1, math.ceil(span / h) + 1)))
    inv = nb / span
    edges = t[0] + np.arange(nb) / inv
    bins = np.clip(np.searchsorted(t, edges, side="right") - 1, 0, n - 2).astype(np.int64)
    return bins, float(t[0]), float(inv)


def active_axes(ip) -> tuple:
    """The axes of more than one node, then -1: the kernel's ``act_t`` (its length selects a specialisation)."""
    return tuple(k for k in range(N_AXES) if ip[IP_LEN + k] > 1) + (-1,)


def pack_grid(taxes, strides, lo, hi, rho_s, g):
    """The (ip, fp, axis, bins) arrays of the kernels, for transformed axes ``taxes``."""
    k_ax = len(taxes)
    ip = np.zeros(IP_SIZE, dtype=np.int64)
    fp = np.zeros(FP_SIZE)
    aoff = bo = 0
    bins_all = []
    for k in range(k_ax):
        t = np.asarray(taxes[k], float)
        bins, t0, inv = axis_bins(t)
        ip[IP_LEN + k] = t.size
        ip[IP_STRIDE + k] = strides[k]
        ip[IP_AOFF + k] = aoff
        ip[IP_BOFF + k] = bo
        ip[IP_NB + k] = bins.size
        fp[FP_LO + k] = lo[k]
        fp[FP_HI + k] = hi[k]
        fp[FP_T0 + k] = t0
        fp[FP_INV + k] = inv
        aoff += t.size
        bo += bins.size
        bins_all.append(bins)
    fp[FP_RHO] = rho_s
    fp[FP_G] = g
    axis = np.ascontiguousarray(np.concatenate([np.asarray(t, float) for t in taxes]))
    return ip, fp, axis, np.ascontiguousarray(np.concatenate(bins_all))
