"""Numba compilation flags, in one place.

Every kernel in trajdb is a plain function compiled with :func:`jit`
(serial) or :func:`jit_parallel` (``prange`` over trajectories).  Compiled
code is cached on disk (``cache=True``), so a second process loads it instead
of recompiling.  ``fastmath`` stays off: results must be reproducible to the
bit across processes and schedulers.
"""

import numba

FLAGS = dict(cache=True, nogil=True, fastmath=False, error_model="numpy")


def jit(func):
    """Compile a serial kernel."""
    return numba.njit(**FLAGS)(func)


def jit_parallel(func):
    """Compile a kernel whose ``prange`` loops run on all cores."""
    return numba.njit(parallel=True, **FLAGS)(func)
