"""The one lock on an output path: one trajdb job at a time writes a file (a database build, a sweep).

:func:`output_lock` holds an exclusive ``flock`` on ``.<name>.lock`` beside
the output.  A second job that asks for the lock of the same path while it
is held is refused at once, in one line (``FileExistsError``).

The lock file is removed when the lock is given back, and removed while it
is still held: a job that opened the file just before (and so holds a
descriptor of a file no longer at the path) gets the lock of that removed
file once it is free, sees that the file at the path is not the one it
locked (:func:`_is_the_file_at`), and tries again on the file now there.
Without that check two jobs could each hold "the" lock, one on the removed
file and one on a new one.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from pathlib import Path

from trajdb.io import output_error

__all__ = ["output_lock", "lock_path"]

#: The jobs that take an output lock (what a refused job names as the holder).
JOBS = ("build", "sweep")

#: Tries to lock a lock file that keeps being replaced under this process, before giving up.
_TRIES = 50


def lock_path(path) -> Path:
    """The lock file of the output ``path``: ``.<name>.lock`` in the same folder."""
    path = Path(path)
    return path.with_name(f".{path.name}.lock")


def _is_the_file_at(fd: int, lock: Path) -> bool:
    """Whether the open file ``fd`` is the file at ``lock`` now (not one removed or replaced since it was opened)."""
    try:
        at = os.stat(lock, follow_symlinks=False)
    except FileNotFoundError:
        return False
    st = os.fstat(fd)
    return (st.st_dev, st.st_ino) == (at.st_dev, at.st_ino)


def _holder(fd: int) -> tuple[str | None, str | None]:
    """(job, pid) the holder of the lock file ``fd`` wrote into it, or ``None`` for what cannot be read."""
    try:
        words = os.pread(fd, 64, 0).decode("ascii", "replace").split()
    except OSError:
        return None, None
    job = words[0] if words and words[0] in JOBS else None
    pid = words[1] if len(words) > 1 and words[1].isdigit() else None
    return job, pid


def _acquire(path: Path, lock: Path, job: str) -> int:
    """A descriptor of ``lock``, exclusively locked and still the file at ``lock``; ``FileExistsError`` if another
    job holds it."""
    flags = os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_NOFOLLOW", 0)
    for _ in range(_TRIES):
        try:
            fd = os.open(lock, flags, 0o644)
        except OSError as exc:
            raise output_error(path, exc) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder, pid = _holder(fd)
            os.close(fd)
            raise FileExistsError(f"another trajdb {holder or job} is writing {path} now ("
                                  + (f"pid {pid}, " if pid else "") + f"lock {lock}); wait for it to finish, "
                                  "or choose another output path") from None
        except OSError as exc:
            os.close(fd)
            raise output_error(lock, exc) from None
        if _is_the_file_at(fd, lock):
            return fd
        os.close(fd)  # removed (and perhaps made anew) by the job that held it: lock the file there now
    raise OSError(f"cannot lock {path}: its lock file {lock} was replaced {_TRIES} times while this job locked it")


@contextlib.contextmanager
def output_lock(path, job: str = "build"):
    """Hold the exclusive lock of the output ``path`` for a ``job`` (one of :data:`JOBS`) while the block runs.

    Parameters
    ----------
    path : path
        The output file; its folder must exist.
    job : str
        What holds the lock, written into the lock file with the process id, so that a refused job can
        say who holds it.

    Raises
    ------
    FileExistsError
        Another job holds the lock (one line, naming ``path`` and the lock file).
    OSError
        The lock file cannot be made (one line, naming ``path``).
    """
    if job not in JOBS:
        raise ValueError(f"job = {job!r}: allowed {list(JOBS)}")
    path = Path(path)
    lock = lock_path(path)
    fd = _acquire(path, lock, job)
    try:
        with contextlib.suppress(OSError):
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{job} {os.getpid()}\n".encode("ascii"), 0)
        yield lock
    finally:
        try:
            if _is_the_file_at(fd, lock):  # removed while still held (see the module docstring)
                with contextlib.suppress(OSError):
                    os.unlink(lock)
        finally:
            os.close(fd)
