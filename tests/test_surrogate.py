"""The trajectory lookup: exactness at nodes, symmetry, policies, errors, accuracy."""

import subprocess
import sys

import numpy as np
import pytest
import xarray as xr

import trajdb
from trajdb.database import build_database, open_database
from trajdb.grid import GridSpec
from trajdb.surrogate import STATUS_OUTSIDE, TrajectoryLookup
from trajdb.trajectory import DirectTrajectories, TrajectoryModel

OUT = ("e0", "theta0", "phi0", "t_impact", "x_impact", "y_impact", "z_max")

# a small, fairly dense block around the standard setup (d = 0.5 mm, u* = 0.5 m/s)
LOCAL = GridSpec(e1=tuple(np.geomspace(1e-8, 1e-7, 6)), theta1=(30.0, 35.0, 40.0, 45.0, 50.0, 55.0, 60.0),
                 phi1=(0.0, 10.0, 20.0, 30.0, 40.0), d=(4.5e-4, 4.75e-4, 5.0e-4, 5.25e-4, 5.5e-4),
                 ustar=(0.45, 0.475, 0.5, 0.525, 0.55),
                 z0=(1e-3,), name="local")


@pytest.fixture(scope="module")
def local_db(tmp_path_factory):
    path = tmp_path_factory.mktemp("lk") / "local.nc"
    build_database(LOCAL, path, method="adaptive", scheduler="synchronous", progress=False)
    return path


@pytest.fixture(scope="module")
def lookup(local_db):
    return TrajectoryLookup(local_db)


def test_is_a_trajectory_model(lookup):
    assert isinstance(lookup, TrajectoryModel)
    assert isinstance(DirectTrajectories(), TrajectoryModel)


def test_exact_at_grid_nodes(lookup, local_db, rng):
    db = open_database(local_db).load()
    idx = [rng.integers(0, n, 60) for n in db.e0.shape]
    pts = {ax: db[ax].values[i] for ax, i in zip(db.e0.dims, idx)}
    got = lookup.impact(**pts)
    for v in OUT:
        np.testing.assert_allclose(got[v].values, db[v].values[tuple(idx)], rtol=1e-12, atol=1e-15,
                                   err_msg=v)
    assert (got.status == 0).all()


def test_mirror_symmetry(lookup, rng):
    n = 200
    pts = dict(e1=np.exp(rng.uniform(np.log(1e-8), np.log(1e-7), n)), theta1=rng.uniform(30, 60, n),
               phi1=rng.uniform(0, 40, n), d=rng.uniform(4.5e-4, 5.5e-4, n), ustar=rng.uniform(0.45, 0.55, n),
               z0=1e-3)
    a = lookup.impact(**pts)
    b = lookup.impact(**{**pts, "phi1": -pts["phi1"]})
    np.testing.assert_allclose(b.y_impact, -a.y_impact, rtol=1e-13, atol=1e-16)
    np.testing.assert_allclose(b.phi0, -a.phi0, rtol=1e-13, atol=1e-12)
    for v in ("e0", "theta0", "t_impact", "x_impact", "z_max"):
        np.testing.assert_allclose(b[v], a[v], rtol=1e-13)


def test_agrees_with_integrate_on_random_points(lookup, rng):
    """Tolerance for this grid density (5 deg in theta1, 10 deg in phi1, 1.58x in e1, 5% in d and u*):
    max e0 error 1%, median 0.2%."""
    n = 400
    pts = dict(e1=np.exp(rng.uniform(np.log(1e-8), np.log(1e-7), n)), theta1=rng.uniform(30, 60, n),
               phi1=rng.uniform(-40, 40, n), d=rng.uniform(4.5e-4, 5.5e-4, n), ustar=rng.uniform(0.45, 0.55, n),
               z0=1e-3)
    got = lookup.impact(**pts)
    ref = trajdb.integrate(**pts, method="adaptive")
    e0 = np.abs(got.e0 / ref.e0 - 1)
    assert float(e0.max()) < 0.01 and float(np.median(e0)) < 0.002
    assert float(np.abs(got.t_impact / ref.t_impact - 1).max()) < 0.01
    assert float(np.abs(got.theta0 - ref.theta0).max()) < 0.2
    assert float(np.abs(got.phi0 - ref.phi0).max()) < 0.5


def test_single_value_axis_is_matched_exactly(lookup):
    assert int(lookup.impact(5e-8, 45, 0, 5e-4, 0.5, 1e-3).status) == 0
    with pytest.raises(ValueError, match=r"z0 = 0.0011 m is outside the database grid \(z0 = 0.001\)"):
        lookup.impact(5e-8, 45, 0, 5e-4, 0.5, 1.1e-3)


def test_outside_policies(local_db):
    pts = dict(e1=np.array([5e-8, 5e-8, 5e-6]), theta1=np.array([45.0, 70.0, 45.0]), phi1=0.0, d=5e-4,
               ustar=0.5, z0=1e-3)
    with pytest.raises(ValueError) as exc:
        TrajectoryLookup(local_db).impact(**pts)
    assert "e1 = 5e-06 J is outside the database grid (e1 range [1e-08, 1e-07])" in str(exc.value)
    with pytest.raises(ValueError, match=r"theta1 = 70.0 degree is outside the database grid "
                                         r"\(theta1 range \[30.0, 60.0\]\)"):
        TrajectoryLookup(local_db).impact(5e-8, 70.0, 0.0, 5e-4, 0.5, 1e-3)
    with pytest.raises(ValueError, match=r"phi1 = -50.0 degree is outside the database grid "
                                         r"\(phi1 range \[-40.0, 40.0\]\)"):
        TrajectoryLookup(local_db).impact(5e-8, 45.0, -50.0, 5e-4, 0.5, 1e-3)
    nan = TrajectoryLookup(local_db, outside="nan").impact(**pts)
    assert list(nan.status.values) == [0, STATUS_OUTSIDE, STATUS_OUTSIDE]
    assert np.isnan(nan.e0.values[1:]).all() and np.isfinite(nan.e0.values[0])
    hyb = TrajectoryLookup(local_db, outside="integrate").impact(**pts)
    direct = trajdb.integrate(**{k: (v[1:] if np.ndim(v) else v) for k, v in pts.items()}, method="adaptive")
    for v in OUT:
        np.testing.assert_array_equal(hyb[v].values[1:], direct[v].values, err_msg=v)
        assert hyb[v].values[0] == nan[v].values[0]
    assert (hyb.status == 0).all()


def test_clear_errors(local_db, tmp_path):
    ds = open_database(local_db).load()
    with pytest.raises(ValueError, match=r"missing variable\(s\) \['e0'\]"):
        TrajectoryLookup(ds.drop_vars("e0"))
    foreign = tmp_path / "foreign.nc"
    xr.Dataset({"t": ("x", np.arange(3.0))}).to_netcdf(foreign)
    with pytest.raises(ValueError, match="not a trajdb trajectory database"):
        TrajectoryLookup(foreign)
    lk = TrajectoryLookup(ds)
    with pytest.raises(ValueError, match="e1 = nan"):
        lk.impact(np.nan, 45, 0, 5e-4, 0.5, 1e-3)
    with pytest.raises(ValueError, match="outside"):
        TrajectoryLookup(ds, outside="clip")


def test_cli_query_single_and_batch(local_db, tmp_path):
    base = [sys.executable, "-m", "trajdb.cli", "query", "--database", str(local_db)]
    r = subprocess.run(base + ["--e1", "5e-8", "--theta1", "45", "--phi1", "-10", "--d", "5e-4", "--ustar",
                               "0.5", "--z0", "1e-3", "--json"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    import json

    out = json.loads(r.stdout)
    direct = TrajectoryLookup(local_db).impact(5e-8, 45, -10, 5e-4, 0.5, 1e-3)
    assert out["e0"] == pytest.approx(float(direct.e0), rel=1e-15) and out["phi0"] < 0
    pts = tmp_path / "p.csv"
    pts.write_text("e1,theta1,phi1,d,ustar,z0\n5e-8,45,0,5e-4,0.5,1e-3\n2e-8,35,20,4.6e-4,0.52,1e-3\n")
    for suffix in (".csv", ".nc"):
        res = tmp_path / f"r{suffix}"
        r = subprocess.run(base + ["--in", str(pts), "--out", str(res)], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        assert res.exists()
    table = np.genfromtxt(tmp_path / "r.csv", delimiter=",", names=True)
    assert table["e0"][0] == pytest.approx(float(direct.e0) * 0 + float(TrajectoryLookup(local_db).impact(
        5e-8, 45, 0, 5e-4, 0.5, 1e-3).e0), rel=1e-15)
    r = subprocess.run(base + ["--e1", "5e-8", "--theta1", "89", "--phi1", "0", "--d", "5e-4", "--ustar",
                               "0.5", "--z0", "1e-3"], capture_output=True, text=True)
    assert r.returncode == 2 and "theta1 = 89.0" in r.stderr and r.stderr.count("\n") == 1


def test_validate_reports(lookup, tmp_path):
    from trajdb.plots.validation import write_report
    from trajdb.validation import summarize_errors, validate_lookup

    ds = validate_lookup(lookup, 200, np.random.default_rng(3))
    rows = summarize_errors(ds)
    assert rows[0]["group"] == "all" and rows[0]["n"] == 200
    assert rows[0]["e0_max"] < 0.01
    files = write_report(ds, tmp_path)
    assert all(f.exists() and f.stat().st_size > 0 for f in files)
    assert "| all | 200 |" in files[0].read_text()


def test_describe_states_the_lookup_accuracy(lookup, tmp_path):
    from trajdb.surrogate import MEASURED_ACCURACY

    acc = lookup.describe()["lookup_accuracy"]
    assert acc.startswith("not measured for this grid: run `trajdb validate --database ")
    assert set(MEASURED_ACCURACY) == {"surrogate", "table21"}
    assert "p99 0.93 %" in MEASURED_ACCURACY["surrogate"]
