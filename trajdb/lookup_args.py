"""The arguments of the lookup's kernels: the columns of a query, its fields, and the work arrays of large
batches (reused between calls of a thread)."""

from __future__ import annotations

import threading

import numpy as np

from trajdb import lookup_kernels as K
from trajdb.trajectory import OUTPUT_VARIABLES

#: the outputs ``impact_arrays(..., fields=...)`` may select (``status`` is always returned)
LOOKUP_FIELDS = tuple(v for v in OUTPUT_VARIABLES if v != "status")

_scratch = threading.local()


def _sort_scratch(n: int):
    """The sorted path's work arrays for n queries, reused between calls of this thread (fresh arrays of
    this size cost the kernel's zeroing of ~120 bytes a query, 17 % of a 1e6-query call): sorted inputs
    (6, n), positions (n), rows (n, 8) on 64-byte lines, status (n).  :func:`release_scratch` frees them."""
    have = getattr(_scratch, "n", 0)
    if have < n:
        cap = max(n, int(have * 1.25))
        _scratch.q = np.empty(6 * cap)
        _scratch.where = np.empty(cap, dtype=np.int64)
        _scratch.rows = K.aligned_empty((cap * K.N_CHANNELS,))
        _scratch.status = np.empty(cap, dtype=np.int8)
        _scratch.n = cap
    return (_scratch.q[:6 * n].reshape(6, n), _scratch.where[:n], _scratch.rows[:n * K.N_CHANNELS].reshape(n, -1),
            _scratch.status[:n])


def release_scratch() -> None:
    """Free this thread's work arrays of large lookups (kept between calls; ~120 bytes per query of the largest
    batch since the last release)."""
    for k in ("q", "where", "rows", "status"):
        if hasattr(_scratch, k):
            delattr(_scratch, k)
    _scratch.n = 0


#: the kernel's steps (0 where d, u* or z0 is one value), by which of them are arrays
_STEPS = {(a, b, c): np.array([1, 1, 1, a, b, c], dtype=np.int64)
          for a in (False, True) for b in (False, True) for c in (False, True)}


def _field_rows(fields):
    """(rows, names): rows[c] the output row of output c of LOOKUP_FIELDS, -1 where not asked for."""
    if fields is None:
        return _ALL_ROWS, _ALL_NAMES
    else:
        if isinstance(fields, str):
            fields = (fields,)
        wanted = set(fields) - {"status"}
        unknown = wanted - set(LOOKUP_FIELDS)
        if unknown:
            raise ValueError(f"fields {sorted(unknown)} are not known; allowed: {', '.join(LOOKUP_FIELDS)}")
        names = [k for k in LOOKUP_FIELDS if k in wanted]
    rows = np.full(len(LOOKUP_FIELDS), -1, dtype=np.int64)
    for r, k in enumerate(names):
        rows[LOOKUP_FIELDS.index(k)] = r
    return rows, names


_ALL_NAMES = list(LOOKUP_FIELDS)
_ALL_ROWS = np.arange(len(LOOKUP_FIELDS), dtype=np.int64)


def _column(a, n):
    if isinstance(a, np.ndarray) and a.dtype == np.float64 and a.ndim == 1 and a.shape[0] == n \
            and a.flags.c_contiguous:
        return a
    a = np.asarray(a, dtype=float)
    if a.size == n and a.ndim:
        return np.ascontiguousarray(a).ravel()
    return np.ascontiguousarray(np.broadcast_to(a.ravel() if a.size == 1 else a, (n,)))


def _columns(e1, theta1, phi1):
    """e1, theta1, phi1 as contiguous float64 1-D arrays of e1's size (theta1, phi1 broadcast)."""
    e1 = _column(e1, np.size(e1))
    n = e1.shape[0]
    return e1, _column(theta1, n), _column(phi1, n)


def _single_value(a, n):
    """The one value of a scalar, a length-1 array or an array of equal values; else None."""
    if isinstance(a, (float, int)) and not isinstance(a, bool):
        return float(a)
    a = np.asarray(a, dtype=float)
    if a.size == 1:
        return float(a.ravel()[0])
    if a.size == 0 or (n is not None and a.size != n):
        return None
    a = np.ascontiguousarray(a).ravel()
    return float(a[0]) if K.all_equal(a) else None
