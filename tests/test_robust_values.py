"""Robust values: a database's values checked when it is opened, NetCDF files opened and written from
threads of one process, and grids of many tiny blocks refused before a build starts."""

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import netCDF4
import numpy as np
import pytest

from trajdb.database import (MAX_SMALL_BLOCKS, MIN_TRAJECTORIES_PER_BLOCK, build_database, check_blocks,
                             open_database)
from trajdb.grid import GridSpec, load_grid

from .cli_helpers import one_line_error, run

ROOT = Path(__file__).resolve().parents[1]
TINY = dict(e1=(1e-8, 1e-7, 1e-6), theta1=(30.0, 60.0), phi1=(0.0,), d=(3e-4, 5e-4), ustar=(0.4, 0.5),
            z0=(1e-3,), name="tiny")


@pytest.fixture(scope="module")
def tiny_database(tmp_path_factory):
    """A 24-node database (every node landed), built once for this file."""
    path = tmp_path_factory.mktemp("values") / "tiny.nc"
    build_database(GridSpec(**TINY), path, method="adaptive", scheduler="synchronous", progress=False)
    return path


def _edited(tiny_database, tmp_path, var, value, node=(1, 0, 0, 1, 0, 0)):
    """A copy of the tiny database with ``var`` set to ``value`` at ``node`` (netCDF4, in place)."""
    path = tmp_path / f"edited_{var}.nc"
    shutil.copyfile(tiny_database, path)
    with netCDF4.Dataset(path, "a") as nc:
        nc.set_auto_maskandscale(False)
        nc[var][node] = value
    return path


# --------------------------------------------------------------------------
# A database's values
# --------------------------------------------------------------------------

def test_the_tiny_database_is_sound_and_opens(tiny_database):
    with open_database(tiny_database) as ds:
        assert (ds.status.values == 0).all() and np.isfinite(ds.e0.values).all()


@pytest.mark.parametrize("var, value", [("e0", np.nan), ("t_impact", np.inf), ("hop_length", -np.inf)])
def test_a_non_finite_value_at_a_landed_node_is_refused_in_one_line(tiny_database, tmp_path, var, value):
    path = _edited(tiny_database, tmp_path, var, value)
    with pytest.raises(ValueError) as info:
        open_database(path)
    msg = str(info.value)
    assert "\n" not in msg
    for fragment in (str(path), f"variable {var} has a non-finite value where status = 0 (landed)",
                     "at 1 of 24 nodes", f"{var} = {value!r}",
                     "(e1=1e-07, theta1=30, phi1=0, d=0.0005, ustar=0.4, z0=0.001)",
                     "allowed: status 0 (landed) with every variable finite, or status 1 (not landed within "
                     "t_max), 2 (step-size failure or step cap), 4 (invalid result) with any values (not used)"):
        assert fragment in msg, (fragment, msg)


def test_a_status_that_does_not_exist_is_refused(tiny_database, tmp_path):
    path = _edited(tiny_database, tmp_path, "status", 7, node=(0, 1, 0, 0, 1, 0))
    with pytest.raises(ValueError, match=r"variable status has a status other than \[0, 1, 2, 4\] at 1 of 24 "
                                         r"nodes, e\.g\. status = 7 at \(e1=1e-08, theta1=60"):
        open_database(path)


def test_a_not_landed_node_may_hold_nan(tiny_database, tmp_path):
    path = _edited(tiny_database, tmp_path, "status", 1)
    with netCDF4.Dataset(path, "a") as nc:
        nc.set_auto_maskandscale(False)
        nc["e0"][1, 0, 0, 1, 0, 0] = np.nan
    with open_database(path) as ds:
        assert int(ds.status.values[1, 0, 0, 1, 0, 0]) == 1


def test_a_file_edited_after_it_was_opened_is_checked_again(tiny_database, tmp_path):
    path = tmp_path / "later.nc"
    shutil.copyfile(tiny_database, path)
    open_database(path).close()  # sound: checked once in this process
    with netCDF4.Dataset(path, "a") as nc:
        nc.set_auto_maskandscale(False)
        nc["z_max"][0, 0, 0, 0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="variable z_max has a non-finite value"):
        open_database(path)
    open_database(path, check_values=False).close()  # the layout alone is still sound


def test_a_sound_version_is_remembered_across_processes_and_an_edit_is_checked_again(tiny_database, tmp_path,
                                                                                    monkeypatch):
    """Another process (here: this one with its memory of checked files emptied) trusts the marker that the
    cache folder holds for a version found sound, and only for that version."""
    from trajdb import database, lookup_cache

    path = tmp_path / "marked.nc"
    shutil.copyfile(tiny_database, path)
    open_database(path).close()
    assert lookup_cache.values_checked(path)
    monkeypatch.setattr(database, "_CHECKED", {})
    reads = []
    monkeypatch.setattr(database, "check_database_values", lambda nc, p: reads.append(p))
    open_database(path).close()
    assert reads == []  # the marker spared the read
    monkeypatch.undo()
    with netCDF4.Dataset(path, "a") as nc:  # an edit in place: a new version, not marked
        nc.set_auto_maskandscale(False)
        nc["e0"][0, 0, 0, 0, 0, 0] = np.nan
    assert not lookup_cache.values_checked(path)
    monkeypatch.setattr(database, "_CHECKED", {})
    with pytest.raises(ValueError, match="variable e0 has a non-finite value"):
        open_database(path)


def test_the_lookup_on_the_command_line_refuses_the_database_in_one_line(tiny_database, tmp_path, capsys):
    path = _edited(tiny_database, tmp_path, "e0", np.nan)
    one_line_error(run(capsys, "query", "--database", str(path), "--e1", "1e-7", "--theta1", "30", "--phi1", "0",
                        "--d", "5e-4", "--ustar", "0.4", "--z0", "1e-3"),
                    str(path), "variable e0 has a non-finite value", "allowed: status 0 (landed)")


# --------------------------------------------------------------------------
# NetCDF from threads of one process
# --------------------------------------------------------------------------

_THREADS = textwrap.dedent("""
    import sys, threading
    import dask.array, numpy as np, xarray as xr  # imported first, as a sweep's parent does opening the database
    from trajdb.database import open_database
    from trajdb.io import write_netcdf

    path, out, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
    small = xr.Dataset({"a": ("x", np.arange(1000.0))})
    errors = []

    def read():
        try:
            for _ in range(n):
                with open_database(path) as ds:
                    assert (ds["status"].values == 0).all() and np.isfinite(ds["e0"].isel(d=0).values).all()
        except Exception as exc:
            errors.append(exc)

    def write():
        try:
            for i in range(n):
                write_netcdf(small, f"{out}/w{i % 3}.nc", title="t")
        except Exception as exc:
            errors.append(exc)

    threads = [threading.Thread(target=f) for f in (read, read, write)]
    [t.start() for t in threads]
    [t.join() for t in threads]
    print("errors:", errors)
    sys.exit(1 if errors else 0)
""")


@pytest.mark.parametrize("call", ["open", "read", "write"])
def test_netcdf_calls_wait_for_the_thread_holding_the_lock(tiny_database, tmp_path, call):
    import threading

    import xarray as xr

    from trajdb.io import NETCDF_LOCK, write_netcdf

    small = xr.Dataset({"a": ("x", np.arange(3.0))})
    ds = open_database(tiny_database)
    calls = {"open": lambda: open_database(tiny_database).close(), "read": lambda: ds["e0"].values,
             "write": lambda: write_netcdf(small, tmp_path / "w.nc", title="t")}
    held, release, done = threading.Event(), threading.Event(), threading.Event()

    def hold():
        with NETCDF_LOCK:
            held.set()
            release.wait(60)

    def work():
        calls[call]()
        done.set()

    holder = threading.Thread(target=hold, daemon=True)
    holder.start()
    assert held.wait(60)
    worker = threading.Thread(target=work, daemon=True)
    worker.start()
    try:
        assert not done.wait(0.5), f"{call} went ahead while another thread held NETCDF_LOCK"
    finally:
        release.set()
    assert done.wait(60)
    ds.close()


@pytest.mark.slow  # three subprocesses of 40 rounds; without the lock 2 of 4 runs of 20 crashed (SIGBUS, SIGABRT)
def test_threads_open_and_write_netcdf_files_at_once(tiny_database, tmp_path):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    script = tmp_path / "threads.py"
    script.write_text(_THREADS)
    for _ in range(3):
        r = subprocess.run([sys.executable, str(script), str(tiny_database), str(tmp_path), "40"], env=env,
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, (r.returncode, r.stdout[-1000:], r.stderr[-3000:])


@pytest.mark.slow  # three CLI sweeps of 20 DES runs each
def test_a_threaded_sweep_runs_again_and_again_and_matches_the_serial_one(sim_database, tmp_path):
    import xarray as xr

    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
           "TRAJDB_CACHE_DIR": str(tmp_path / "cache")}
    base = [sys.executable, "-m", "trajdb.cli", "sweep", "--config", "sweeps/fig5_22", "--set", "des.t_final=0.3",
            "--set", "des.t_transient=0.15", "--database", str(sim_database), "--quiet"]
    runs = {}
    for name, extra in [("serial", []), ("threads1", ["--scheduler", "threads", "--workers", "2"]),
                        ("threads2", ["--scheduler", "threads", "--workers", "2"])]:
        r = subprocess.run(base + ["--out", str(tmp_path / name)] + extra, env=env, capture_output=True, text=True,
                           timeout=600)
        assert r.returncode == 0, (name, r.returncode, r.stderr[-3000:])
        with xr.open_dataset(tmp_path / name / "fig5_22.nc") as ds:
            runs[name] = ds.load().drop_attrs(deep=False)
    for name in ("threads1", "threads2"):
        xr.testing.assert_identical(runs[name], runs["serial"])


# --------------------------------------------------------------------------
# Grids of many tiny blocks
# --------------------------------------------------------------------------

def _grid(n_d, n_u, n_e1, n_theta1, name="tiny_blocks"):
    return GridSpec(e1=tuple(np.geomspace(1e-8, 1e-6, n_e1)), theta1=tuple(np.linspace(20.0, 70.0, n_theta1)),
                    phi1=(0.0,), d=tuple(np.linspace(2e-4, 1e-3, n_d)), ustar=tuple(np.linspace(0.2, 0.7, n_u)),
                    z0=(1e-3,), name=name)


def test_a_grid_of_300_x_300_tiny_blocks_is_refused_with_an_estimate():
    with pytest.raises(ValueError) as info:
        check_blocks(_grid(300, 300, 5, 5))
    msg = str(info.value)
    assert "\n" not in msg
    for fragment in ("grid 'tiny_blocks': 90,000 blocks (d x ustar x z0 = 300 x 300 x 1; one task, part file and "
                     "NetCDF chunk each) of 25 trajectories (e1 x theta1 x phi1 = 5 x 5 x 1)",
                     "~30 min of fixed cost (~20 ms per block), more than the adaptive integration of its 2,250,000 "
                     "trajectories (~7.5 min)",
                     "in the grid TOML give at most 1,000 (d, ustar, z0) nodes, or at least 100 e1 x theta1 x phi1 "
                     "nodes per block"):
        assert fragment in msg, (fragment, msg)


def test_the_limits_of_a_grid_of_small_blocks():
    assert (MAX_SMALL_BLOCKS, MIN_TRAJECTORIES_PER_BLOCK) == (1000, 100)
    check_blocks(_grid(25, 40, 1, 1))  # 1,000 blocks of one trajectory: a short build
    check_blocks(_grid(300, 300, 10, 10))  # 90,000 blocks of 100: long, but mostly integration
    with pytest.raises(ValueError, match="1,001 blocks"):
        check_blocks(_grid(1001, 1, 9, 11))  # 99 trajectories each


@pytest.mark.parametrize("preset", ["table21", "surrogate", "pipelines/table21x10.toml"])
def test_the_preset_grids_are_accepted(preset):
    check_blocks(load_grid(preset if "/" not in preset else ROOT / preset))


def test_a_build_of_tiny_blocks_is_refused_before_anything_is_made(tmp_path, capsys):
    out = tmp_path / "db.nc"
    with pytest.raises(ValueError, match="90,000 blocks"):
        build_database(_grid(300, 300, 5, 5), out, progress=False)
    assert list(tmp_path.iterdir()) == []
    grid = tmp_path / "grid.toml"
    grid.write_text(_grid(300, 300, 5, 5).to_toml())
    one_line_error(run(capsys, "build", "--grid", str(grid), "--out", str(out), "--quiet"),
                    "90,000 blocks", "at least 100 e1 x theta1 x phi1 nodes per block")
    assert list(tmp_path.iterdir()) == [grid]


def test_threads_find_dask_imported_before_they_start():
    """xarray imports dask lazily; two threads doing so at once can see a half-initialised module, so the
    thread runner, where xarray is loaded, imports it before it starts its threads (checked in a fresh
    interpreter; without xarray it imports nothing: tests/test_robust_build.py)."""
    code = textwrap.dedent("""
        import sys
        import xarray
        from trajdb.cluster import _Threads
        assert "dask" not in sys.modules
        seen = []
        _Threads(2).run([(i, lambda: "dask.base" in sys.modules, ()) for i in range(2)],
                        lambda key, value: seen.append(value))
        print(seen)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                         env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[True, True]"
