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
from trajdb.trajectory import DirectTrajectories

from .conftest import assert_trajectory_model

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
    assert_trajectory_model(lookup)
    assert_trajectory_model(DirectTrajectories())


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


@pytest.mark.slow  # four interpreter starts; quick: the in-process query tests of test_robust_cli.py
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
    from trajdb.reports.validation import write_report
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
    assert "p99 0.87 %" in MEASURED_ACCURACY["surrogate"]


# --------------------------------------------------------------------------
# The fast paths (issue 15): against a straightforward reference, and each other
# --------------------------------------------------------------------------

def _rgi_reference(lk, pts):
    """The lookup by scipy's RegularGridInterpolator on the same transformed axes and channels, scaled back
    with the same closed-form vacuum flight: what TrajectoryLookup computes, written plainly."""
    from scipy.interpolate import RegularGridInterpolator

    from trajdb.physics import particle_mass

    keep = [k for k, ax in enumerate(lk.axes) if len(lk.axes[ax]) > 1]
    names = list(lk.axes)
    axes = [np.log(lk.axes[names[k]]) if names[k] in ("e1", "d", "z0") else lk.axes[names[k]] for k in keep]
    values = lk._table.reshape(*(len(a) for a in lk.axes.values()), -1).squeeze(
        axis=tuple(k for k in range(6) if k not in keep))
    rgi = RegularGridInterpolator(axes, values, method="linear")
    phi = (np.asarray(pts["phi1"], float) + 180.0) % 360.0 - 180.0
    flip = phi < 0
    q = {"e1": np.log(pts["e1"]), "theta1": pts["theta1"], "phi1": np.abs(phi), "d": np.log(pts["d"]),
         "ustar": pts["ustar"], "z0": np.log(pts["z0"])}
    a = rgi(np.column_stack([np.broadcast_to(q[names[k]], np.shape(pts["e1"])) for k in keep]))
    a[flip, 2] *= -1
    a[flip, 6] *= -1
    e1, th = pts["e1"], np.radians(pts["theta1"])
    v = np.sqrt(2 * e1 / particle_mass(pts["d"], lk.physics))
    vz, vh = v * np.cos(th), v * np.sin(th)
    tvac = 2 * vz / lk.physics.g
    return {"e0": e1 * np.exp(a[:, 0]), "theta0": np.degrees(np.arctan2(np.hypot(a[:, 1], a[:, 2]), a[:, 3])),
            "phi0": np.degrees(np.arctan2(a[:, 2], a[:, 1])), "t_impact": a[:, 4] * tvac,
            "x_impact": a[:, 5] * vh * tvac, "y_impact": a[:, 6] * vh * tvac,
            "z_max": a[:, 7] * vz * vz / (2 * lk.physics.g)}


def _random_points(rng, n, fixed=False):
    pts = dict(e1=np.exp(rng.uniform(np.log(1e-8), np.log(1e-7), n)), theta1=rng.uniform(30, 60, n),
               phi1=rng.uniform(-40, 40, n), d=rng.uniform(4.5e-4, 5.5e-4, n), ustar=rng.uniform(0.45, 0.55, n),
               z0=np.full(n, 1e-3))
    if fixed:
        pts.update(d=np.full(n, 4.83e-4), ustar=np.full(n, 0.512))
    return pts


def _assert_close(got, ref, rtol=1e-12, fields=OUT):
    for v in fields:
        scale = {"phi0": 180.0, "theta0": 90.0, "y_impact": np.abs(ref["x_impact"]).max()}.get(v, 0.0)
        np.testing.assert_allclose(got[v], ref[v], rtol=rtol, atol=rtol * scale, err_msg=v)


def test_matches_regular_grid_interpolator(lookup, rng):
    """The general path (six axes, 32 corners here) and the fixed path against RGI, to 1e-12."""
    for fixed in (False, True):
        pts = _random_points(rng, 3000, fixed)
        got = lookup.impact_arrays(**pts)
        _assert_close(got, _rgi_reference(lookup, pts))
        assert (got["status"] == 0).all()


def test_fixed_equals_general_path(lookup, rng):
    pts = _random_points(rng, 2000, fixed=True)
    fx = lookup.fixed(4.83e-4, 0.512, 1e-3)
    a = fx.impact_arrays(pts["e1"], pts["theta1"], pts["phi1"])
    # one query at another d: the batch is not at one (d, u*, z0), so the general path answers it
    d = pts["d"].copy()
    d[-1] = 5e-4
    b = lookup.impact_arrays(pts["e1"], pts["theta1"], pts["phi1"], d, pts["ustar"], pts["z0"])
    _assert_close({k: v[:-1] for k, v in a.items()}, {k: v[:-1] for k, v in b.items()}, rtol=1e-12)
    # automatic specialisation (scalars, or arrays of equal values) gives the fixed path's results exactly
    lookup._fixed_cache.clear()
    small = lookup.impact_arrays(pts["e1"][:100], pts["theta1"][:100], pts["phi1"][:100], 4.83e-4, 0.512, 1e-3)
    assert not lookup._fixed_cache  # a batch smaller than the table (210 nodes): the general path
    _assert_close(small, {k: v[:100] for k, v in a.items()}, rtol=1e-12)
    lookup.fixed(4.83e-4, 0.512, 1e-3).impact_arrays(pts["e1"], pts["theta1"], pts["phi1"])
    again = lookup.impact_arrays(pts["e1"][:100], pts["theta1"][:100], pts["phi1"][:100], 4.83e-4, 0.512, 1e-3)
    for v in OUT:  # the choice is the batch's alone: a cached table, or earlier queries, change nothing
        np.testing.assert_array_equal(again[v], small[v], err_msg=v)
    lookup._fixed_cache.clear()
    c = lookup.impact_arrays(pts["e1"], pts["theta1"], pts["phi1"], pts["d"], pts["ustar"], pts["z0"])
    assert list(lookup._fixed_cache) == [(4.83e-4, 0.512, 1e-3)]  # one large batch (arrays of equal values)
    for v in OUT:
        np.testing.assert_array_equal(c[v], a[v], err_msg=v)
    # at grid nodes of d and u* the fixed path is the general path bit for bit
    pts = _random_points(rng, 500)
    fx = lookup.fixed(5e-4, 0.5, 1e-3)
    a = fx.impact_arrays(pts["e1"], pts["theta1"], pts["phi1"])
    d = np.full(500, 5e-4)
    d[-1] = 4.9e-4
    b = lookup.impact_arrays(pts["e1"], pts["theta1"], pts["phi1"], d, 0.5, 1e-3)
    for v in OUT:
        np.testing.assert_array_equal(a[v][:-1], b[v][:-1], err_msg=v)


def test_fixed_lookup_face(lookup, local_db, rng):
    fx = lookup.fixed(5e-4, 0.5, 1e-3)
    assert_trajectory_model(fx)
    assert fx.ranges()["d"] == (5e-4, 5e-4) and fx.ranges()["phi1"] == (-40.0, 40.0)
    assert fx.describe()["trajectory_model"] == "FixedLookup" and "d = 0.0005 m" in fx.describe()["lookup_fixed"]
    assert 0 < fx.nbytes < lookup.nbytes
    ds = fx.impact([5e-8, 6e-8], 45.0, -10.0)
    np.testing.assert_array_equal(ds.e0.values, lookup.impact([5e-8, 6e-8], 45.0, -10.0, 5e-4, 0.5, 1e-3).e0.values)
    with pytest.raises(ValueError, match="not this FixedLookup's d"):
        fx.impact_arrays([5e-8], [45.0], [0.0], d=4e-4)
    # mirror symmetry and the outside policies on the fixed path
    pts = _random_points(rng, 300)
    a = fx.impact_arrays(pts["e1"], pts["theta1"], pts["phi1"])
    b = fx.impact_arrays(pts["e1"], pts["theta1"], -pts["phi1"])
    np.testing.assert_array_equal(b["y_impact"], -a["y_impact"])
    np.testing.assert_array_equal(b["e0"], a["e0"])
    e1, th = np.array([5e-8, 5e-8, 5e-6]), np.array([45.0, 70.0, 45.0])
    with pytest.raises(ValueError, match="e1 = 5e-06 J is outside the database grid"):
        fx.impact_arrays(e1, th, 0.0)
    nan = TrajectoryLookup(local_db, outside="nan").fixed(5e-4, 0.5, 1e-3).impact_arrays(e1, th, 0.0)
    assert list(nan["status"]) == [0, STATUS_OUTSIDE, STATUS_OUTSIDE] and np.isnan(nan["e0"][1:]).all()
    hyb = TrajectoryLookup(local_db, outside="integrate").fixed(5e-4, 0.5, 1e-3).impact_arrays(e1, th, 0.0)
    direct = trajdb.integrate(e1[1:], th[1:], 0.0, 5e-4, 0.5, 1e-3, method="adaptive")
    np.testing.assert_array_equal(hyb["e0"][1:], direct.e0.values)
    assert (hyb["status"] == 0).all()
    # a fixed (d, u*, z0) outside the grid: every query is outside
    with pytest.raises(ValueError, match="d = 0.0007 m is outside the database grid"):
        lookup.fixed(7e-4, 0.5, 1e-3).impact_arrays([5e-8], [45.0], [0.0])


def test_fields_selection(lookup, rng):
    pts = _random_points(rng, 500)
    full = lookup.impact_arrays(**pts)
    some = lookup.impact_arrays(**pts, fields=("e0", "t_impact"))
    assert set(some) == {"e0", "t_impact", "status"}
    for v in ("e0", "t_impact", "status"):
        np.testing.assert_array_equal(some[v], full[v])
    fx = lookup.fixed(5e-4, 0.5, 1e-3)
    one = fx.impact_arrays(pts["e1"], pts["theta1"], pts["phi1"], fields="phi0")
    assert set(one) == {"phi0", "status"}
    np.testing.assert_array_equal(one["phi0"], fx.impact_arrays(pts["e1"], pts["theta1"], pts["phi1"])["phi0"])
    with pytest.raises(ValueError, match=r"fields \['hop'\] are not known"):
        lookup.impact_arrays(**pts, fields=("e0", "hop"))


def test_sorted_batches_and_parallel_equal_the_plain_path(local_db, lookup, rng, monkeypatch):
    import trajdb.lookup_args as A
    import trajdb.surrogate as S

    pts = _random_points(rng, 5000)
    # phi1 beyond +-180 (wrapped), NaN inputs: sorted by the cell the kernel uses, or kept as they are
    pts["phi1"][:50] += 360.0
    pts["phi1"][50:60] = np.nan
    pts["e1"][60:70] = np.nan
    plain = lookup.impact_arrays(**pts)
    small = {k: v[:700] for k, v in pts.items()}
    plain_small = lookup.impact_arrays(**small)
    monkeypatch.setattr(S, "_SORT_MIN", 10)
    monkeypatch.setattr(S, "_SORT_TABLE_BYTES", 0)
    # in one piece, and in pieces of 1,000 and 999 queries (the last piece short): every piece size gives
    # the results of the plain path, bit for bit
    lookups = (lookup, TrajectoryLookup(local_db, parallel=True))
    for piece in (1 << 18, 1000, 999):
        monkeypatch.setattr(A, "SORT_PIECE", piece)
        S.release_scratch()
        for lk in lookups:
            got = lk.impact_arrays(**pts)
            got_small = lk.impact_arrays(**small)  # reuses the work arrays of the larger call
            for v in OUT + ("status",):
                np.testing.assert_array_equal(got[v], plain[v], err_msg=f"{v}, pieces of {piece}")
                np.testing.assert_array_equal(got_small[v], plain_small[v], err_msg=f"{v}, pieces of {piece}")
        assert A._scratch.n <= max(piece, 700) * 1.25  # the work arrays of one piece, not of the batch
    S.release_scratch()
    np.testing.assert_array_equal(lookup.impact_arrays(**small)["e0"], plain_small["e0"])
    A.reserve_scratch()  # what a lookup of a table larger than the caches does when opened: one whole piece
    assert A._scratch.n == 999 and A._scratch.rows.size >= 999 * 8
    S.release_scratch()


def test_cell_index_equals_binary_search(rng):
    from trajdb import lookup_kernels as K

    axes = [np.geomspace(1e-9, 1e-5, 37), np.array([10.0, 15, 20, 40, 60, 62.5, 65, 80]), np.array([0.0, 90.0]),
            np.array([1.0, 1.0 + 1e-7, 2.0, 1e3])]  # the last: finer than the bin index can resolve
    taxes = [K.log_array(axes[0])] + axes[1:]
    ip, fp, axis, bins = K.pack_grid(taxes, [1, 1, 1, 1], [0] * 4, [0] * 4, 2650.0, 9.81)
    for k, t in enumerate(taxes):
        x = np.concatenate([t, rng.uniform(t[0] - 1, t[-1] + 1, 2000), np.nextafter(t, np.inf),
                            np.nextafter(t, -np.inf)])
        for xv in x:
            i, w = K.locate(axis, bins, ip, fp, k, xv)
            if xv <= t[0]:
                assert (i, w) == (0, 0.0)
            elif xv >= t[-1]:
                assert (i, w) == (len(t) - 2, 1.0)
            else:
                j = int(np.searchsorted(t, xv, side="right")) - 1
                assert i == j and w == (xv - t[j]) / (t[j + 1] - t[j])


def test_vector_atan2_within_two_ulp_of_libm(rng):
    """The branch-free atan2 of the kernels against glibc's (through math); exp, log, sin and cos are libm's."""
    import math

    from numba import njit

    from trajdb import lookup_kernels as K

    @njit
    def apply(x, y):
        out = np.empty(x.shape[0])
        for i in range(x.shape[0]):
            out[i] = K.vatan2(y[i], x[i])
        return out

    x = np.concatenate([rng.uniform(-30, 10, 20000), rng.uniform(-700, 700, 2000), rng.standard_normal(5000),
                        [0.0, -0.0, 0.0, -0.0, 1.0, -1.0, 0.0, np.nan]])
    y = np.concatenate([rng.standard_normal(27000), [0.0, 0.0, -0.0, -0.0, 0.0, 0.0, 1.0, 1.0]])
    g = apply(x, y)
    r = np.array([math.atan2(b, a) for a, b in zip(x, y)])
    np.testing.assert_array_equal(np.isnan(g), np.isnan(r))
    ok = ~np.isnan(r)
    ulp = np.abs(g[ok] - r[ok]) / np.spacing(np.abs(r[ok]))
    assert ulp.max() <= 2.0, ulp.max()
    np.testing.assert_array_equal(np.signbit(g[ok][r[ok] == 0]), np.signbit(r[ok][r[ok] == 0]))


def test_nan_inputs_give_nan_outputs(local_db):
    """impact_arrays does not check its inputs: a NaN gives NaN outputs and status 1 (as a node that did not
    land), beyond the grid status 3 -- on the general and the fixed path alike."""
    lk = TrajectoryLookup(local_db, outside="nan")
    e1 = np.array([np.nan, 5e-8, 5e-8, 5e-8, 5e-6])
    th, ph = np.array([45.0, np.nan, 45.0, 45.0, 45.0]), np.array([0.0, 0.0, np.nan, 0.0, 0.0])
    r = lk.impact_arrays(e1, th, ph, 5e-4, np.array([0.5, 0.5, 0.5, np.nan, 0.5]), 1e-3)
    assert list(r["status"]) == [1, 1, 1, 1, STATUS_OUTSIDE] and np.isnan(r["e0"]).all()
    r = lk.fixed(5e-4, 0.5, 1e-3).impact_arrays(e1, th, ph)
    assert list(r["status"]) == [1, 1, 1, 0, STATUS_OUTSIDE] and np.isnan(r["e0"][[0, 1, 2, 4]]).all()


def test_all_equal_stops_at_the_first_difference_and_refuses_nan():
    from trajdb import lookup_kernels as K

    assert K.all_equal(np.full(10, 0.3)) and K.all_equal(np.empty(0))
    assert not K.all_equal(np.array([0.3, 0.3, 0.30000000000000004]))
    assert not K.all_equal(np.array([np.nan, np.nan])) and not K.all_equal(np.array([1.0, np.nan]))
