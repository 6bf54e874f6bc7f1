"""Wind feedback in Algorithm 1 (Kok & Renno 2009): momentum bookkeeping, limits, steady states, restarts."""

from pathlib import Path

import numpy as np
import pytest

from trajdb.physics import DEFAULT_PHYSICS, particle_mass
from trajdb.simulate.saltation import run_saltation

ROOT = Path(__file__).resolve().parents[1]
TABLE51 = ROOT / "pipelines" / "table51.toml"
Q242 = ROOT / "pipelines" / "feedback" / "quartz242.toml"
#: quartz242 at u* = 0.4, shortened: statistics over the second second
SHORT = {"flow.ustar": 0.4, "time.t_final": 2.0, "sampling.t_start": 1.0, "sampling.n_samples": 40}


@pytest.fixture(scope="module")
def steady():
    return run_saltation(Q242, seed=1, progress=False, overrides=SHORT)


def _block_se(x, blocks=10):
    b = np.array([v.mean() for v in np.array_split(np.asarray(x, float), blocks)])
    return b.std(ddof=1) / np.sqrt(blocks)


def test_momentum_balance_in_steady_state(steady):
    """The momentum the grains deliver to the bed, tau_p(0), is what the drag gives them (steady state).

    tau_p(0) counts bed crossings (impact minus ejection momentum); the drag is sum m ax over the
    airborne grains, a separate computation.  Their difference must be within the noise (3 block
    standard errors of the drag record).
    """
    ds = steady
    assert ds.attrs["steady_state"] == 1 and ds.attrs["stop_reason"] == "completed"
    drag = ds.drag_stress.sel(time=slice(1.0, 2.0)).values
    tau0 = float(ds.tau_p.values[0])
    assert abs(tau0 - drag.mean()) <= 3 * _block_se(drag) + 0.02 * drag.mean(), (tau0, drag.mean())
    # the air carries the rest: tau_a(0) + tau_p(0) = rho u*^2, and u*_s follows from tau_a(0)
    rho, us = DEFAULT_PHYSICS.rho_air, 0.4
    assert float(ds.tau_a.values[0] + ds.tau_p.values[0]) == pytest.approx(rho * us ** 2, rel=1e-12)
    assert ds.attrs["ustar_surface"] == pytest.approx(np.sqrt(float(ds.tau_a.values[0]) / rho), rel=1e-12)
    # the grains slow the wind near the bed, not far above it
    assert 0 < ds.attrs["ustar_surface"] < us
    log_law = us / 0.4 * np.log((ds.level.values + 8.07e-6) / 8.07e-6)
    low = ds.level.values < 0.01
    assert (ds.wind_level.values[low][1:] < 0.8 * log_law[low][1:]).all()
    assert ds.wind_level.values[-1] == pytest.approx(log_law[-1], rel=0.5)


def test_outputs_of_a_feedback_run(steady):
    ds = steady
    assert ds.tau_p.attrs["units"] == "Pa" and ds.level.attrs["units"] == "m"
    assert ds.tau_p_history.dims == ("profile_time", "level") and ds.sizes["profile_time"] == 100
    assert ds.ustar_surface.attrs["units"] == "m s-1" and ds.ustar_surface.values[0] == pytest.approx(0.4)
    assert np.isfinite(ds.attrs["zq"]) and 0.001 < ds.attrs["zq"] < 0.2
    assert 0.1 < ds.attrs["grain_speed_near_bed"] < 3.0
    assert ds.attrs["wind_feedback"].startswith("Kok & Renno")
    assert 0.001 < ds.attrs["Q"] < 0.2


def test_one_grain_by_hand():
    """The kernels' crossing count for one hop against a hand calculation from the same Newmark path."""
    from trajdb import trajectory_path
    from trajdb.kinematics import ejection_velocity
    from trajdb.physics import drag_prefactor
    from trajdb.simulate.saltation import kernels as k
    from trajdb.simulate.saltation.feedback import level_array
    from trajdb.wind import LOG_LAW, log_levels

    d, ustar, z0, dt = 3e-4, 0.4, 1e-4, 1e-3
    e1, th1 = 2e-8, 40.0
    m = float(particle_mass(d))
    vx, vy, vz = (float(v) for v in ejection_velocity(e1, th1, 0.0, m))
    levels, dl = log_levels(z0, 0.2, 40)
    lev = level_array(z0, levels, dl)
    flux = np.zeros(40)
    S = np.zeros((1, k.NCOL))
    S[0, [k.X, k.Y, k.Z, k.VX, k.VY, k.VZ, k.D, k.FRAC, k.EID]] = [0.01, 0.01, 0.0, vx, vy, vz, d, 1.0, -1.0]
    S[0, k.KD] = drag_prefactor(d)
    p = (ustar, z0, LOG_LAW, DEFAULT_PHYSICS.nu_air, DEFAULT_PHYSICS.kappa, DEFAULT_PHYSICS.g)
    k.init_acceleration(S, 0, 1, *p)
    k.launch(S, 0, 1, lev, flux, DEFAULT_PHYSICS.rho_sand)
    imp = np.empty((1, k.NIMP))
    n = 1
    while n:
        n, nimp, _ = k.advance(S, n, dt, 0.0, *p, 1.0, 1.0, 1.0, imp, lev, flux, DEFAULT_PHYSICS.rho_sand)
    assert nimp == 1
    # by hand: the same path (trajectory_path runs the same Newmark step with the same dt)
    path = trajectory_path(e1, th1, 0.0, d, ustar, z0, method="newmark", dt=dt)
    z, u = path.z.values, path.vx.values
    expect = np.zeros(40)
    expect[0] -= m * vx  # leaves the bed: crosses level 0 upward
    for i in range(z.size - 1):
        vmean = u[-1] if i == z.size - 2 else 0.5 * (u[i] + u[i + 1])  # the last step ends at the impact
        for j, zl in enumerate(levels):
            if j == 0:
                continue
            if z[i] < zl <= z[i + 1]:
                expect[j] -= m * vmean
            elif z[i + 1] < zl <= z[i]:
                expect[j] += m * vmean
    expect[0] += m * u[-1]  # lands: crosses level 0 downward with the impact velocity
    np.testing.assert_allclose(flux, expect, rtol=1e-12, atol=1e-20)
    assert flux[0] == pytest.approx(m * (u[-1] - vx), rel=1e-12)  # momentum delivered to the bed


def test_dilute_limit_leaves_the_log_law():
    """With a handful of grains the grain-borne stress is negligible and the wind stays the log law."""
    ds = run_saltation(Q242, seed=2, progress=False,
                       overrides={**SHORT, "initial.n0": 3, "entrainment.P": 0.0, "impact.model": "kok_renno_2009",
                                  "impact.a": 0.0, "impact.B": 0.0})
    log_law = 0.4 / 0.4 * np.log((ds.level.values + 8.07e-6) / 8.07e-6)
    # three grains of 2e-8 kg carry about 1e-8 of the wind stress: the profile is the log law to 1e-6
    np.testing.assert_allclose(ds.wind_history.values[-1], log_law, rtol=1e-6, atol=1e-9)
    assert ds.attrs["ustar_surface"] == pytest.approx(0.4, rel=1e-6)


def test_feedback_reaches_a_steady_state_where_the_log_law_runs_away():
    over = {"flow.ustar": 0.7, "time.t_final": 2.0, "sampling.t_start": 1.0, "sampling.n_samples": 20,
            "entrainment.onset": "shao_lu", "run.max_particles": 8000}
    runaway = run_saltation(TABLE51, seed=0, progress=False, overrides=over)
    assert runaway.attrs["stop_reason"] == "particle_cap" and runaway.attrs["steady_state"] == 0
    fed = run_saltation(TABLE51, seed=0, progress=False, overrides={**over, "flow.feedback": "kok2009"})
    assert fed.attrs["stop_reason"] == "completed" and fed.attrs["steady_state"] == 1
    assert fed.n_airborne.values.max() < 3000


def test_restart_with_feedback_ends_like_an_unbroken_run(tmp_path):
    over = {**SHORT, "time.t_final": 0.6, "sampling.t_start": 0.3, "sampling.n_samples": 10}
    ck = tmp_path / "fb.ckpt"
    assert run_saltation(Q242, seed=4, progress=False, overrides=over, checkpoint=ck, stop_after_steps=250) is None
    resumed = run_saltation(Q242, seed=4, progress=False, overrides=over, checkpoint=ck)
    unbroken = run_saltation(Q242, seed=4, progress=False, overrides=over)
    for v in ("n_airborne", "ustar_surface", "tau_p", "tau_p_history", "mass_flux"):
        np.testing.assert_array_equal(resumed[v].values, unbroken[v].values, err_msg=v)
    assert resumed.attrs["particle_steps"] == unbroken.attrs["particle_steps"]


def test_levels_below_counts_the_table_and_the_fast_path_agrees():
    from trajdb.setup import load_saltation_config
    from trajdb.simulate.saltation.feedback import WindFeedback
    from trajdb.simulate.saltation.kernels import levels_below, levels_below_near

    fb = WindFeedback(load_saltation_config("pipelines/feedback/quartz242.toml"))
    rng = np.random.default_rng(5)
    z_old = np.concatenate([rng.uniform(0, 0.6, 3000), fb.z, np.nextafter(fb.z, -1.0), np.nextafter(fb.z, 2.0)])
    z_new = np.maximum(z_old + rng.normal(0, 2e-3, z_old.size), -1e-3)
    truth_old = np.searchsorted(fb.z, z_old, side="right")  # levels at or below z
    truth_new = np.where(z_new < 0, 0, np.searchsorted(fb.z, z_new, side="right"))
    got_old = np.array([levels_below(z, fb.lev) for z in z_old])
    np.testing.assert_array_equal(got_old, np.where(z_old < 0, 0, truth_old))
    got_new = np.array([levels_below_near(z, int(k), fb.lev) for z, k in zip(z_new, got_old)])
    np.testing.assert_array_equal(got_new, truth_new)


# -- the rules Algorithm 1 and the discrete-event simulation share (trajdb.simulate.feedback) -----------------

def test_grain_stress_averages_counts_and_sums_the_window():
    from trajdb.simulate.feedback import GrainStress, relax_weight

    st = GrainStress(2, area=0.5, relax_time=0.1)
    dt = 0.01
    w = relax_weight(dt, 0.1)
    assert w == pytest.approx(1.0 - np.exp(-0.1)) and relax_weight(dt, 0.0) == 1.0
    st.flux += [1.0, 2.0]
    st.end_interval(dt, in_window=False)
    np.testing.assert_allclose(st.tau_p, w * np.array([1.0, 2.0]) / (0.5 * dt), rtol=1e-15)
    assert np.all(st.flux == 0) and np.all(np.isnan(st.window_mean()))  # the count is cleared; no window yet
    first = st.tau_p.copy()
    st.flux += [3.0, 0.0]
    st.end_interval(dt, in_window=True)
    np.testing.assert_allclose(st.tau_p, first + w * (np.array([3.0, 0.0]) / (0.5 * dt) - first), rtol=1e-15)
    np.testing.assert_allclose(st.window_mean(), [3.0 / (0.5 * dt), 0.0])  # unbiased: the sums, not the average
    again = GrainStress(2, 0.5, 0.1)
    again.load(st.state())
    assert np.array_equal(again.tau_p, st.tau_p) and np.array_equal(again.window_mean(), st.window_mean())


def test_steady_by_halves_and_the_air_ustar():
    from trajdb.simulate.feedback import air_ustar, steady_by_halves, surface_ustar

    assert steady_by_halves([100, 100, 105, 104], 0.05)
    assert not steady_by_halves([100, 100, 130, 130], 0.05)
    assert not steady_by_halves([100, 100, 100], 0.5)  # too short to tell
    assert not steady_by_halves([0, 0, 0, 0], 0.5)  # an empty flow is not a steady saltation
    rho = DEFAULT_PHYSICS.rho_air
    assert surface_ustar(0.0, 0.4) == pytest.approx(0.4, rel=1e-15)
    assert surface_ustar(rho * 0.2, 0.4) == 0.0 == air_ustar(0.1, 0.2, rho)  # the grains carry it all (and more)
    assert air_ustar(rho * 0.25, rho * 0.09, rho) == pytest.approx(0.4, rel=1e-15)


def test_relax_time_is_declared_once_for_both_simulators():
    from trajdb.setup.feedback import StressAveraging
    from trajdb.setup.samplers import DESFeedbackConfig
    from trajdb.setup.saltation import FeedbackConfig
    from trajdb.studies.lookup_feedback import des_setup_from_saltation

    assert issubclass(FeedbackConfig, StressAveraging) and issubclass(DESFeedbackConfig, StressAveraging)
    for cls in (FeedbackConfig, DESFeedbackConfig):
        assert "relax_time" not in cls.__dict__.get("__annotations__", {})  # inherited, not declared again
    setup = des_setup_from_saltation(Q242, ustar=0.4, family_folder="unused", overrides={"feedback.relax_time": 0.03})
    assert setup.feedback.relax_time == 0.03  # the DES matching a preset averages as it does
    with pytest.raises(ValueError, match="relax_time"):
        FeedbackConfig.from_mapping({"relax_time": -1.0}, "feedback")
