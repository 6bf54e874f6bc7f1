"""Branch-free exp, log, atan2 and sin/cos of the lookup's output loops.

Pure arithmetic (fdlibm and cephes algorithms, within 1-2 ulp of glibc), so
that LLVM vectorises the loops they are in (a libm call cannot be
vectorised).  Deterministic IEEE arithmetic, no fastmath.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from trajdb._jit import FLAGS


def jit_inline(func):
    """A scalar helper inlined into its callers at numba IR level (no arrays: no reference counts)."""
    return numba.njit(inline="always", **FLAGS)(func)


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
