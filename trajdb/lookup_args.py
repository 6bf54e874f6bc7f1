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
    """The sorted path's work arrays for n queries (a piece of a batch, at most :data:`SORT_PIECE`), reused
    between calls of this thread: sorted inputs (6, n), positions (n), rows (n, 8) on 64-byte lines, status
    (n).  :func:`release_scratch` frees them."""
    have = getattr(_scratch, "n", 0)
    if have < n:
        cap = max(n, min(int(have * 1.25), SORT_PIECE))
        _scratch.q = np.empty(6 * cap)
        _scratch.where = np.empty(cap, dtype=np.int64)
        _scratch.rows = K.aligned_empty((cap * K.N_CHANNELS,))
        _scratch.status = np.empty(cap, dtype=np.int8)
        _scratch.n = cap
    return (_scratch.q[:6 * n].reshape(6, n), _scratch.where[:n], _scratch.rows[:n * K.N_CHANNELS].reshape(n, -1),
            _scratch.status[:n])


#: a sorted batch is taken in pieces of this many queries, each sorted, interpolated and gathered back in
#: turn (:func:`run_sorted`).  Smaller pieces read the table once per piece: with pieces of 2^18 a batch of 1e6
#: random queries on ``data/surrogate.nc`` took 6-17 % longer than in one piece (measured), so a piece holds
#: 2^20 queries and its work arrays (~127 MiB) are set up when a lookup of a large table opens
#: (:func:`reserve_scratch`)
SORT_PIECE = 1 << 20


def run_sorted(kernel, q, steps, mirror, grid, out, status) -> int:
    """The sorted path: the batch ``q`` (its six input columns; those of step 0 one value) in pieces of
    :data:`SORT_PIECE` queries, each sorted by cell (:func:`~trajdb.lookup_cells.sort_queries`), interpolated
    by ``kernel(q_sorted, rows_sorted.T, status_sorted, m)`` (returns its number of queries outside) and
    gathered back into ``out[:, piece]`` and ``status[piece]``.  Each query's result does not depend on the
    piece it is in (the kernel answers each query alone), so every piece size gives the same results, bit for
    bit.  The work arrays are those of one piece at most (~121 bytes a query), kept for later calls: a batch
    of any size needs no more, and once they are set up (:func:`reserve_scratch`) touches no fresh memory but
    its outputs.  Returns the number of queries outside the grid."""
    n = status.shape[0]
    n_out = 0
    for a in range(0, n, SORT_PIECE):
        b = min(n, a + SORT_PIECE)
        piece = [q[k][a:b] if k < 3 or steps[k] else q[k] for k in range(6)]
        sorted_q, where, rows_sorted, status_sorted = _sort_scratch(b - a)
        K.sort_queries(*piece, steps, mirror, grid._ip, grid._fp, grid._bins, sorted_q, where)
        piece = [sorted_q[k] if k < 3 or steps[k] else piece[k] for k in range(6)]
        n_out += kernel(piece, rows_sorted.T, status_sorted, b - a)
        K.unsort_results(rows_sorted, status_sorted, where, out, status, a)
    return n_out


def reserve_scratch() -> None:
    """Set up this thread's work arrays for a whole piece now (~127 MiB; once per thread) and touch them, so
    that a first large call writes no fresh memory but its outputs (:func:`run_sorted`).  Fresh memory is
    what a first call paid for: on the shared machine of ``benchmarks/results.md`` (a virtual machine whose
    free memory is handed back to its host) touching fresh transparent huge pages cost 2.5-5.5 ms/MiB of
    system time, memory the process had used before 0.1-0.15 ms/MiB.  :func:`release_scratch` frees them."""
    if getattr(_scratch, "n", 0) < SORT_PIECE:
        _sort_scratch(SORT_PIECE)
        for k in ("q", "where", "rows", "status"):
            getattr(_scratch, k).fill(0)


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
