"""Wind profiles (trajdb.wind): the log-law default changes nothing, tabulated profiles, the Kok & Renno balance."""

import math
from pathlib import Path

import numpy as np
import pytest

import trajdb
from trajdb.physics import DEFAULT_PHYSICS, wind_kernel, wind_speed
from trajdb.wind import LOG_LAW, LogLawWind, TabulatedWind, log_levels, profile_from_stress, surface_ustar

DATA = Path(__file__).parent / "data" / "log_law_reference.npz"
VARS = ("e0", "theta0", "phi0", "t_impact", "x_impact", "y_impact", "z_max")


@pytest.fixture(scope="module")
def reference():
    with np.load(DATA) as z:
        return {k: z[k] for k in z.files}


@pytest.mark.parametrize("method", ["newmark", "adaptive"])
def test_log_law_default_reproduces_the_results_from_before_the_wind_object(reference, method):
    """tests/data/log_law_reference.npz was written by the code before trajdb.wind existed (commit 2cecab3).

    On the machine that wrote it the results are identical to the bit; the tolerance (1e-12
    relative) only allows for another CPU's libm.
    """
    inp = {k[3:]: reference[k] for k in reference if k.startswith("in_")}
    now = trajdb.integrate(**inp, method=method)
    explicit = [trajdb.integrate(**{**inp, "z0": z, **{k: v[i:i + 1] for k, v in inp.items() if k != "z0"}},
                                 method=method, wind=LogLawWind(ustar=float(inp["ustar"][i]), z0=float(z)))
                for i, z in enumerate(inp["z0"][:5])]
    for k in VARS:
        np.testing.assert_allclose(now[k].values, reference[f"{method}_{k}"], rtol=1e-12, atol=0)
        for i, ds in enumerate(explicit):  # an explicit log law is the default path, to the bit
            assert ds[k].values[0] == now[k].values[i]
    assert now.attrs["wind_profile"].startswith("log law")


def test_log_law_default_in_algorithm_1(reference):
    from trajdb.simulate.saltation import run_saltation

    short = {"time.t_final": 0.3, "sampling.t_start": 0.1, "sampling.n_samples": 20, "initial.n0": 20,
             "initial.z_max": 0.05}
    ds = run_saltation(Path(__file__).parents[1] / "pipelines" / "table51.toml", seed=3, progress=False,
                       overrides=short)
    np.testing.assert_array_equal(ds.n_airborne.values, reference["salt_n_airborne"])
    for k in ("mass_flux", "concentration", "flight_e0", "flight_theta0"):
        np.testing.assert_allclose(ds[k].values, reference[f"salt_{k}"], rtol=1e-12, atol=0)


def test_tabulated_log_law_flies_like_the_log_law():
    z0, ustar = 1e-3, 0.5
    w = TabulatedWind.from_function(lambda z: wind_speed(z, ustar, z0), z0=z0, z_top=1.0, n=80)
    z = np.concatenate([[0.0, 1e-7], np.geomspace(1e-6, 3.0, 200)])
    np.testing.assert_allclose(w.speed(z), wind_speed(z, ustar, z0), rtol=1e-12, atol=1e-14)
    assert w.ustar_top == pytest.approx(ustar, rel=1e-12)
    kw = dict(e1=np.geomspace(1e-9, 1e-5, 9), theta1=40.0, phi1=10.0, d=3e-4, ustar=ustar, z0=z0)
    for method in ("newmark", "adaptive"):
        a = trajdb.integrate(**kw, method=method)
        b = trajdb.integrate(**kw, method=method, wind=w)
        np.testing.assert_allclose(b.e0.values, a.e0.values, rtol=1e-9)
        np.testing.assert_allclose(b.t_impact.values, a.t_impact.values, rtol=1e-9)
        assert b.attrs["wind_profile"].startswith("tabulated") and b.attrs["wind_u_m_s"].size == 80


def test_a_slower_wind_near_the_bed_gives_shorter_hops():
    z0, ustar = 1e-3, 0.5
    slow = TabulatedWind.from_function(lambda z: 0.5 * wind_speed(z, ustar, z0), z0=z0, z_top=0.5, n=64,
                                       ustar_top=ustar)
    kw = dict(e1=1e-7, theta1=40.0, phi1=0.0, d=3e-4, ustar=ustar, z0=z0, method="adaptive")
    assert float(trajdb.integrate(**kw, wind=slow).x_impact) < float(trajdb.integrate(**kw).x_impact)


def test_profile_from_zero_stress_is_the_log_law():
    z0, ustar = 2e-5, 0.4
    z, dl = log_levels(z0, 0.5, 101)
    w = profile_from_stress(np.zeros(z.size), ustar, z0, dl)
    np.testing.assert_allclose(w.u, wind_speed(z, ustar, z0), rtol=1e-12, atol=1e-15)
    assert surface_ustar(0.0, ustar) == pytest.approx(ustar, rel=1e-15)


def test_profile_from_stress_by_hand():
    """Two intervals: the air stress rho u*^2 - tau_p sets du = dl sqrt(tau_a / rho) / kappa."""
    rho, kappa, ustar, dl = DEFAULT_PHYSICS.rho_air, DEFAULT_PHYSICS.kappa, 0.5, 0.3
    tau = rho * ustar ** 2
    w = profile_from_stress([0.6 * tau, 0.2 * tau, 0.0], ustar, 1e-3, dl)
    du1 = dl * math.sqrt(0.6 * tau / rho) / kappa  # mean stress 0.4 tau carried by grains
    du2 = dl * math.sqrt(0.9 * tau / rho) / kappa
    np.testing.assert_allclose(w.u, [0.0, du1, du1 + du2], rtol=1e-14)
    assert surface_ustar(0.6 * tau, ustar) == pytest.approx(math.sqrt(0.4) * ustar, rel=1e-14)
    neg = profile_from_stress([1.5 * tau, 1.5 * tau, 0.0], ustar, 1e-3, dl)  # grains carry more than all
    assert neg.u[1] < 0  # sign(tau_a): the wind blows backwards there
    assert surface_ustar(1.5 * tau, ustar) == 0.0


def test_kernel_array_layout_and_top():
    w = TabulatedWind(z0=1e-3, dl=0.5, u=[0.0, 1.0, 2.0], ustar_top=0.4)
    k = w.kernel_array()
    assert k[0] == 1.0 and k[4] == 3 and list(k[6:]) == [0.0, 1.0, 2.0]
    z_top = w.z_top
    above = 3.0 * z_top
    assert wind_kernel(above, 0.0, 1e-3, 0.4, k) == pytest.approx(2.0 + 1.0 * math.log((above + 1e-3) /
                                                                                        (z_top + 1e-3)))
    assert wind_kernel(0.0, 0.5, 1e-3, 0.4, k) == 0.0 and wind_kernel(1e-2, 0.5, 1e-3, 0.4, LOG_LAW) == \
        pytest.approx(0.5 / 0.4 * math.log(11.0), rel=1e-15)


@pytest.mark.parametrize("kw, match", [
    (dict(u=[0.0, 2.0, 1.0]), "non-decreasing"),
    (dict(u=[0.1, 1.0]), "at the bed"),
    (dict(u=[0.0, np.nan]), "wind.u"),
    (dict(u=[0.0]), "at least two"),
    (dict(u=[0.0, 1.0], dl=0.0), "wind.dl"),
])
def test_bad_profiles(kw, match):
    args = dict(z0=1e-3, dl=0.2, u=[0.0, 1.0], ustar_top=0.4)
    with pytest.raises(ValueError, match=match):
        TabulatedWind(**{**args, **kw})


def test_profile_and_z0_must_agree():
    w = TabulatedWind(z0=1e-3, dl=0.2, u=[0.0, 1.0], ustar_top=0.4)
    with pytest.raises(ValueError, match="differs from the tabulated wind profile's z0"):
        trajdb.integrate(1e-7, 45.0, 0.0, 5e-4, 0.5, 2e-3, wind=w)


def test_database_with_a_tabulated_wind(tmp_path):
    from trajdb.database import build_database, open_database
    from trajdb.grid import GridSpec
    from trajdb.wind import wind_from_attrs

    z0, ustar = 1e-3, 0.5
    slow = TabulatedWind.from_function(lambda z: 0.7 * wind_speed(z, ustar, z0), z0=z0, z_top=0.5, n=48,
                                       ustar_top=ustar)
    spec = GridSpec(e1=(1e-8, 1e-7), theta1=(30.0, 60.0), phi1=(0.0, 45.0), d=(3e-4, 6e-4), ustar=(ustar,),
                    z0=(z0,), name="wind")
    path = build_database(spec, tmp_path / "w.nc", method="adaptive", scheduler="synchronous", progress=False,
                          wind=slow)
    with open_database(path) as db:
        assert wind_from_attrs(db.attrs) == slow
        direct = trajdb.integrate(1e-7, 60.0, 45.0, 6e-4, ustar, z0, method="adaptive", wind=slow)
        assert float(db.e0.sel(e1=1e-7, theta1=60.0, phi1=45.0, d=6e-4).squeeze()) == float(direct.e0)
    with pytest.raises(ValueError, match="one ustar and one z0"):
        build_database(GridSpec(e1=(1e-8,), theta1=(30.0,), phi1=(0.0,), d=(3e-4,), ustar=(0.3, 0.5), z0=(z0,)),
                       tmp_path / "x.nc", scheduler="synchronous", progress=False, wind=slow)
