"""Database builds: values, schedulers, crash safety, file checks."""

import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import tomllib

import numpy as np
import pytest
import xarray as xr

import trajdb
from trajdb.database import DATABASE_VARIABLES, build_database, open_database
from trajdb.grid import GridSpec
from trajdb.io import to_toml

SMALL = GridSpec(e1=(1e-8, 1e-7, 1e-6), theta1=(20.0, 45.0, 70.0), phi1=(0.0, 90.0, 180.0),
                 d=(3e-4, 6e-4), ustar=(0.3, 0.6), z0=(1e-3, 5e-3), name="small")


@pytest.fixture(scope="module")
def small_db(tmp_path_factory):
    path = tmp_path_factory.mktemp("db") / "small.nc"
    build_database(SMALL, path, method="adaptive", scheduler="synchronous", progress=False)
    return path


def _assert_same_data(a: xr.Dataset, b: xr.Dataset):
    for v in DATABASE_VARIABLES:
        np.testing.assert_array_equal(a[v].values, b[v].values, err_msg=v)
    for ax in a.dims:
        np.testing.assert_array_equal(a[ax].values, b[ax].values)


def test_values_equal_integrate_at_random_nodes(small_db, rng):
    ds = open_database(small_db).load()
    assert ds.e0.dims == ("e1", "theta1", "phi1", "d", "ustar", "z0")
    idx = [rng.integers(0, n, 25) for n in ds.e0.shape]
    pts = {ax: ds[ax].values[i] for ax, i in zip(ds.e0.dims, idx)}
    direct = trajdb.integrate(**pts, method="adaptive")
    for v in ("e0", "theta0", "phi0", "t_impact", "x_impact", "y_impact", "z_max", "status"):
        np.testing.assert_array_equal(ds[v].values[tuple(idx)], direct[v].values, err_msg=v)
    np.testing.assert_array_equal(ds.energy_gain.values[tuple(idx)], direct.e0.values / pts["e1"])
    np.testing.assert_array_equal(ds.hop_length.values[tuple(idx)],
                                  np.hypot(direct.x_impact.values, direct.y_impact.values))


def test_attributes_present_and_round_trip(small_db):
    ds = open_database(small_db)
    a = ds.attrs
    for key in ("Conventions", "title", "history", "date_created", "trajdb_version", "trajdb_git_commit",
                "method", "adaptive_rtol", "adaptive_atol", "t_max_s", "physics_rho_air", "physics_g",
                "physics_nu_air", "physics_kappa", "physics_rho_sand", "grid_spec_toml"):
        assert key in a, key
    assert GridSpec.from_toml(a["grid_spec_toml"]) == SMALL
    assert a["method"] == "adaptive" and a["n_trajectories"] == SMALL.size
    for v in DATABASE_VARIABLES:
        assert ds[v].attrs["units"] and ds[v].attrs["long_name"], v
    assert ds.e0.encoding.get("zlib") is True


def test_newmark_attrs_record_the_time_step_rule(tmp_path):
    g = GridSpec(e1=(1e-8,), theta1=(45.0,), phi1=(0.0,), d=(5e-4,), ustar=(0.5,), z0=(1e-3,))
    p = build_database(g, tmp_path / "n.nc", scheduler="synchronous", progress=False, rule="log10")
    a = open_database(p).attrs
    assert a["method"] == "newmark" and a["timestep_rule_e_axis"] == "log10"
    assert a["timestep_rule_dt_dmax_emin"] == 1e-6 and a["timestep_rule_d_max"] == 1e-3


def test_serial_threads_and_cluster_give_identical_bits(small_db, tmp_path):
    from distributed import LocalCluster

    serial = open_database(small_db)
    threads = build_database(SMALL, tmp_path / "threads.nc", method="adaptive", scheduler="threads",
                             workers=2, progress=False)
    _assert_same_data(serial, open_database(threads))
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl:
        cluster = build_database(SMALL, tmp_path / "cluster.nc", method="adaptive",
                                 scheduler=cl.scheduler_address, progress=False)
    _assert_same_data(serial, open_database(cluster))


def test_refuses_to_mix_parts_of_another_setup(tmp_path):
    out = tmp_path / "db.nc"
    build_database(SMALL, out, method="adaptive", scheduler="synchronous", progress=False, keep_parts=True)
    assert (tmp_path / "db.nc.parts" / "manifest.json").exists()
    out.unlink()
    with pytest.raises(ValueError, match="made with a different setup.*integrator"):
        build_database(SMALL, out, method="adaptive", rtol=1e-8, scheduler="synchronous", progress=False)
    assert not out.exists()
    # the same setup resumes from the parts (nothing left to compute) and completes
    build_database(SMALL, out, method="adaptive", scheduler="synchronous", progress=False)
    assert out.exists() and not (tmp_path / "db.nc.parts").exists()


def test_existing_output_needs_overwrite(small_db, tmp_path):
    p = tmp_path / "x.nc"
    shutil.copy(small_db, p)
    with pytest.raises(FileExistsError, match="already exists"):
        build_database(SMALL, p, method="adaptive", scheduler="synchronous", progress=False)


def test_open_database_rejects_bad_files(small_db, tmp_path):
    trunc = tmp_path / "truncated.nc"
    data = small_db.read_bytes()
    trunc.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="not a readable NetCDF file"):
        open_database(trunc)
    foreign = tmp_path / "foreign.nc"
    xr.Dataset({"t": ("x", np.arange(3.0))}).to_netcdf(foreign)
    with pytest.raises(ValueError, match="not a trajdb trajectory database"):
        open_database(foreign)
    text = tmp_path / "text.nc"
    text.write_text("hello")
    with pytest.raises(ValueError, match="not a readable NetCDF file"):
        open_database(text)
    with pytest.raises(FileNotFoundError):
        open_database(tmp_path / "missing.nc")
    partial = tmp_path / "partial.nc"
    with open_database(small_db) as ds:
        bad = ds.load()
    bad.attrs["build_complete"] = 0
    bad.to_netcdf(partial)
    with pytest.raises(ValueError, match="incomplete build"):
        open_database(partial)


KILL_SCRIPT = textwrap.dedent("""
    import sys
    from trajdb.database import build_database
    from trajdb.grid import GridSpec
    g = GridSpec(e1=(1e-7, 1e-6), theta1=(30.0, 60.0), phi1=(0.0, 120.0), d=(3e-4, 5e-4, 7e-4),
                 ustar=(0.4, 0.6), z0=(1e-3,), name="kill")
    build_database(g, sys.argv[1], method="newmark", dt=2e-7, scheduler=sys.argv[2], workers=1,
                   progress=False)
""")


@pytest.mark.slow  # three build processes, one killed; quick: the resume tests of test_robust_build.py
def test_kill_and_resume_equals_clean_build(tmp_path):
    out = tmp_path / "k.nc"
    parts = tmp_path / "k.nc.parts"
    proc = subprocess.Popen([sys.executable, "-c", KILL_SCRIPT, str(out), "threads"])
    try:
        deadline = time.time() + 120
        while time.time() < deadline and len(list(parts.glob("part_*.npz"))) < 1:
            time.sleep(0.02)
            assert proc.poll() is None, "build ended before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
    n_parts = len(list(parts.glob("part_*.npz")))
    assert 1 <= n_parts < 6, n_parts
    assert not out.exists()  # no half-written target
    # the same command again: resumes and completes
    subprocess.run([sys.executable, "-c", KILL_SCRIPT, str(out), "threads"], check=True)
    clean = tmp_path / "clean.nc"
    subprocess.run([sys.executable, "-c", KILL_SCRIPT, str(clean), "synchronous"], check=True)
    _assert_same_data(open_database(out), open_database(clean))
    assert not parts.exists()


def test_cli_build_and_errors(tmp_path):
    grid = tmp_path / "g.toml"
    grid.write_text(SMALL.to_toml())
    out = tmp_path / "cli.nc"
    r = subprocess.run([sys.executable, "-m", "trajdb.cli", "build", "--grid", str(grid), "--out", str(out),
                        "--method", "adaptive", "--workers", "2"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "traj" in r.stderr  # the progress bar
    assert open_database(out).attrs["n_trajectories"] == SMALL.size
    q = subprocess.run([sys.executable, "-m", "trajdb.cli", "build", "--grid", str(grid), "--out",
                        str(tmp_path / "q.nc"), "--method", "adaptive", "--quiet"], capture_output=True, text=True)
    assert q.returncode == 0 and q.stderr == "" and q.stdout == ""
    bad = tmp_path / "bad.toml"
    doc = tomllib.loads(SMALL.to_toml())
    doc["grid"]["theta1"][0] = 95.0
    bad.write_text(to_toml(doc))
    r = subprocess.run([sys.executable, "-m", "trajdb.cli", "build", "--grid", str(bad), "--out",
                        str(tmp_path / "b.nc")], capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "grid.theta1 = 95.0" in r.stderr
    assert not (tmp_path / "b.nc").exists()
