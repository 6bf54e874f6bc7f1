"""The branch-free atan2 of the lookup's output loops (:func:`vatan2`).

Pure arithmetic (the cephes algorithm, within 2 ulp of glibc; deterministic
IEEE arithmetic, no fastmath), so that LLVM vectorises the loops of the
impact angles theta0 and phi0: a libm call cannot be vectorised.  On the
lookup benchmark's workloads it makes the queries at a fixed (d, u*, z0)
1.2-1.9x faster than ``math.atan2`` (1.3x or more on at least one of those
rows in every measurement); tests/test_lookup_vmath.py pins it to glibc over
the whole plane.
"""

from __future__ import annotations

import math

import numba

from trajdb._jit import FLAGS


def jit_inline(func):
    """A scalar helper inlined into its callers at numba IR level (no arrays: no reference counts)."""
    return numba.njit(inline="always", **FLAGS)(func)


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
