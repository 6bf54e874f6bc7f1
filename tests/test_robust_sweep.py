"""Sweeps that never mix inputs, never gather a part changed by hand, and never race another job for an output."""

from __future__ import annotations

import fcntl
import os
import shutil

import pytest
import xarray as xr

from trajdb.cli import main
from trajdb.database_files import _build_lock
from trajdb.studies import sweep as tsweep
from trajdb.studies.sweep import run_sweep

QUICK_DES = {"des.t_final": 0.3, "des.t_transient": 0.15}
QUICK_SET = ["--set", "des.t_final=0.3", "--set", "des.t_transient=0.15"]


def _data(ds: xr.Dataset) -> xr.Dataset:
    return ds.drop_attrs(deep=False)


def _interrupted_sweep(monkeypatch, n_runs: int, **kwargs) -> None:
    """A fig5_22 sweep to ``kwargs["out"]`` interrupted (Ctrl-C) once ``n_runs`` runs are kept as parts."""
    real = tsweep.write_netcdf
    written = []

    def stop_after(ds, path, **kw):
        real(ds, path, **kw)
        written.append(path)
        if len(written) == n_runs:
            raise KeyboardInterrupt

    monkeypatch.setattr(tsweep, "write_netcdf", stop_after)
    with pytest.raises(KeyboardInterrupt, match=f"{n_runs} of 20 runs finished and kept in"):
        run_sweep("sweeps/fig5_22", overrides=QUICK_DES, progress=False, **kwargs)
    monkeypatch.setattr(tsweep, "write_netcdf", real)


def _one_line_error(capsys, rc, *fragments) -> str:
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.count("\n") == 1 and err.startswith("trajdb: error: ") and "Traceback" not in err, err
    for f in fragments:
        assert f in err, err
    return err


def _parts_state(parts):
    return sorted((p.name, p.stat().st_mtime_ns) for p in parts.iterdir())


# -- a resumed sweep never mixes runs made with other inputs ---------------------------------------------------

def test_a_resumed_sweep_with_another_database_is_refused_never_mixed(sim_database, tmp_path, monkeypatch, capsys):
    import netCDF4

    db = tmp_path / "db.nc"
    shutil.copyfile(sim_database, db)
    out = tmp_path / "fig5_22.nc"
    parts = tmp_path / "fig5_22.nc.parts"
    _interrupted_sweep(monkeypatch, 3, database=db, out=out)
    before = _parts_state(parts)
    argv = ["sweep", "--config", "sweeps/fig5_22", *QUICK_SET, "--out", str(tmp_path), "--quiet"]
    # another database (the same contents at another path): refused in one line, nothing computed or changed
    rc = main([*argv, "--database", str(sim_database)])
    _one_line_error(capsys, rc, "were made with a different sweep", "database.path", "refusing to mix them",
                    "--overwrite", "another --out")
    assert _parts_state(parts) == before and not out.exists()
    # the same path, other contents (one node of the database changed): refused, naming its checksum
    with netCDF4.Dataset(db, "r+") as nc:
        nc["e0"][5, 5, 5, 1, 1, 0] = 2 * float(nc["e0"][5, 5, 5, 1, 1, 0])
    rc = main([*argv, "--database", str(db)])
    err = _one_line_error(capsys, rc, "database.sha256")
    assert "database.path" not in err
    assert _parts_state(parts) == before and not out.exists()
    # with --overwrite the stale runs are discarded and every run is made on the database given
    notes = []
    res = run_sweep("sweeps/fig5_22", overrides=QUICK_DES, database=db, out=out, overwrite=True, progress=False,
                    notify=notes.append)
    assert res.n_tasks_run == 20 and any("discarded, starting again" in n for n in notes), notes
    assert res.dataset.attrs["database"] == str(db) and not parts.exists()


# -- a part changed after it was written is recomputed, never gathered -----------------------------------------

def test_a_part_changed_by_hand_is_reported_and_recomputed_never_gathered(sim_database, tmp_path, monkeypatch):
    import netCDF4
    import numpy as np

    ref = run_sweep("sweeps/fig5_22", overrides=QUICK_DES, database=sim_database, progress=False)
    out = tmp_path / "s.nc"
    parts = tmp_path / "s.nc.parts"
    _interrupted_sweep(monkeypatch, 4, database=sim_database, out=out)
    edited = parts / "case0002_seed0000.nc"
    with netCDF4.Dataset(edited, "r+") as nc:  # N 3 -> 16 where the run had 3 grains aloft
        n = nc["N"][:]
        at = int(np.flatnonzero(n == 3)[0])
        nc["N"][at] = 16
    unsigned = parts / "case0001_seed0000.nc"  # a part without its checksum (as an older trajdb wrote them)
    with netCDF4.Dataset(unsigned, "r+") as nc:
        if "run_sha256" in nc.ncattrs():
            nc.delncattr("run_sha256")
    notes = []
    res = run_sweep("sweeps/fig5_22", overrides=QUICK_DES, database=sim_database, out=out, progress=False,
                    notify=notes.append)
    assert any(edited.name in n and "changed after it was written" in n and "recomputing" in n for n in notes), notes
    assert any(unsigned.name in n and "no checksum" in n for n in notes), notes
    assert res.n_tasks_run == 20 - 4 + 2
    xr.testing.assert_identical(_data(res.dataset), _data(ref.dataset))
    with xr.open_dataset(out) as f:
        xr.testing.assert_identical(_data(f.load()), _data(ref.dataset))


def test_the_checksum_of_a_run_survives_its_part_file_and_sees_any_change(tmp_path):
    import numpy as np

    from trajdb.io import write_netcdf
    from trajdb.studies.sweep_parts import RUN_CHECKSUM, run_checksum

    ds = xr.Dataset({"N": ("time", np.array([1.0, 3.0, np.nan]), {"units": "1", "long_name": "grains"}),
                     "flag": ((), np.int32(1)), "label": ("case", np.array(["a"], dtype=object))},
                    coords={"time": ("time", [0.0, 0.1, 0.2], {"units": "s", "long_name": "time"})},
                    attrs={"mean_N": 2.0, "steady": True, "note": None, "n_events": np.int64(7)})
    path = write_netcdf(ds, tmp_path / "p.nc", title="t", extra_attrs={RUN_CHECKSUM: run_checksum(ds)})
    with xr.open_dataset(path) as f:
        back = f.load()
    assert back.attrs.pop(RUN_CHECKSUM) == run_checksum(ds) == run_checksum(back)
    changed = [back.assign(N=back.N.copy(data=[1.0, 16.0, np.nan])), back.assign_attrs(mean_N=2.5),
               back.assign(N=back.N.assign_attrs(units="m")), back.rename_vars(flag="flag2")]
    assert len({run_checksum(c) for c in changed} | {run_checksum(back)}) == len(changed) + 1


# -- one lock per output: sweeps and builds ----------------------------------------------------------------------

def test_a_second_sweep_to_the_same_out_is_refused_at_once(sim_database, tmp_path, monkeypatch, capsys):
    def no_work(*args, **kwargs):
        raise AssertionError("work started although another job holds the output's lock")

    monkeypatch.setattr(tsweep, "_sweep_model", no_work)  # the first thing a sweep does once it holds the lock
    out = tmp_path / "fig5_22.nc"
    argv = ["sweep", "--config", "sweeps/fig5_22", *QUICK_SET, "--database", str(sim_database), "--out",
            str(tmp_path), "--quiet"]
    with _build_lock(out):  # the lock a build (or another sweep) to this path holds
        rc = main(argv)
        _one_line_error(capsys, rc, "another trajdb build is writing", str(out), ".fig5_22.nc.lock",
                        f"pid {os.getpid()}")
        with pytest.raises(FileExistsError, match="another trajdb build is writing"):
            run_sweep("sweeps/fig5_22", overrides=QUICK_DES, database=sim_database, out=out, progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == []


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


@pytest.mark.slow  # two sweep processes; quick: the lock tests above
def test_two_sweep_processes_to_the_same_out_one_refused_at_once(sim_database, tmp_path):
    import signal
    import subprocess
    import sys
    import time

    argv = [sys.executable, "-m", "trajdb.cli", "sweep", "--config", "sweeps/fig5_22", "--set", "des.t_final=1",
            "--set", "des.t_transient=0.5", "--database", str(sim_database), "--out", str(tmp_path), "--quiet"]
    lock = tmp_path / ".fig5_22.nc.lock"
    first = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 300
        while not (lock.exists() and lock.read_text().startswith("sweep")):  # the first sweep holds the lock
            assert first.poll() is None, f"the first sweep ended before it was seen holding the lock: {first.stderr}"
            assert time.monotonic() < deadline, "the first sweep never took the lock"
            time.sleep(0.005)
        first.send_signal(signal.SIGSTOP)  # held where it is, whatever the machine's speed
        second = subprocess.run(argv, capture_output=True, text=True, timeout=300)
        first.send_signal(signal.SIGCONT)
        assert second.returncode == 2, second.stderr
        assert second.stderr.count("\n") == 1 and "Traceback" not in second.stderr, second.stderr
        assert f"another trajdb sweep is writing {tmp_path / 'fig5_22.nc'} now (pid {first.pid}," in second.stderr
        out, err = first.communicate(timeout=600)
        assert first.returncode == 0, err
        assert "20 runs computed" in out
    finally:
        if first.poll() is None:
            first.send_signal(signal.SIGCONT)
            first.kill()
            first.communicate()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig5_22.nc"]
