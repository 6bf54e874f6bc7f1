"""Issue 14, items 1-2: a build survives interrupts, lost workers, OS errors, corrupt parts and a second build."""

from __future__ import annotations

import errno
import fcntl
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from trajdb import cluster as tcluster
from trajdb import database
from trajdb.cli import main
from trajdb.database import build_database
from trajdb.grid import GridSpec
from trajdb.io import to_toml

from .conftest import interrupt_after

#: 20 blocks of 2072 trajectories: about 1.5 s of adaptive integration on 2 cores.
GRID = GridSpec(name="robust", e1=tuple(float(x) for x in np.geomspace(1e-9, 1e-5, 37)),
                theta1=(10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0),
                phi1=(0.0, 30.0, 60.0, 90.0, 120.0, 150.0, 180.0),
                d=(2e-4, 4e-4, 6e-4, 8e-4, 1e-3), ustar=(0.3, 0.4, 0.5, 0.6), z0=(0.001,))
#: 4 blocks of 24 trajectories, for the in-process tests.
TINY = GridSpec(name="tiny", e1=(1e-8, 1e-7, 1e-6), theta1=(30.0, 60.0), phi1=(0.0, 45.0, 90.0, 180.0),
                d=(2e-4, 4e-4), ustar=(0.3, 0.5), z0=(0.001,))


def _same_data(a, b):
    with xr.open_dataset(a) as x, xr.open_dataset(b) as y:
        xr.testing.assert_identical(x.drop_attrs(deep=False)[list(database.DATABASE_VARIABLES)],
                                    y.drop_attrs(deep=False)[list(database.DATABASE_VARIABLES)])


def _leftovers(folder: Path, name: str) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith((name, f".{name}")))


# --------------------------------------------------------------------------
# Interrupts (a real process, a real SIGINT)
# --------------------------------------------------------------------------

def _interrupt_tries(tmp_path, delays):
    grid = tmp_path / "g.toml"
    grid.write_text(to_toml({"grid": {k: (list(v) if isinstance(v, tuple) else v)
                                      for k, v in GRID.__dict__.items()}}))
    out = tmp_path / "X.nc"
    cmd = [sys.executable, "-m", "trajdb.cli", "build", "--grid", str(grid), "--out", str(out), "--method",
           "adaptive", "--quiet", "--workers", "2"]
    interrupted_with_parts = 0
    for delay in delays:
        if out.exists():  # the try before finished before its signal: start again
            out.unlink()
        res = interrupt_after(cmd, delay, 15)
        if res is None:
            pytest.fail(f"build interrupted after {delay} s hung for more than 15 s")
        returncode, err, took = res
        assert "Traceback" not in err, (delay, err)
        if returncode == 0:
            continue
        if returncode == -signal.SIGINT and not err and out.exists():
            # the signal came while the finished build's interpreter was shutting down (after Python restored
            # the default SIGINT action): the database was complete before, nothing to resume
            database.open_database(out).close()
            continue
        assert returncode == 130, (delay, returncode, err)
        assert err.strip().splitlines()[-1].startswith("trajdb: interrupted"), err
        assert took < 10, (delay, took)
        parts = out.with_name(out.name + ".parts")
        interrupted_with_parts += parts.is_dir() and any(parts.glob("part_*.npz"))
    # resume to the end (unless the last try finished before its signal) and compare with an uninterrupted build
    if not out.exists():
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, res.stderr
    ref = tmp_path / "ref.nc"
    build_database(GRID, ref, method="adaptive", scheduler="synchronous", progress=False)
    _same_data(out, ref)
    assert _leftovers(tmp_path, "X.nc") == ["X.nc"]
    return interrupted_with_parts


@pytest.mark.slow  # timing-sensitive real signals: `make test-all` (passes on a quiet machine; see the note)
def test_interrupted_build_exits_130_fast_and_resumes_to_the_same_data(tmp_path):
    n = _interrupt_tries(tmp_path, [0.3, 1.5, 2.5, 3.2])
    assert n >= 1  # at least one try was interrupted with parts written


@pytest.mark.slow
def test_ten_interrupts_in_a_row_never_hang(tmp_path):
    _interrupt_tries(tmp_path, [0.2, 0.8, 1.4, 2.0, 2.6, 3.0, 3.3, 3.6, 4.0, 4.5])


def test_interrupt_flag_defers_sigint_to_the_wait_loop():
    # as in an interactive run, even if this test run was started with SIGINT ignored (a background job)
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        _defers()
    finally:
        signal.signal(signal.SIGINT, old)


def _defers():
    with tcluster.interrupt_flag() as stop:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)
        assert stop.is_set()  # no KeyboardInterrupt raised in the middle of things
        runner = tcluster.make_runner("synchronous")
        with pytest.raises(KeyboardInterrupt):
            runner.run([("a", abs, (1,))], lambda k, r: None, stop)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_default_runner_is_plain_threads_and_stops_within_a_poll():
    runner = tcluster.make_runner(None, 2)
    assert isinstance(runner, tcluster._Threads) and runner.label == "threads"
    got = {}
    runner.run([(i, pow, (i, 2)) for i in range(10)], got.__setitem__)
    assert got == {i: i * i for i in range(10)}
    with pytest.raises(ZeroDivisionError):  # a task's exception reaches the caller
        runner.run([("a", divmod, (1, 0))], lambda k, r: None)
    # the stop flag (Ctrl-C): KeyboardInterrupt within a poll while tasks still run; no task is started after it
    started = []

    def slow(i):
        started.append(i)
        time.sleep(1.0)
        return i

    stop = threading.Event()
    threading.Timer(0.3, stop.set).start()
    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        runner.run([(i, slow, (i,)) for i in range(8)], lambda k, r: pytest.fail("no result after the stop"), stop)
    assert time.monotonic() - t0 < 0.3 + 2 * tcluster.POLL_S
    time.sleep(1.5)  # the two running tasks have finished by now
    assert sorted(started) == [0, 1], started
    runner.close()


def test_default_runner_does_not_import_dask():
    code = ("import sys; from trajdb import cluster; r = cluster.make_runner(None, 2); out = {}; "
            "r.run([(i, abs, (-i,)) for i in range(4)], out.__setitem__); r.close(); "
            "print(out == {i: i for i in range(4)}, 'distributed' in sys.modules, 'dask' in sys.modules)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.stdout.split() == ["True", "False", "False"], (res.stdout, res.stderr)


def test_dashboard_keeps_the_dask_cluster_of_threads(monkeypatch):
    made = []

    class Fake:
        def __init__(self, scheduler, workers, **kw):
            made.append((scheduler, workers, kw["dashboard"]))

    monkeypatch.setattr(tcluster, "_Distributed", Fake)
    tcluster.make_runner("threads", 2, dashboard=True)
    tcluster.make_runner("processes", 2)
    assert made == [("threads", 2, True), ("processes", 2, False)]


# --------------------------------------------------------------------------
# The local cluster: loopback only, no dashboard
# --------------------------------------------------------------------------

def test_local_cluster_listens_on_loopback_only_without_dashboard():
    runner = tcluster.make_runner("processes", 1)
    try:
        sched = runner._own[1].scheduler
        assert sched.address.startswith("tcp://127.0.0.1:")
        http = [s.getsockname()[0] for s in sched.http_server._sockets.values()]
        assert http and all(h == "127.0.0.1" for h in http), http
        paths = [r.matcher.regex.pattern for r in sched.http_application.wildcard_router.rules]
        assert not any(p.startswith("/status") for p in paths), paths  # no dashboard
        assert 8787 not in [s.getsockname()[1] for s in sched.http_server._sockets.values()]
        assert runner.client.submit(abs, -3).result() == 3
    finally:
        runner.close()


# --------------------------------------------------------------------------
# Lost workers and schedulers (a tcp:// cluster in this process)
# --------------------------------------------------------------------------

def _tcp_cluster(n_workers):
    from distributed import LocalCluster

    return LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=False, protocol="tcp",
                        host="127.0.0.1", scheduler_port=0, dashboard_address=None,
                        scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"})


def test_no_workers_is_said_and_worker_timeout_stops_with_parts_kept(tmp_path, monkeypatch):
    monkeypatch.setattr(tcluster, "NO_WORKER_NOTICE_S", 0.3)
    out = tmp_path / "X.nc"
    notes = []
    with _tcp_cluster(1) as cl:
        orig = database._write_part
        calls = []

        def write_then_lose_the_worker(path, *a):
            orig(path, *a)
            calls.append(path)
            if len(calls) == 1:
                cl.scale(0)

        monkeypatch.setattr(database, "_write_part", write_then_lose_the_worker)
        t0 = time.monotonic()
        with pytest.raises(tcluster.ClusterError, match="no workers at tcp://127.0.0.1:.* for 1.5 s"):
            build_database(TINY, out, method="adaptive", scheduler=cl.scheduler_address, worker_timeout=1.5,
                           progress=False, notify=notes.append)
        assert time.monotonic() - t0 < 20
        assert any(n.startswith(f"0 workers at {cl.scheduler_address}: waiting") for n in notes), notes
        parts = out.with_name("X.nc.parts")
        assert len(list(parts.glob("part_*.npz"))) >= 1 and not out.exists()
        # a worker joins again: the rerun resumes and finishes
        monkeypatch.setattr(database, "_write_part", orig)
        cl.scale(1)
        cl.wait_for_workers(1, timeout=20)
        build_database(TINY, out, method="adaptive", scheduler=cl.scheduler_address, progress=False)
    ref = tmp_path / "ref.nc"
    build_database(TINY, ref, method="adaptive", scheduler="synchronous", progress=False)
    _same_data(out, ref)


def test_lost_scheduler_is_one_line(tmp_path, monkeypatch):
    out = tmp_path / "X.nc"
    cl = _tcp_cluster(1)
    orig = database._write_part

    def write_then_lose_the_scheduler(path, *a):
        orig(path, *a)
        cl.close()

    monkeypatch.setattr(database, "_write_part", write_then_lose_the_scheduler)
    t0 = time.monotonic()
    with pytest.raises(tcluster.ClusterError, match="lost the dask scheduler at tcp://"):
        build_database(TINY, out, method="adaptive", scheduler=cl.scheduler_address, progress=False,
                       notify=lambda m: None)
    assert time.monotonic() - t0 < 40


# --------------------------------------------------------------------------
# OS errors, corrupt parts, a second build, memory
# --------------------------------------------------------------------------

def _grid_file(tmp_path, spec=TINY):
    g = tmp_path / "g.toml"
    g.write_text(to_toml({"grid": {k: (list(v) if isinstance(v, tuple) else v) for k, v in spec.__dict__.items()}}))
    return str(g)


def test_full_disk_on_the_first_part_leaves_nothing(tmp_path, monkeypatch, capsys):
    def full(path, *a):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(database, "_write_part", full)
    out = tmp_path / "X.nc"
    rc = main(["build", "--grid", _grid_file(tmp_path), "--out", str(out), "--method", "adaptive", "--quiet",
               "--scheduler", "synchronous"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1, err
    assert "X.nc.parts/part_" in err and "No space left on device" in err
    assert _leftovers(tmp_path, "X.nc") == []  # no parts folder, no manifest, no lock


def test_hdf_error_at_assembly_is_one_line_and_keeps_the_parts(tmp_path, monkeypatch, capsys):
    def hdf_error(self, *a, **k):
        raise RuntimeError("NetCDF: HDF error")

    out = tmp_path / "X.nc"
    monkeypatch.setattr(xr.Dataset, "to_netcdf", hdf_error)
    monkeypatch.setattr(database, "_write_part", lambda path, *a: path.write_bytes(b"x"))  # parts "written"
    monkeypatch.setattr(database, "_assemble", lambda *a, **k: xr.Dataset().to_netcdf(out))
    rc = main(["build", "--grid", _grid_file(tmp_path), "--out", str(out), "--method", "adaptive", "--quiet",
               "--scheduler", "synchronous"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "NetCDF: HDF error" in err and str(out) in err, err
    assert not out.exists() and (tmp_path / "X.nc.parts").is_dir()


def test_write_netcdf_cleans_up_after_an_hdf_error(tmp_path, monkeypatch):
    from trajdb.io import write_netcdf

    real = xr.Dataset.to_netcdf

    def half_then_fail(self, path, *a, **k):
        real(self, path, *a, **k)
        raise RuntimeError("NetCDF: HDF error")

    monkeypatch.setattr(xr.Dataset, "to_netcdf", half_then_fail)
    with pytest.raises(OSError, match="cannot write .*x.nc: NetCDF: HDF error"):
        write_netcdf(xr.Dataset({"a": ("t", [1.0])}), tmp_path / "x.nc", title="t")
    assert list(tmp_path.iterdir()) == []


def test_stale_temporary_files_of_a_killed_assembly_are_removed(tmp_path):
    out = tmp_path / "X.nc"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()
    stale = tmp_path / f".X.nc.tmp-{dead}"
    stale.write_bytes(b"half a file")
    build_database(TINY, out, method="adaptive", scheduler="synchronous", progress=False)
    assert not stale.exists() and _leftovers(tmp_path, "X.nc") == ["X.nc"]


def test_corrupt_part_is_recomputed(tmp_path):
    out = tmp_path / "X.nc"
    build_database(TINY, out, method="adaptive", scheduler="synchronous", progress=False, keep_parts=True)
    first = tmp_path / "first.nc"
    out.rename(first)
    part = sorted((tmp_path / "X.nc.parts").glob("part_*.npz"))[1]
    part.write_bytes(part.read_bytes()[:200])  # truncated
    notes = []
    build_database(TINY, out, method="adaptive", scheduler="synchronous", progress=False, notify=notes.append)
    assert len(notes) == 1 and part.name in notes[0] and "corrupt" in notes[0] and "recomputing" in notes[0]
    _same_data(out, first)
    with xr.open_dataset(out) as ds:
        assert ds.attrs["build_sessions"] == 2  # the first build's session was kept with its parts


def test_damaged_part_is_recomputed(tmp_path):
    out = tmp_path / "X.nc"
    build_database(TINY, out, method="adaptive", scheduler="synchronous", progress=False, keep_parts=True)
    first = tmp_path / "first.nc"
    out.rename(first)
    part = sorted((tmp_path / "X.nc.parts").glob("part_*.npz"))[2]
    data = bytearray(part.read_bytes())
    data[len(data) // 2] ^= 0x40  # one bit inside the arrays: the zip CRC no longer matches
    part.write_bytes(bytes(data))
    notes = []
    build_database(TINY, out, method="adaptive", scheduler="synchronous", progress=False, notify=notes.append)
    assert len(notes) == 1 and part.name in notes[0] and "corrupt" in notes[0], notes
    _same_data(out, first)


def _legacy_part(spec, idx, arrays, path):
    """A part as trajdb wrote it before the .npz parts: a NetCDF file of the block over all six axes."""
    from trajdb.trajectory import VARIABLE_ATTRS

    i_d, i_u, i_z = idx
    coords = {ax: (ax, spec.axis(ax), VARIABLE_ATTRS[ax]) for ax in ("e1", "theta1", "phi1")}
    coords.update({"d": ("d", [spec.d[i_d]]), "ustar": ("ustar", [spec.ustar[i_u]]), "z0": ("z0", [spec.z0[i_z]])})
    ds = xr.Dataset({k: (database.AXES, arrays[k][..., None, None, None]) for k in database.DATABASE_VARIABLES},
                    coords=coords)
    ds.attrs["total_steps"] = int(arrays["_total_steps"])
    ds.attrs["compute_seconds"] = float(arrays["_seconds"])
    ds.to_netcdf(path, engine="netcdf4", format="NETCDF4")


def test_parts_of_an_older_build_resume(tmp_path):
    """NetCDF parts left by an interrupted build of an older trajdb are read, not recomputed."""
    out = tmp_path / "X.nc"
    build_database(TINY, out, method="adaptive", scheduler="synchronous", progress=False, keep_parts=True)
    first = tmp_path / "first.nc"
    out.rename(first)
    parts = tmp_path / "X.nc.parts"
    npz = sorted(parts.glob("part_*.npz"))
    shape = (len(TINY.e1), len(TINY.theta1), len(TINY.phi1))
    for f in npz[:3]:
        idx = tuple(int(x) for x in np.load(f)["block"])
        _legacy_part(TINY, idx, database._read_part(f, idx, shape), f.with_suffix(".nc"))
        f.unlink()
    npz[3].unlink()  # one block left to compute
    notes = []
    build_database(TINY, out, method="adaptive", scheduler="synchronous", progress=False, notify=notes.append)
    assert notes == []
    _same_data(out, first)
    with xr.open_dataset(out) as a, xr.open_dataset(first) as b:
        assert a.attrs["total_steps"] == b.attrs["total_steps"] and a.attrs["build_sessions"] == 2
    assert not parts.exists()


def test_a_second_build_to_the_same_output_is_refused(tmp_path, capsys):
    out = tmp_path / "X.nc"
    with open(tmp_path / ".X.nc.lock", "a+") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)  # a build in progress holds this
        rc = main(["build", "--grid", _grid_file(tmp_path), "--out", str(out), "--quiet", "--scheduler",
                   "synchronous"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "another trajdb build is writing" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "X.nc.parts").exists() and not out.exists()


def test_a_grid_too_big_for_memory_is_refused_before_work(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr("trajdb.checks.available_memory", lambda: 1 << 20)  # 1 MiB free
    out = tmp_path / "X.nc"
    rc = main(["build", "--grid", _grid_file(tmp_path, GRID), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "needs about" in err and "is available" in err and "2,072 trajectories" in err, err
    assert _leftovers(tmp_path, "X.nc") == []


def test_provenance_counts_every_session_of_a_resumed_build(tmp_path, monkeypatch):
    out = tmp_path / "X.nc"
    orig = database._write_part
    n = []

    def stop_after_two(path, *a):
        orig(path, *a)
        n.append(1)
        if len(n) == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(database, "_write_part", stop_after_two)
    with pytest.raises(KeyboardInterrupt, match="2 of 4 parts finished and kept"):
        build_database(TINY, out, method="adaptive", scheduler="synchronous", progress=False)
    monkeypatch.setattr(database, "_write_part", orig)
    build_database(TINY, out, method="adaptive", scheduler="synchronous", progress=False)
    ref = tmp_path / "ref.nc"
    build_database(TINY, ref, method="adaptive", scheduler="synchronous", progress=False)
    with xr.open_dataset(out) as a, xr.open_dataset(ref) as b:
        assert a.attrs["build_sessions"] == 2 and b.attrs["build_sessions"] == 1
        assert a.attrs["total_steps"] == b.attrs["total_steps"]  # every block counted, not only the resumed ones
        assert a.attrs["build_task_seconds"] > 0
