"""The trajectory engine against closed forms, scipy and its own symmetries."""

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import trajdb
from trajdb.integrators import adaptive as ad
from trajdb.physics import Physics, particle_mass, terminal_velocity
from trajdb.reference import reference_impact
from trajdb.trajectory import Integrator, integrate_state

from .conftest import table21_random

METHODS = ["newmark", "adaptive"]
VACUUM = Physics(rho_air=0.0)


@pytest.mark.parametrize("method", METHODS)
def test_vacuum_parabola(method, rng):
    n = 50
    e1 = 10 ** rng.uniform(-9, -5, n)
    th = rng.uniform(5, 85, n)
    ph = rng.uniform(-180, 180, n)
    d = rng.uniform(2e-4, 1e-3, n)
    ds = trajdb.integrate(e1, th, ph, d, 0.5, 1e-3, method=method, physics=VACUUM)
    v = np.sqrt(2 * e1 / particle_mass(d))
    vz, vh = v * np.cos(np.radians(th)), v * np.sin(np.radians(th))
    T = 2 * vz / 9.81
    hop = np.hypot(ds.x_impact, ds.y_impact).values
    np.testing.assert_allclose(ds.t_impact, T, rtol=1e-6)
    np.testing.assert_allclose(hop, vh * T, rtol=1e-6)
    np.testing.assert_allclose(ds.z_max, vz**2 / (2 * 9.81), rtol=1e-6)
    np.testing.assert_allclose(ds.e0, e1, rtol=1e-6)
    np.testing.assert_allclose(ds.theta0, th, atol=1e-6)
    assert (ds.status == 0).all()


@pytest.fixture(scope="module")
def random_ejections():
    rng = np.random.default_rng(7)
    pts = table21_random(rng, 120)
    ref = reference_impact(**pts, rtol=1e-11, atol=1e-14)
    assert np.isfinite(ref["e0"]).all()
    return pts, ref


@pytest.mark.parametrize("method", METHODS)
def test_agrees_with_solve_ivp_dop853(method, random_ejections):
    pts, ref = random_ejections
    assert (pts["phi1"] < 0).sum() > 20 and np.ptp(np.log10(pts["z0"])) > 1
    ds = trajdb.integrate(**pts, method=method)
    assert (ds.status == 0).all()
    hop = np.hypot(ds.x_impact, ds.y_impact).values
    for name, got in (("e0", ds.e0.values), ("t_impact", ds.t_impact.values), ("hop_length", hop)):
        rel = np.abs(got / ref[name] - 1)
        assert rel.max() < 1e-5, f"{method} {name}: max relative error {rel.max():.2e}"
    for name in ("theta0", "phi0"):
        err = np.abs(ds[name].values - ref[name])
        assert err.max() < 0.01, f"{method} {name}: max error {err.max():.2e} degree"


def test_newmark_is_second_order():
    pts = dict(e1=np.array([1e-7, 2e-8, 5e-6]), theta1=np.array([45.0, 30.0, 60.0]),
               phi1=np.array([0.0, 40.0, -100.0]), d=np.array([5e-4, 3e-4, 8e-4]),
               ustar=np.array([0.5, 0.3, 0.7]), z0=1e-3)
    ref = reference_impact(**pts, rtol=1e-12, atol=1e-15)
    errs = []
    for dt in (2e-4, 1e-4, 5e-5):
        ds = trajdb.integrate(**pts, method="newmark", dt=dt)
        hop = np.hypot(ds.x_impact, ds.y_impact).values
        errs.append(np.stack([np.abs(ds.e0.values / ref["e0"] - 1),
                              np.abs(ds.t_impact.values / ref["t_impact"] - 1),
                              np.abs(hop / ref["hop_length"] - 1)]))
    for coarse, fine in ((errs[0], errs[1]), (errs[1], errs[2])):
        ratio = coarse / fine  # second order: halving dt divides the error by ~4
        assert np.all((ratio > 3.5) & (ratio < 4.5)), ratio


@pytest.mark.parametrize("method", METHODS)
def test_mirror_symmetry(method, rng):
    pts = table21_random(rng, 40, phi_range=(0, 180))
    a = trajdb.integrate(**pts, method=method)
    pts["phi1"] = -pts["phi1"]
    b = trajdb.integrate(**pts, method=method)
    np.testing.assert_allclose(b.y_impact, -a.y_impact, rtol=1e-12, atol=1e-15)
    mirrored = np.where(np.abs(a.phi0) == 180, 180, -a.phi0)
    np.testing.assert_allclose(b.phi0, mirrored, atol=1e-10)
    for k in ("e0", "theta0", "t_impact", "x_impact", "z_max"):
        np.testing.assert_allclose(b[k], a[k], rtol=1e-12)


@pytest.mark.parametrize("method", METHODS)
def test_settling_reaches_terminal_velocity(method):
    d = np.array([3e-4, 5e-4, 1e-3])
    state = np.zeros((3, 6))
    state[:, 2] = 100.0  # released at rest, 100 m above the bed, still air
    integ = Integrator(method=method, t_max=200.0, dt=1e-4 if method == "newmark" else None)
    out = integrate_state(state, d, np.zeros(3), np.full(3, 1e-3), integrator=integ,
                          physics=trajdb.DEFAULT_PHYSICS)
    assert (out[:, 7] == 0).all()
    speed = np.sqrt((out[:, 3:6] ** 2).sum(axis=1))
    w = terminal_velocity(d)
    np.testing.assert_allclose(speed, w, rtol=1e-3)
    assert 3.7 < w[1] < 3.9


@pytest.mark.parametrize("method", METHODS)
def test_not_landed_gets_status_flag(method):
    ds = trajdb.integrate([1e-7, 1e-7], 45, 0, 5e-4, 0.5, 1e-3, method=method, t_max=0.01)
    assert (ds.status == 1).all()
    assert np.isnan(ds.e0).all() and np.isnan(ds.t_impact).all()
    assert (ds.z_max > 0).all()
    assert "not_landed" in ds.status.attrs["flag_meanings"]


def test_broadcasting_dims_and_attrs():
    ds = trajdb.integrate(np.array([1e-8, 1e-7])[:, None], np.array([30.0, 45.0, 60.0]), 0.0, 5e-4,
                          0.5, 1e-3, method="adaptive")
    assert ds.e0.shape == (2, 3) and ds.e0.dims == ("dim_0", "dim_1")
    one = trajdb.integrate([1e-8, 1e-7], 45, 0, 5e-4, 0.5, 1e-3, method="adaptive")
    assert one.e0.dims == ("trajectory",)
    np.testing.assert_array_equal(one.e0.values, ds.e0.values[:, 1])
    for k in ("e0", "theta0", "phi0", "t_impact", "x_impact", "y_impact", "z_max", "status"):
        assert ds[k].attrs["units"] and ds[k].attrs["long_name"]
    assert ds.attrs["method"] == "adaptive" and ds.attrs["adaptive_rtol"] == ad.DEFAULT_RTOL


def test_serial_and_parallel_kernels_agree_to_the_bit(rng):
    pts = table21_random(rng, 64)
    for method in METHODS:
        a = trajdb.integrate(**pts, method=method, parallel=True)
        b = trajdb.integrate(**pts, method=method, parallel=False)
        for k in a.data_vars:
            np.testing.assert_array_equal(a[k].values, b[k].values)


def test_dormand_prince_tableau_matches_scipy():
    from scipy.integrate._ivp.rk import RK45

    np.testing.assert_allclose(ad._A[:6, :5], RK45.A, rtol=1e-15, atol=1e-16)
    np.testing.assert_allclose(ad._B[:6], RK45.B, rtol=1e-15)
    np.testing.assert_allclose(ad._C[:6], RK45.C, rtol=1e-15)
    np.testing.assert_allclose(np.abs(ad._E), np.abs(RK45.E), rtol=1e-14)
    np.testing.assert_allclose(ad._P, RK45.P, rtol=1e-13)


def test_time_step_rule_corners_and_axes():
    r = trajdb.THESIS_RULE
    assert r(2e-4, 1e-9) == pytest.approx(1e-5) and r(2e-4, 1e-5) == pytest.approx(1e-4)
    assert r(1e-3, 1e-9) == pytest.approx(1e-6) and r(1e-3, 1e-5) == pytest.approx(1e-5)
    assert r(5e-3, 1.0) == pytest.approx(1e-5)  # clamped outside the rectangle
    mid_lin = float(r(6e-4, 0.5 * (1e-9 + 1e-5)))
    mid_log = float(trajdb.TimeStepRule(e_axis="log10")(6e-4, 1e-7))
    assert mid_lin == pytest.approx(0.25 * (1e-5 + 1e-4 + 1e-6 + 1e-5))
    assert mid_log == pytest.approx(mid_lin)
    assert float(r(6e-4, 1e-7)) < 0.2 * mid_log  # linear axis: small steps over most decades
    with pytest.raises(ValueError, match="e_axis"):
        trajdb.TimeStepRule(e_axis="cubic")


@pytest.mark.parametrize("name,kw,fragment", [
    ("e1", dict(e1=0.0), "e1 = 0.0 is outside the allowed range (0, inf) J"),
    ("e1", dict(e1=np.nan), "e1 = nan"),
    ("d", dict(d=-1e-4), "d = -0.0001 is outside"),
    ("ustar", dict(ustar=-0.1), "ustar = -0.1 is outside the allowed range [0, 10] m s-1"),
    ("z0", dict(z0=0.0), "z0 = 0.0"),
    ("theta1", dict(theta1=90.0), "theta1 = 90.0 is outside the allowed range (0, 90) degree"),
    ("theta1", dict(theta1=[30, 0.0]), "theta1 = 0.0"),
    ("phi1", dict(phi1=np.inf), "phi1 = inf"),
])
def test_bad_input_names_argument_value_and_range(name, kw, fragment):
    args = dict(e1=1e-7, theta1=45.0, phi1=0.0, d=5e-4, ustar=0.5, z0=1e-3)
    args.update(kw)
    with pytest.raises(ValueError) as exc:
        trajdb.integrate(**args)
    assert fragment in str(exc.value)


def test_bad_method_parameters():
    with pytest.raises(ValueError, match="method = 'rk4' is not known"):
        trajdb.integrate(1e-7, 45, 0, 5e-4, 0.5, 1e-3, method="rk4")
    with pytest.raises(ValueError, match="dt = -1"):
        trajdb.integrate(1e-7, 45, 0, 5e-4, 0.5, 1e-3, dt=-1.0)
    with pytest.raises(ValueError, match="rtol"):
        trajdb.integrate(1e-7, 45, 0, 5e-4, 0.5, 1e-3, method="adaptive", rtol=2.0)


@pytest.mark.parametrize("method", METHODS)
def test_full_path(method):
    p = trajdb.trajectory_path(1e-7, 45, 30, 5e-4, 0.5, 1e-3, method=method)
    imp = trajdb.integrate(1e-7, 45, 30, 5e-4, 0.5, 1e-3, method=method)
    assert p.z.values[0] == 0 and p.z.values[-1] == 0 and (p.z.values[1:-1] > 0).all()
    assert np.all(np.diff(p.time.values) > 0)
    assert p.time.values[-1] == pytest.approx(float(imp.t_impact), rel=1e-12)
    assert p.x.values[-1] == pytest.approx(float(imp.x_impact), rel=1e-12)
    assert p.z.max() <= float(imp.z_max) * (1 + 1e-12)
    assert p.z.attrs["units"] == "m"


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(e1=st.floats(1e-9, 1e-5), th=st.floats(1.0, 89.0), phi=st.floats(-180, 180),
       d=st.floats(2e-4, 1e-3), us=st.floats(0.0, 0.7), z0=st.floats(1e-4, 1e-2))
def test_property_physical_outputs(e1, th, phi, d, us, z0):
    ds = trajdb.integrate(e1, th, phi, d, us, z0, method="adaptive")
    assert int(ds.status) == 0
    assert float(ds.t_impact) > 0 and float(ds.z_max) > 0
    assert 0 <= float(ds.theta0) <= 90 and -180 < float(ds.phi0) <= 180
    assert float(ds.e0) > 0
    if us == 0:  # still air: drag only removes energy
        assert float(ds.e0) < e1
    # the wind only pushes downwind: a grain ejected downwind keeps y = 0
    if phi == 0:
        assert float(ds.y_impact) == 0 and float(ds.phi0) == 0


@pytest.mark.slow  # a second interpreter (~8 s)
def test_compiled_kernels_are_cached_for_a_second_process():
    code = ("import trajdb; from trajdb.integrators import adaptive, newmark;"
            "trajdb.integrate(1e-7, 45, 0, 5e-4, 0.5, 1e-3, method='adaptive');"
            "trajdb.integrate(1e-7, 45, 0, 5e-4, 0.5, 1e-3);"
            "k = (adaptive.adaptive_batch, newmark.newmark_batch);"
            "print(sum(sum(f.stats.cache_hits.values()) for f in k),"
            " sum(sum(f.stats.cache_misses.values()) for f in k))")
    for _ in range(2):  # the first run may compile and store; the second must load
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    hits, misses = map(int, out.stdout.split())
    assert hits == 2 and misses == 0, out.stdout


def test_serial_and_parallel_kernels_are_cached_apart_and_agree(random_ejections):
    """numba keys its cache by a function's name and signature, not its flags: each serial twin has a name of its
    own (else it would load the parallel kernel's code, or the parallel one the serial code) and the same results."""
    from trajdb.integrators import newmark as nm
    from trajdb.trajectory import DirectTrajectories

    for par, ser in ((nm.newmark_batch, nm.newmark_batch_serial), (ad.adaptive_batch, ad.adaptive_batch_serial)):
        assert ser.py_func.__qualname__ == par.py_func.__qualname__ + "_serial"
        assert ser.py_func.__code__ is par.py_func.__code__ and not ser.targetoptions.get("parallel")
        assert par.targetoptions.get("parallel")
    pts = {k: np.asarray(v)[:40] for k, v in random_ejections[0].items()}
    for method in ("newmark", "adaptive"):
        a = DirectTrajectories(method=method, parallel=True).impact(**pts)
        b = DirectTrajectories(method=method, parallel=False).impact(**pts)
        for k in ("e0", "t_impact", "x_impact"):
            np.testing.assert_array_equal(a[k].values, b[k].values)
