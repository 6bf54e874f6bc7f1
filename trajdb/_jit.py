"""Numba compilation flags, in one place.

Every kernel in trajdb is a plain function compiled with :func:`jit`
(serial) or :func:`jit_parallel` (``prange`` over trajectories).  Compiled
code is cached on disk (``cache=True``), so a second process loads it instead
of recompiling.  ``fastmath`` stays off: results must be reproducible to the
bit across processes and schedulers.
"""

import types

import numba

FLAGS = dict(cache=True, nogil=True, fastmath=False, error_model="numpy")


def jit(func):
    """Compile a serial kernel."""
    return numba.njit(**FLAGS)(func)


def jit_parallel(func):
    """Compile a kernel whose ``prange`` loops run on all cores."""
    return numba.njit(parallel=True, **FLAGS)(func)


def jit_serial_twin(func):
    """Compile a serial kernel of the same code as ``jit_parallel(func)``, cached apart from it.

    numba's cache keys a kernel by its function's qualified name, line and signature, not by its flags: the
    serial and parallel kernels of one function would load each other's code from the cache (whichever was
    compiled first), so a serial kernel could start threads, a parallel one run on one thread, and a serial
    one called from another kernel fail to link.  The twin is the same code under the name
    ``<name>_serial``."""
    twin = types.FunctionType(func.__code__, func.__globals__, func.__name__ + "_serial", func.__defaults__,
                              func.__closure__)
    twin.__qualname__ = func.__qualname__ + "_serial"
    twin.__module__, twin.__doc__ = func.__module__, func.__doc__
    return jit(twin)

