"""One lock per output file, without a race."""

from __future__ import annotations

import fcntl
import os

import pytest

from trajdb.database_files import _build_lock


# -- one lock per output: sweeps and builds ----------------------------------------------------------------------

def test_a_build_to_a_file_a_sweep_writes_is_refused_by_the_same_lock(tmp_path):
    from trajdb.locks import lock_path, output_lock

    out = tmp_path / "X.nc"
    with output_lock(out, "sweep") as lock:
        assert lock == lock_path(out) and lock.read_text().split() == ["sweep", str(os.getpid())]
        with pytest.raises(FileExistsError, match=r"another trajdb sweep is writing .*X\.nc now \(pid \d+, lock"):
            with _build_lock(out):
                pass
    assert not lock_path(out).exists()  # removed while it was held, then given back
    with _build_lock(out):  # free again
        pass


def _race(monkeypatch, lock, then_locked_by_another: bool):
    """Between this process's open of ``lock`` and its flock, the job that held the lock finishes (removes the
    file and gives the lock back) and, if ``then_locked_by_another``, a third job makes the file anew and locks
    it.  Returns the third job's descriptor (or None)."""
    real = fcntl.flock
    third = []

    def racing_flock(fd, op):
        if not third and op & fcntl.LOCK_EX:
            third.append(None)
            os.unlink(lock)  # the holder's exit
            if then_locked_by_another:
                other = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
                real(other, fcntl.LOCK_EX | fcntl.LOCK_NB)
                third[0] = other
        return real(fd, op)

    monkeypatch.setattr(fcntl, "flock", racing_flock)
    return third


def test_a_build_that_locks_a_removed_lock_file_tries_again_and_is_refused(tmp_path, monkeypatch):
    out = tmp_path / "X.nc"
    lock = tmp_path / ".X.nc.lock"
    lock.write_text("")  # the lock file of a build that is finishing
    third = _race(monkeypatch, lock, then_locked_by_another=True)
    try:
        with pytest.raises(FileExistsError, match="another trajdb build is writing"):
            with _build_lock(out):  # the old inode is free: locking it alone would let two builds run at once
                pass
    finally:
        if third and third[0] is not None:
            os.close(third[0])


def test_a_build_that_locks_a_removed_lock_file_holds_the_file_now_at_the_path(tmp_path, monkeypatch):
    out = tmp_path / "X.nc"
    lock = tmp_path / ".X.nc.lock"
    lock.write_text("")
    _race(monkeypatch, lock, then_locked_by_another=False)
    with _build_lock(out):
        assert lock.exists()
        with pytest.raises(FileExistsError, match="another trajdb build is writing"):
            with _build_lock(out):  # a later build opens the file at the path: it must find it locked
                pass
