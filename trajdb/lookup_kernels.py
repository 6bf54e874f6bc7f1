"""Numba kernels of :class:`trajdb.surrogate.TrajectoryLookup`: multilinear interpolation in a database.

Layout (built by :mod:`trajdb.surrogate`):

* ``table``: float64 (n_nodes, 8), 64-byte aligned: the eight channels of
  one node side by side, one cache line;
* ``axis``: the transformed nodes of every axis, concatenated;
* ``bins``: per axis, a uniform index over the transformed axis (bins of at
  most half the smallest node spacing, each holding the cell its left edge
  lies in): a cell is found with a multiply, a load and at most one step,
  the same cell and weight, bit for bit, as a binary search (which remains
  as the fallback where rounding would defeat the index);
* ``ip`` (int64) and ``fp`` (float64): the small per-axis parameters, at the
  offsets named below.

One kernel, :func:`lookup`, serves the whole database (2^n corners, n the
axes of more than one node: 32 for ``data/surrogate.nc``) and the tables that
:meth:`TrajectoryLookup.fixed` pre-interpolates at one (d, u*, z0) (8
corners, a table that stays in cache).  Per query, in two stages a few
queries apart: locate the cell and prefetch its corners; then sum the
corners (:func:`corner_sum`: a node's eight channels as one vector).  The
outputs of a block of 64 queries are then computed in vectorised loops
(:func:`block_outputs`), with branch-free exp, log, atan2 and sin/cos
(:func:`vexp`, :func:`vlog`, :func:`vatan2`, :func:`vsincos`: fdlibm and
cephes algorithms, within 1-2 ulp of glibc; deterministic IEEE arithmetic,
no fastmath), only those asked for.  Large batches on a table larger than
the caches are first sorted by cell (:func:`sort_queries`).

Scalar helpers only (:func:`jit_inline`): a helper taking arrays is not
inlined by LLVM and pays an atomic reference count per array and call, more
than the interpolation itself.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from llvmlite import ir
from llvmlite.binding import llvm_version_info
from numba import prange, types
from numba.core import cgutils
from numba.extending import intrinsic

from trajdb._jit import FLAGS, jit, jit_parallel
from trajdb.physics import particle_mass_kernel

N_CHANNELS = 8
STATUS_OUTSIDE = 3

# offsets into ip (int64): per axis k (0..5) lengths, strides, axis offsets, bin offsets, bin counts
IP_LEN, IP_STRIDE, IP_AOFF, IP_BOFF, IP_NB = 0, 6, 12, 18, 24
IP_SIZE = 30
# offsets into fp (float64): per axis lo, hi (raw bounds), bin origin, 1 / bin width; then rho_s, g
FP_LO, FP_HI, FP_T0, FP_INV = 0, 6, 12, 18
FP_RHO, FP_G = 24, 25
FP_SIZE = 26

_MAX_BINS = 1 << 16


def jit_inline(func):
    """A scalar helper inlined into its callers at numba IR level (no arrays: no reference counts)."""
    return numba.njit(inline="always", **FLAGS)(func)


# --------------------------------------------------------------------------
# Setup helpers (Python)
# --------------------------------------------------------------------------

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
    return tuple(k for k in range(6) if ip[IP_LEN + k] > 1) + (-1,)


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


# --------------------------------------------------------------------------
# Prefetch (an LLVM intrinsic: a hint, no effect on results)
# --------------------------------------------------------------------------

# the intrinsic's name mangles the pointer type: opaque pointers from LLVM 15 on
_PREFETCH_NAME = "llvm.prefetch.p0" if llvm_version_info[0] >= 15 else "llvm.prefetch.p0i8"


@intrinsic
def prefetch(typingctx, arr, idx):
    """Prefetch the cache line of ``arr.flat[idx]`` (1-D C array) for reading."""
    if not isinstance(arr, types.Array) or arr.ndim != 1 or not isinstance(idx, types.Integer):
        return None
    sig = types.void(arr, idx)

    def codegen(context, builder, signature, args):
        aryty = signature.args[0]
        ary = context.make_array(aryty)(context, builder, args[0])
        ptr = cgutils.get_item_pointer(context, builder, aryty, ary, [args[1]], wraparound=False)
        i8p = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        fnty = ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32])
        fn = cgutils.get_or_insert_function(builder.module, fnty, _PREFETCH_NAME)
        builder.call(fn, [builder.bitcast(ptr, i8p), ir.Constant(i32, 0), ir.Constant(i32, 3),
                          ir.Constant(i32, 1)])
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def corner_sum(typingctx, flat, base, off, wc, n_c):
    """``sum_j wc[j] * table[base + off[j], :]`` over the corners j < n_c of nonzero weight (a corner of zero
    weight is skipped, so a NaN node there does not matter), the eight channels of a node as one vector:
    the same products and sums, in the same order, as eight scalar accumulators (bit for bit), in an
    eighth of the instructions.  ``flat``: the (n_nodes, 8) table as a 1-D array."""
    if not (isinstance(flat, types.Array) and flat.ndim == 1 and isinstance(off, types.Array)
            and isinstance(wc, types.Array)):
        return None
    ret = types.UniTuple(types.float64, N_CHANNELS)
    sig = ret(flat, base, off, wc, n_c)

    def codegen(context, builder, signature, args):
        flat_t, _, off_t, wc_t, _ = signature.args
        flat_a = context.make_array(flat_t)(context, builder, args[0])
        off_a = context.make_array(off_t)(context, builder, args[2])
        wc_a = context.make_array(wc_t)(context, builder, args[3])
        base, n = args[1], args[4]
        i64 = ir.IntType(64)
        i32 = ir.IntType(32)
        f64 = ir.DoubleType()
        v8 = ir.VectorType(f64, N_CHANNELS)
        acc = cgutils.alloca_once_value(builder, ir.Constant(v8, [0.0] * N_CHANNELS))
        with cgutils.for_range(builder, builder.sext(n, i64) if n.type.width < 64 else n) as loop:
            j = loop.index
            w = builder.load(builder.gep(wc_a.data, [j]))
            with builder.if_then(builder.fcmp_unordered("!=", w, ir.Constant(f64, 0.0))):
                o = builder.load(builder.gep(off_a.data, [j]))
                f = builder.mul(builder.add(base, o), ir.Constant(i64, N_CHANNELS))
                row = builder.load(builder.bitcast(builder.gep(flat_a.data, [f]), v8.as_pointer()), align=8)
                ws = builder.insert_element(ir.Constant(v8, ir.Undefined), w, ir.Constant(i32, 0))
                splat = ir.Constant(ir.VectorType(i32, N_CHANNELS), [0] * N_CHANNELS)
                ws = builder.shuffle_vector(ws, ir.Constant(v8, ir.Undefined), splat)
                builder.store(builder.fadd(builder.load(acc), builder.fmul(ws, row)), acc)
        total = builder.load(acc)
        return context.make_tuple(builder, ret, [builder.extract_element(total, ir.Constant(i32, c))
                                                 for c in range(N_CHANNELS)])

    return sig, codegen


# --------------------------------------------------------------------------
# Branch-free exp, atan2, sin/cos: pure arithmetic (fdlibm and cephes algorithms, within 1-2 ulp of glibc),
# so that LLVM vectorises the output loops (a libm call cannot be vectorised, and costs 5-20 ns a call
# with its register spills: it was half the time of a query).  Deterministic IEEE arithmetic, no fastmath.
# --------------------------------------------------------------------------

@intrinsic
def _i64_as_f64(typingctx, v):
    if not isinstance(v, types.Integer):
        return None
    sig = types.float64(types.int64)
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())
    return sig, codegen

@intrinsic
def _f64_as_i64(typingctx, v):
    if not isinstance(v, types.Float):
        return None
    sig = types.int64(types.float64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))

    return sig, codegen


_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.44269504088896338700e+00
_P1 = 1.66666666666666019037e-01
_P2 = -2.77777777770155933842e-03
_P3 = 6.61375632143793436117e-05
_P4 = -1.65339022054652515390e-06
_P5 = 4.13813679705723846039e-08

@jit_inline
def vexp(x):
    """exp(x) for |x| <= 700 (fdlibm e_exp.c, < 1 ulp); NaN -> NaN; beyond: garbage (caller checks)."""
    xc = x if x > -700.0 else -700.0
    xc = xc if xc < 700.0 else 700.0
    kf = math.floor(xc * _INV_LN2 + 0.5)
    hi = xc - kf * _LN2_HI
    lo = kf * _LN2_LO
    r = hi - lo
    z = r * r
    c = r - z * (_P1 + z * (_P2 + z * (_P3 + z * (_P4 + z * _P5))))
    y = 1.0 - ((lo - (r * c) / (2.0 - c)) - hi)
    k = np.int64(kf)
    s = _i64_as_f64((k + 1023) << 52)
    res = y * s
    return res if x == x else x

_LG1 = 6.666666666666735130e-01
_LG2 = 3.999999999940941908e-01
_LG3 = 2.857142874366239149e-01
_LG4 = 2.222219843214978396e-01
_LG5 = 1.818357216161805012e-01
_LG6 = 1.531383769920937332e-01
_LG7 = 1.479819860511658591e-01
_SQRT2 = 1.41421356237309514547


@jit_inline
def vlog(x):
    """log(x) for positive normal x (fdlibm e_log.c, < 1 ulp); other x: garbage (the caller checks)."""
    bits = _f64_as_i64(x)
    k = (bits >> 52) - 1023
    m = _i64_as_f64((bits & 0x000FFFFFFFFFFFFF) | 0x3FF0000000000000)  # in [1, 2)
    big = m > _SQRT2
    m = m * 0.5 if big else m
    kf = np.float64(k + 1 if big else k)
    f = m - 1.0
    s = f / (2.0 + f)
    z = s * s
    w = z * z
    t1 = w * (_LG2 + w * (_LG4 + w * _LG6))
    t2 = z * (_LG1 + w * (_LG3 + w * (_LG5 + w * _LG7)))
    r = t2 + t1
    hfsq = 0.5 * f * f
    return kf * _LN2_HI - ((hfsq - (s * (hfsq + r) + kf * _LN2_LO)) - f)


_AP = (-8.750608600031904122785E-1, -1.615753718733365076637E1, -7.500855792314704667340E1,
       -1.228866684490136173410E2, -6.485021904942025371773E1)
_AQ = (2.485846490142306297962E1, 1.650270098316988542046E2, 4.328810604912902668951E2,
       4.853903996359136964868E2, 1.945506571482613964425E2)
_MOREBITS = 6.123233995736765886130E-17
_PIO4 = 7.85398163397448309616E-1
_PIO2 = 1.57079632679489661923E0
_PI = 3.14159265358979323846E0

@jit_inline
def vatan2(y, x):
    """atan2(y, x) for finite or NaN arguments (cephes atan on the octant, <= 2 ulp from glibc)."""
    ax = abs(x)
    ay = abs(y)
    swap = ay > ax
    num = ax if swap else ay
    den = ay if swap else ax
    # octant reduction: atan(num/den) = pi/4 + atan((num - den)/(num + den)) above tan(pi/8)-ish (cephes: 0.66)
    big = num > 0.66 * den
    tn = num - den if big else num  # exact (Sterbenz) where big
    td = num + den if big else den
    t = tn / td if td != 0.0 else tn  # td = 0: num = den = 0 -> 0 (NaN stays NaN)
    z = t * t
    p = z * ((((_AP[0] * z + _AP[1]) * z + _AP[2]) * z + _AP[3]) * z + _AP[4]) / \
        (((((z + _AQ[0]) * z + _AQ[1]) * z + _AQ[2]) * z + _AQ[3]) * z + _AQ[4])
    r = t * p + t
    r = (_PIO4 + (r + 0.5 * _MOREBITS)) if big else r
    r = ((_PIO2 - r) + _MOREBITS) if swap else r
    r = ((_PI - r) + 2.0 * _MOREBITS) if math.copysign(1.0, x) < 0.0 else r
    return math.copysign(r, y)


_S1 = -1.66666666666666324348e-01
_S2 = 8.33333333332248946124e-03
_S3 = -1.98412698298579493134e-04
_S4 = 2.75573137070700676789e-06
_S5 = -2.50507602534068634195e-08
_S6 = 1.58969099521155010221e-10
_C1 = 4.16666666666666019037e-02
_C2 = -1.38888888888741095749e-03
_C3 = 2.48015872894767294178e-05
_C4 = -2.75573143513906633035e-07
_C5 = 2.08757232129817482790e-09
_C6 = -1.13596475577881948265e-11
_PIO2_1 = 1.57079632673412561417e+00
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_2T = 2.02226624879595063154e-21

@jit_inline
def vsincos(t):
    """(sin t, cos t) for t in [-pi/4, 3 pi/4] (fdlibm kernels, < 1 ulp)."""
    hi = t > _PIO4
    u = (((_PIO2_1 - t) + _PIO2_2) + _PIO2_2T) if hi else t
    z = u * u
    v = z * u
    rs = _S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))
    s = u + v * (_S1 + z * rs)
    w = z * z
    rc = z * (_C1 + z * (_C2 + z * _C3)) + w * w * (_C4 + z * (_C5 + z * _C6))
    hz = 0.5 * z
    w1 = 1.0 - hz
    c = w1 + (((1.0 - w1) - hz) + z * rc)
    return (c if hi else s), (s if hi else c)


# --------------------------------------------------------------------------
# Per-query pieces
# --------------------------------------------------------------------------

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


@jit
def block_outputs(e1, th, buf, mass, s, m, g, rows, vtrig, out):
    """Outputs of queries s <= i < s + m from their interpolated channels ``buf[:, i - s]`` (flipped already),
    grain masses ``mass[i - s]``: one vectorised loop per output asked for (``rows[c] >= 0``)."""
    r0, r1, r2, r3, r4, r5, r6 = rows[0], rows[1], rows[2], rows[3], rows[4], rows[5], rows[6]
    if r0 >= 0:
        o = out[r0]
        n_big = 0
        for j in range(m):
            a = buf[0, j]
            o[s + j] = e1[s + j] * vexp(a)
            n_big += abs(a) > 700.0
        if n_big:  # beyond vexp's range (never on a trajectory table): libm
            for j in range(m):
                if abs(buf[0, j]) > 700.0:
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
        # the vacuum flight of the ejection: speed v, flight time tvac, apex hvac (rows 8, 9, 10 of buf)
        if vtrig:
            for j in range(m):
                v = math.sqrt(2.0 * e1[s + j] / mass[j])
                sn, cs = vsincos(math.radians(th[s + j]))
                vz = v * cs
                buf[8, j] = 2.0 * vz / g
                buf[9, j] = v * sn
                buf[10, j] = vz * vz / (2.0 * g)
        else:  # theta1 beyond [-45, 135] degrees (no trajdb grid): libm
            for j in range(m):
                v = math.sqrt(2.0 * e1[s + j] / mass[j])
                t = math.radians(th[s + j])
                vz = v * math.cos(t)
                buf[8, j] = 2.0 * vz / g
                buf[9, j] = v * math.sin(t)
                buf[10, j] = vz * vz / (2.0 * g)
        if r3 >= 0:
            o = out[r3]
            for j in range(m):
                o[s + j] = buf[4, j] * buf[8, j]
        if r4 >= 0:
            o = out[r4]
            for j in range(m):
                o[s + j] = buf[5, j] * buf[9, j] * buf[8, j]
        if r5 >= 0:
            o = out[r5]
            for j in range(m):
                o[s + j] = buf[6, j] * buf[9, j] * buf[8, j]
        if r6 >= 0:
            o = out[r6]
            for j in range(m):
                o[s + j] = buf[7, j] * buf[10, j]


@jit
def lookup(e1, th, ph, d, us, z0, steps, mirror, ip, fp, axis, bins, table, rows, out, status, i0, i1, act_t):
    """Interpolate queries i0 <= i < i1: the outputs asked for (``rows[c] >= 0``: output c into
    ``out[rows[c]]``) and the status.

    ``steps[k]`` is 0 where input k (3, 4, 5: d, u*, z0) is a single value (a length-1 array), 1 otherwise.
    ``act_t``: :func:`active_axes` of the grid; axes of one node are not interpolated (2^n_active corners).
    A query with a NaN input gets NaN outputs and status 1 (as at a node that did not land).  A query is
    located and its corners
    prefetched ``_AHEAD`` queries before it is interpolated, so that the memory latency of a table larger
    than the caches overlaps the arithmetic; its channels go to a block buffer, and the outputs of a block
    are computed in vectorised loops (:func:`block_outputs`).  Returns the number of queries outside the
    grid (status 3, NaN outputs).
    """
    rho_s = fp[FP_RHO]
    g = fp[FP_G]
    # per call: the active axes, the corners' offsets from the cell's base node
    n_act = len(act_t) - 1  # a compile-time constant: one specialisation per number of active axes
    act = np.empty(6, dtype=np.int64)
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
    log_d = ip[IP_LEN + 3] > 1
    log_z0 = ip[IP_LEN + 5] > 1
    lo_bound = fp[FP_LO:FP_LO + 6].copy()
    hi_bound = fp[FP_HI:FP_HI + 6].copy()
    vtrig = fp[FP_LO + 1] >= -45.0 and fp[FP_HI + 1] <= 135.0
    s3, s4, s5 = steps[3], steps[4], steps[5]
    flat = table.reshape(-1)
    n_ch = table.shape[1]
    big_table = table.shape[0] * n_ch * 8 > PREFETCH_BYTES  # a table that fits in L2 is not prefetched
    ring_base = np.zeros(_RING, dtype=np.int64)
    ring_bad = np.zeros(_RING, dtype=np.int64)
    ring_flip = np.zeros(_RING, dtype=np.bool_)
    ring_w = np.zeros((_RING, 6))
    wc = np.empty(n_c)
    xs = np.empty(6)
    buf = np.empty((11, BLOCK))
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
                    logs[0, j] = vlog(e1[i + j])
                if log_d:
                    if s3:
                        for j in range(m):
                            logs[1, j] = vlog(d[i + j])
                    else:
                        logs[1, :m] = vlog(d[0])
                if log_z0:
                    if s5:
                        for j in range(m):
                            logs[2, j] = vlog(z0[i + j])
                    else:
                        logs[2, :m] = vlog(z0[0])
            q_p, flip = wrap_phi(ph[i], mirror)
            ring_flip[slot] = flip
            xs[0] = e1[i]
            xs[1] = th[i]
            xs[2] = q_p
            xs[3] = d[i * s3]
            xs[4] = us[i * s4]
            xs[5] = z0[i * s5]
            # bit 0: outside the grid (status 3); bit 1: a NaN input (NaN outputs, status 1, as a NaN node)
            bad = 0
            for k in range(6):
                x = xs[k]
                bad |= (x < lo_bound[k]) | (x > hi_bound[k]) | ((x != x) << 1)
            ring_bad[slot] = bad
            if bad == 0:
                # the axes' transforms (log e1, log d, log z0), then the cells
                xs[0] = logs[0, jq]
                xs[3] = logs[1, jq]
                xs[5] = logs[2, jq]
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
            for c in range(8):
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
            block_outputs(e1, th, buf, mass, i - jb, jb + 1, g, rows, vtrig, out)
    return n_out


@jit
def sort_queries(e1, th, ph, d, us, z0, steps, mirror, ip, fp, bins, sorted_q, where):
    """Counting sort (stable) of the queries by their (e1, theta1, phi1) cell (as the bin index finds it, to
    a node; phi1 as the kernel wraps and mirrors it): ``sorted_q[k]`` the k-th input (rows e1, theta1,
    phi1, d, u*, z0; those of step 0 are left alone) in that order, ``where[i]`` the position of query i.
    A large batch taken in this order reads the table a few slabs at a time, from cache."""
    n = e1.shape[0]
    nb0 = ip[IP_NB]
    nb1 = ip[IP_NB + 1]
    bo0 = ip[IP_BOFF]
    bo1 = ip[IP_BOFF + 1]
    nb2 = ip[IP_NB + 2]
    bo2 = ip[IP_BOFF + 2]
    n_c1 = max(ip[IP_LEN + 1] - 1, 1)
    n_c2 = max(ip[IP_LEN + 2] - 1, 1)
    t0, inv0 = fp[FP_T0], fp[FP_INV]
    t1, inv1 = fp[FP_T0 + 1], fp[FP_INV + 1]
    t2, inv2 = fp[FP_T0 + 2], fp[FP_INV + 2]
    n_keys = max(ip[IP_LEN] - 1, 1) * n_c1 * n_c2
    cnt = np.zeros(n_keys + 1, dtype=np.int64)
    for i in range(n):
        u0 = (vlog(e1[i]) - t0) * inv0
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
    s3, s4, s5 = steps[3], steps[4], steps[5]
    for i in range(n):
        pos = cnt[where[i]]
        cnt[where[i]] = pos + 1
        where[i] = pos
        sorted_q[0, pos] = e1[i]
        sorted_q[1, pos] = th[i]
        sorted_q[2, pos] = ph[i]
        if s3:
            sorted_q[3, pos] = d[i]
        if s4:
            sorted_q[4, pos] = us[i]
        if s5:
            sorted_q[5, pos] = z0[i]


@jit
def unsort_results(rows_sorted, status_sorted, where, out, status):
    """``out[:, i] = rows_sorted[where[i], :]`` (one cache line a query), ``status[i] = status_sorted[where[i]]``."""
    n = where.shape[0]
    m = out.shape[0]
    flat = rows_sorted.reshape(-1)
    stride = rows_sorted.shape[1]
    for i in range(n):
        if i + 64 < n:
            prefetch(flat, where[i + 64] * stride)
        p = where[i]
        for r in range(m):
            out[r, i] = rows_sorted[p, r]
        status[i] = status_sorted[p]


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
    """:func:`vlog` of a 1-D array (the transform of the log axes: the kernels' own log, so that a query at
    a node has weight 0 there exactly)."""
    out = np.empty(x.shape[0])
    for i in range(x.shape[0]):
        out[i] = vlog(x[i])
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
