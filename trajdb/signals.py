"""The signals that end a run (SIGINT, SIGTERM, SIGHUP): handled in one place.

Ctrl-C sends SIGINT, a batch scheduler (SLURM's ``scancel``, a time limit)
sends SIGTERM, a closed terminal sends SIGHUP.  trajdb treats the three
alike: a handler installed with :func:`handling` (the batch jobs' interrupt
flag, the command line's handlers) runs for each of them, and
:func:`last_signal` says which one came last (the command line exits with
128 + its number).

Deferred regions
----------------
A compiled kernel whose arguments include a ``numpy.random.Generator`` or a
bit generator's ``next_double`` pointer runs Python code while numba boxes
and unboxes them.  A Python signal handler that raises there (Python's
``KeyboardInterrupt`` on Ctrl-C) leaves numba with an exception it does not
expect: a ``SystemError`` or a segmentation fault.  Inside
:func:`deferred_signals` (or a function decorated with :func:`defers_signals`)
a terminating signal is only recorded, and its handler runs when the
outermost region is left, in plain Python code.

Entering a region costs no system call when every handler of the three
signals was installed through :func:`handling` (they look at the region
themselves); a handler of someone else's (Python's ``default_int_handler``
in a script) is swapped for a recorder for the region (one ``sigaction``
each way).  Regions matter only in the main thread, the only thread where
Python runs signal handlers; elsewhere they do nothing.
"""

from __future__ import annotations

import _signal  # the C module under ``signal``: the same functions without the enum conversions (~10 us a call)
import contextlib
import functools
import signal
import threading

__all__ = ["TERMINATING", "deferred_signals", "defers_signals", "handling", "last_signal", "reset_last_signal",
           "signal_name"]

#: The signals that end a run: SIGINT (Ctrl-C), SIGTERM (batch schedulers), SIGHUP (a closed terminal).
TERMINATING = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))

_MAIN = threading.main_thread().ident
_getsignal = _signal.getsignal
_setsignal = _signal.signal

_depth = 0  # nesting of deferred regions (main thread only)
_pending: list[int] = []  # signals recorded inside the current region, in arrival order
_swapped: dict[int, object] = {}  # foreign handlers replaced by the recorder for the region
_last: list[int | None] = [None]


def _record(signum, frame):
    """The recorder: a signal that arrived inside a deferred region, delivered when the region is left."""
    _pending.append(signum)


def signal_name(signum: int) -> str:
    """``"SIGTERM"`` for ``signal.SIGTERM`` (the number itself for an unknown one)."""
    try:
        return signal.Signals(signum).name
    except ValueError:
        return str(signum)


def last_signal() -> int | None:
    """The number of the last terminating signal a :func:`handling` handler received, or None."""
    return _last[0]


def reset_last_signal() -> None:
    """Forget the last signal (the command line, at its start)."""
    _last[0] = None


def _aware(handler):
    """``handler`` as a signal handler that notes the signal and waits for the end of a deferred region."""
    @functools.wraps(handler)
    def run(signum, frame):
        _last[0] = signum
        if _depth:
            _pending.append(signum)
            return
        handler(signum, frame)

    run._trajdb_aware = True
    return run


@contextlib.contextmanager
def handling(handler, signals=TERMINATING):
    """While inside, ``handler(signum, frame)`` handles each of ``signals`` that is not ignored.

    A signal ignored on entry (``SIG_IGN``: a background job's SIGINT, SIGHUP
    under ``nohup``) stays ignored.  Outside the main thread nothing is
    installed.  The handlers of before are restored on leaving.  Yields the
    signals now handled.
    """
    if threading.get_ident() != _MAIN:
        yield ()
        return
    run = _aware(handler)
    old = {}
    try:
        for s in signals:
            h = _getsignal(s)
            if h is None or h == signal.SIG_IGN:  # ignored, or a handler not set from Python: left alone
                continue
            old[s] = h
            _setsignal(s, run)
        yield tuple(old)
    finally:
        for s, h in old.items():
            _setsignal(s, h)


class _Deferred:
    """The deferred region (one reentrant instance: regions nest by a counter)."""

    __slots__ = ()

    def __enter__(self):
        global _depth
        if threading.get_ident() != _MAIN:
            return self
        if _depth:  # nested: a counter
            _depth += 1
            return self
        for s in TERMINATING:
            h = _getsignal(s)
            if callable(h) and not getattr(h, "_trajdb_aware", False):
                _swapped[s] = h
                _setsignal(s, _record)
        _depth = 1
        return self

    def __exit__(self, *exc):
        global _depth
        if threading.get_ident() != _MAIN:
            return False
        _depth -= 1
        if _depth:
            return False
        while _swapped:
            s, h = _swapped.popitem()
            _setsignal(s, h)
        while _pending:  # deliver in arrival order, in plain Python code: a handler may raise here
            s = _pending.pop(0)
            h = _getsignal(s)
            if callable(h):
                h(s, None)
            elif h == signal.SIG_DFL:
                signal.raise_signal(s)
        return False


_DEFERRED = _Deferred()


def deferred_signals() -> _Deferred:
    """A region (``with deferred_signals():``) in which SIGINT, SIGTERM and SIGHUP wait for its end.

    For calls of compiled kernels that take a Generator or a bit generator's
    pointers (see the module docstring); regions nest.
    """
    return _DEFERRED


def defers_signals(func):
    """Decorate ``func`` so that it runs in a :func:`deferred_signals` region."""
    @functools.wraps(func)
    def deferring(*args, **kwargs):
        with _DEFERRED:
            return func(*args, **kwargs)

    return deferring
