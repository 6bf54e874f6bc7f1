import math

import numpy as np
import pytest

from trajdb import physics as ph
from trajdb.physics import DEFAULT_PHYSICS, Physics


def test_defaults_are_the_issue_values():
    p = Physics()
    assert (p.rho_air, p.rho_sand, p.g, p.kappa, p.nu_air) == (1.225, 2700.0, 9.81, 0.40, 1.5e-5)


def test_physics_is_frozen_and_validated():
    with pytest.raises(AttributeError):
        DEFAULT_PHYSICS.g = 3.7
    with pytest.raises(ValueError, match="unknown physics parameter.*gravity"):
        Physics.from_mapping({"gravity": 3.7})
    with pytest.raises(ValueError, match=r"rho_sand = -1.0 is outside the allowed range"):
        Physics(rho_sand=-1.0)
    with pytest.raises(ValueError, match="nu_air"):
        Physics(nu_air=float("nan"))
    mars = DEFAULT_PHYSICS.replace(g=3.71, rho_air=0.02)
    assert mars.g == 3.71 and mars.rho_sand == 2700.0


def test_drag_coefficient_matches_eq_1_6_written_out():
    re = np.array([1e-3, 0.1, 1.0, 20.0, 1e3, 1e5])
    expected = 24 / re * (1 + 0.15 * re**0.687) + 0.42 / (1 + 42500 / re**1.16)
    np.testing.assert_allclose(ph.drag_coefficient(re), expected, rtol=1e-13)
    # Stokes limit and Newton plateau
    assert ph.drag_coefficient(1e-6) == pytest.approx(24e6, rel=1e-3)
    assert 0.3 < float(ph.drag_coefficient(1e5)) < 0.6
    with pytest.raises(ValueError, match="re"):
        ph.drag_coefficient(0.0)


def test_drag_term_finite_at_zero_relative_speed():
    d, nu = 5e-4, 1.5e-5
    assert ph.drag_cd_speed_kernel(0.0, d, nu) == pytest.approx(24 * nu / d)
    # continuous as the speed goes to zero
    assert ph.drag_cd_speed_kernel(1e-12, d, nu) == pytest.approx(24 * nu / d, rel=1e-6)


def test_drag_force_eq_1_4():
    uf = np.array([3.0, 0.0, 0.0])
    up = np.array([1.0, 0.5, -1.0])
    d = 4e-4
    rel = uf - up
    s = np.linalg.norm(rel)
    re = s * d / 1.5e-5
    cd = 24 / re * (1 + 0.15 * re**0.687) + 0.42 / (1 + 42500 / re**1.16)
    expected = math.pi * d**2 / 8 * 1.225 * cd * s * rel
    np.testing.assert_allclose(ph.drag_force(uf, up, d), expected, rtol=1e-12)
    assert ph.reynolds_number(s, d) == pytest.approx(re)


def test_log_wind_eq_1_13():
    z = np.array([-1.0, 0.0, 1e-3, 0.1, 1.0])
    u = ph.wind_speed(z, 0.5, 1e-3)
    assert u[0] == 0 and u[1] == 0
    np.testing.assert_allclose(u[2:], 0.5 / 0.4 * np.log((z[2:] + 1e-3) / 1e-3), rtol=1e-14)


def test_mass_thresholds_and_roughness():
    assert ph.particle_mass(1e-3) == pytest.approx(2700 * math.pi / 6 * 1e-9)
    d = 2e-4
    assert ph.threshold_bagnold(d) == pytest.approx(0.10 * math.sqrt((2700 - 1.225) / 1.225 * 9.81 * d))
    assert ph.threshold_bagnold(d, A=ph.BAGNOLD_A_RAFFAELE2016) == pytest.approx(
        0.127 * math.sqrt((2700 - 1.225) / 1.225 * 9.81 * d))
    assert ph.threshold_shao_lu(d) == pytest.approx(
        0.111 * math.sqrt((2700 - 1.225) / 1.225 * 9.81 * d + 2.9e-4 / (1.225 * d)))
    # Shao-Lu has the minimum that Bagnold lacks (Fig. 1.6), between dust and sand sizes
    ds = np.logspace(-6, -2.5, 400)
    dmin = ds[np.argmin(ph.threshold_shao_lu(ds, ph.SHAO_LU_A_RAFFAELE2016, ph.SHAO_LU_GAMMA_RAFFAELE2016))]
    assert 3e-5 < dmin < 2e-4
    assert np.all(np.diff(ph.threshold_bagnold(ds)) > 0)
    assert ph.roughness_length_rough(3e-3) == pytest.approx(1e-4)
    assert ph.roughness_length_smooth(0.5) == pytest.approx(1.5e-5 / 4.5)
    assert ph.roughness_reynolds_number(1e-3, 0.5) == pytest.approx(1e-3 * 0.5 / 1.5e-5)


def test_terminal_velocity_about_3_8_for_half_millimetre():
    w = float(ph.terminal_velocity(5e-4))
    assert 3.7 < w < 3.9
    # force balance of Eq. (2.1): drag = weight
    re = w * 5e-4 / 1.5e-5
    cd = 24 / re * (1 + 0.15 * re**0.687) + 0.42 / (1 + 42500 / re**1.16)
    assert 3 * 1.225 / (4 * 2700 * 5e-4) * cd * w * w == pytest.approx(9.81, rel=1e-10)
