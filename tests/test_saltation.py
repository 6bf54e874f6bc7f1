"""Tests of Algorithm 1 (trajdb.simulate.saltation) and its validation path."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from trajdb.setup import check_coverage, load_saltation_config
from trajdb.simulate.saltation import SaltationSimulation, run_saltation, saltation_height

from .conftest import RangesOnlyModel as _FakeLookup

ROOT = Path(__file__).resolve().parents[1]
TABLE51 = ROOT / "pipelines" / "table51.toml"

#: A short, small version of Table 5.1 (a few seconds of CPU at most).
SHORT = {"time.t_final": 0.3, "sampling.t_start": 0.1, "sampling.n_samples": 20, "initial.n0": 20,
         "initial.z_max": 0.05}


def short(**more):
    return load_saltation_config(TABLE51, {**SHORT, **more})


@pytest.fixture(scope="module")
def short_run():
    return run_saltation(short(), seed=3, progress=False)


def test_table51_loads_with_thesis_values():
    cfg = load_saltation_config(TABLE51)
    assert (cfg.box.lx, cfg.box.ly, cfg.box.lz) == (0.05, 0.05, 1.0)
    assert (cfg.time.t_final, cfg.time.dt, cfg.time.dt_input) == (3.0, 1e-3, 5e-3)
    assert cfg.initial.n0 == 100 and cfg.flow.ustar == 0.5 and cfg.flow.z0 == 1e-3
    assert cfg.physics.rho_air == 1.225 and cfg.physics.rho_sand == 2700.0
    assert (cfg.impact.dissipation.alpha_inf, cfg.impact.dissipation.alpha_sup) == (0.2, 0.7)
    assert cfg.impact.ejection.e_min == 5e-8 and cfg.impact.diameters.d == 5e-4
    assert cfg.entrainment.P == 1e6 and cfg.entrainment.phi0 == 1e-3 and cfg.entrainment.z_ground == 0.01


def test_same_seed_same_run(short_run):
    again = run_saltation(short(), seed=3, progress=False)
    for k in ("n_airborne", "kinetic_energy", "concentration", "mass_flux", "flight_e0"):
        np.testing.assert_array_equal(short_run[k].values, again[k].values)
    other = run_saltation(short(), seed=4, progress=False)
    assert not np.array_equal(short_run.n_airborne.values, other.n_airborne.values)


def test_bookkeeping_identities(short_run):
    r = short_run
    n = r.n_airborne.values
    assert n[0] == 20
    np.testing.assert_array_equal(np.diff(n), (r.n_in - r.n_out).values[1:])
    np.testing.assert_array_equal(r.n_in.values, (r.n_wind + r.n_ejected).values)
    np.testing.assert_array_equal(r.n_out.values, (r.n_impacts - r.n_rebounds + r.n_escaped_top).values)
    assert (r.n_rebounds <= r.n_impacts).all()
    assert int(r.n_wind.sum()) > 0 and int(r.n_impacts.sum()) > 0
    # fluid input only every dt_input = 5 dt: steps with input are 1 in 5
    steps_with_input = np.flatnonzero(r.n_wind.values[1:] > 0)
    assert np.all(steps_with_input % 5 == 0)
    assert (r.kinetic_energy >= 0).all() and (r.potential_energy >= 0).all()


def test_profiles_and_summary(short_run):
    r = short_run
    assert r.sizes["z"] == 20
    assert r.z.attrs["units"] == "m" and r.mass_flux.attrs["units"] == "kg m-2 s-1"
    dz = float(r.z[1] - r.z[0])
    np.testing.assert_allclose(r.attrs["Q"], float(r.mass_flux.sum()) * dz)
    q = r.mass_flux.values
    np.testing.assert_allclose(r.mass_flux.values, 2700.0 * r.concentration.values * np.nan_to_num(r.vx_mean.values))
    assert 0 < r.attrs["saltation_height"] < 0.2
    below = np.cumsum(q * dz)
    k = int(r.attrs["saltation_height"] // dz)
    assert below[k] >= 0.5 * r.attrs["Q"] - 1e-12
    assert r.attrs["steady_state"] in (0, 1)
    assert (r.wind_speed.diff("z") > 0).all()


def test_saltation_height_uniform_and_bottom_heavy():
    assert saltation_height(np.ones(10), 0.01) == pytest.approx(0.05)
    assert saltation_height([1.0, 0.0, 0.0], 0.1) == pytest.approx(0.05)
    assert math.isnan(saltation_height(np.zeros(4), 0.01))


def test_restart_from_checkpoint_ends_like_unbroken_run(tmp_path):
    cfg = short()
    unbroken = run_saltation(cfg, seed=11, progress=False)
    ck = tmp_path / "run.ckpt"
    assert run_saltation(cfg, seed=11, checkpoint=ck, progress=False, stop_after_steps=137) is None
    assert ck.exists()
    resumed = run_saltation(cfg, seed=11, checkpoint=ck, checkpoint_every=1e6, progress=False)
    for k in ("n_airborne", "kinetic_energy", "potential_energy", "n_in", "n_out", "concentration",
              "mass_flux", "speed_std", "flight_e0", "flight_t_flight"):
        np.testing.assert_array_equal(unbroken[k].values, resumed[k].values, err_msg=k)
    assert unbroken.attrs["Q"] == resumed.attrs["Q"]
    with pytest.raises(ValueError, match="seed"):
        run_saltation(cfg, seed=12, checkpoint=ck, progress=False)
    with pytest.raises(ValueError, match="different setup"):
        run_saltation(short(**{"flow.ustar": 0.6}), seed=11, checkpoint=ck, progress=False)


def test_restart_after_a_killed_subprocess(tmp_path):
    """A run killed from outside restarts from its last checkpoint and ends like an unbroken run."""
    import subprocess
    import sys
    import textwrap

    ck = tmp_path / "killed.ckpt"
    script = textwrap.dedent(f"""
        import os, signal
        from trajdb.setup import load_saltation_config
        from trajdb.simulate import saltation as s
        cfg = load_saltation_config({str(TABLE51)!r}, {SHORT!r})
        real = s.SaltationSimulation.save_checkpoint
        def save_and_die(self, path, seed):
            real(self, path, seed)
            if self.step_index >= 120:
                os.kill(os.getpid(), signal.SIGKILL)
        s.SaltationSimulation.save_checkpoint = save_and_die
        s.run_saltation(cfg, seed=5, checkpoint={str(ck)!r}, checkpoint_every=0.0, progress=False)
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=120)
    assert proc.returncode != 0 and ck.exists()
    resumed = run_saltation(short(), seed=5, checkpoint=ck, progress=False)
    unbroken = run_saltation(short(), seed=5, progress=False)
    np.testing.assert_array_equal(unbroken.n_airborne.values, resumed.n_airborne.values)
    np.testing.assert_array_equal(unbroken.mass_flux.values, resumed.mass_flux.values)


def test_output_file_has_provenance(tmp_path):
    out = tmp_path / "salt.nc"
    run_saltation(short(), seed=2, out=out, progress=False)
    with xr.open_dataset(out) as ds:
        for k in ("Q", "saltation_height", "steady_state", "seed", "setup_toml", "trajdb_version", "history"):
            assert k in ds.attrs, k
        assert ds.attrs["seed"] == 2
        assert "[box]" in ds.attrs["setup_toml"]
        assert ds.concentration.dims == ("z",) and ds.mass_flux.attrs["units"] == "kg m-2 s-1"
        assert ds.n_airborne.dims == ("time",)
        # the file alone rebuilds the setup
        import tomllib
        assert load_saltation_config(tomllib.loads(ds.attrs["setup_toml"])).toml == short().toml


def test_particle_cap_stops_with_a_message(caplog):
    ds = run_saltation(short(), seed=1, progress=False, max_particles=30)
    assert ds.attrs["stop_reason"] == "particle_cap" and ds.attrs["steady_state"] == 0
    assert ds.sizes["time"] < 301
    assert any("particle cap" in r.getMessage() for r in caplog.records)


def _one_grain(physics=None, **more):
    over = {**SHORT, "initial.n0": 0, "entrainment.P": 0.0, "run.ejecta_position": "impact_point", **more}
    if physics:
        over.update({f"physics.{k}": v for k, v in physics.items()})
    cfg = load_saltation_config(TABLE51, over)
    sim = SaltationSimulation(cfg, np.random.default_rng(0))
    return cfg, sim


def _launch(cfg, sim, e1, theta1, phi1, d):
    from trajdb.kinematics import ejection_velocity
    from trajdb.physics import particle_mass

    vx, vy, vz = ejection_velocity(e1, theta1, phi1, particle_mass(d, cfg.physics))
    eid = sim._new_ejections(e1, theta1, phi1, d, 0.0, 0.0, 0)
    sim._append(sim._rows(np.array([0.01]), np.array([0.01]), np.zeros(1), np.atleast_1d(vx),
                          np.atleast_1d(vy), np.atleast_1d(vz), np.array([d]), 1.0, eid, 0.0))
    while not sim.flights["e0"]:
        sim.step()
    return sim.flights_table()


def test_vacuum_parabola():
    cfg, sim = _one_grain(physics={"rho_air": 0.0})
    e1, th, d = 1e-7, 40.0, 5e-4
    fl = _launch(cfg, sim, e1, th, 0.0, d)
    m = 2700.0 * math.pi / 6 * d**3
    v = math.sqrt(2 * e1 / m)
    t_exact = 2 * v * math.cos(math.radians(th)) / 9.81
    assert fl["t_flight"][0] == pytest.approx(t_exact, rel=1e-12)
    assert fl["e0"][0] == pytest.approx(e1, rel=1e-12)
    assert fl["theta0"][0] == pytest.approx(th, abs=1e-9)


@pytest.mark.parametrize("e1,theta1,phi1", [(1e-7, 45.0, 0.0), (3e-8, 70.0, 20.0), (2e-6, 20.0, -10.0)])
def test_single_grain_matches_trajdb_integrate(e1, theta1, phi1):
    import trajdb

    cfg, sim = _one_grain(**{"time.t_final": 3.0})
    fl = _launch(cfg, sim, e1, theta1, phi1, 5e-4)
    ref = trajdb.integrate(e1, theta1, phi1, 5e-4, 0.5, 1e-3, method="newmark", dt=1e-3)
    assert fl["t_flight"][0] == pytest.approx(float(ref.t_impact), rel=1e-9)
    assert fl["e0"][0] == pytest.approx(float(ref.e0), rel=1e-9)
    assert fl["theta0"][0] == pytest.approx(float(ref.theta0), abs=1e-7)


@pytest.mark.parametrize("key,value,match", [
    ("box.lx", 0.0, "box.lx"), ("box.ly", -1.0, "box.ly"), ("box.lz", 0.0, "box.lz"),
    ("time.dt", 0.0, "time.dt"), ("time.dt", -1e-3, "time.dt"), ("time.dt_input", 5e-4, "time.dt_input"),
    ("impact.dissipation.model", "nonsense", "impact.dissipation.model"),
    ("impact.ejection.model", "magic", "impact.ejection.model"),
    ("impact.diameters.model", "lognormal", "impact.diameters.model"),
    ("validation.model", "oracle", "validation.model"),
    ("run.ejecta_position", "somewhere", "run.ejecta_position"),
    ("entrainment.onset", "always", "entrainment.onset"),
    ("box.lw", 1.0, "unknown key"), ("sampling.z_max", 2.0, "sampling.z_max"),
])
def test_bad_input_is_a_clear_error(key, value, match):
    with pytest.raises(ValueError, match=match):
        load_saltation_config(TABLE51, {key: value})


def test_unknown_section_and_wrong_algorithm():
    import tomllib

    doc = tomllib.loads(TABLE51.read_text())
    with pytest.raises(ValueError, match="unknown section"):
        load_saltation_config({**doc, "genealogy": {}})
    with pytest.raises(ValueError, match="saltation"):
        load_saltation_config({**doc, "setup": {"algorithm": "des"}})


def test_bed_outside_lookup_range_is_an_error():
    ok = load_saltation_config(TABLE51)
    check_coverage(ok, _FakeLookup())
    bad = load_saltation_config(TABLE51, {"impact.diameters.model": "truncated_normal",
                                          "impact.diameters.mean": 5e-4, "impact.diameters.std": 2e-4,
                                          "impact.diameters.low": 1e-4, "impact.diameters.high": 1e-3})
    with pytest.raises(ValueError, match=r"impact.diameters.low = 0.0001 m .*\[0.0002, 0.001\]"):
        check_coverage(bad, _FakeLookup())


def test_run_refuses_a_bed_the_lookup_does_not_cover(monkeypatch, sim_database):
    import trajdb.simulate.saltation as s

    def boom(*a, **k):  # pragma: no cover - must not be reached
        raise AssertionError("the simulation started")

    monkeypatch.setattr(s.SaltationSimulation, "__init__", boom)
    with pytest.raises(ValueError, match="impact.diameters.d"):
        run_saltation(TABLE51, overrides={"validation.model": "lookup", "impact.diameters.d": 2e-3,
                                          "validation.database": str(sim_database)},
                      progress=False)


def test_polydisperse_bed_profiles():
    cfg = short(**{"impact.diameters.model": "truncated_normal", "impact.diameters.mean": 5e-4,
                   "impact.diameters.std": 2e-4, "impact.diameters.low": 2e-4, "impact.diameters.high": 1e-3})
    ds = run_saltation(cfg, seed=0, progress=False)
    assert ds.sizes["d_bin"] == 9
    ok = ds.n_grains_sampled > 0
    assert ((ds.d_mean.where(ok) >= 2e-4) & (ds.d_mean.where(ok) <= 1e-3)).sum() == int(ok.sum())
    np.testing.assert_allclose(ds.concentration_by_d.sum("d_bin").values, ds.concentration.values, rtol=1e-12)


def test_validation_path_small():
    from trajdb.simulate.saltation.validation import compare_flights, flight_pairs
    from trajdb.trajectory import DirectTrajectories

    ds = run_saltation(short(**{"run.ejecta_position": "impact_point"}), seed=0, progress=False)
    pairs = flight_pairs(ds)
    model = DirectTrajectories(method="newmark", dt=1e-3, parallel=False)
    res = compare_flights(pairs, 0.5, 1e-3, model, DirectTrajectories(method="adaptive", parallel=False),
                          max_pairs=200)
    assert res.attrs["n_pairs_compared"] > 20
    # the model here is Algorithm 1's own scheme: identical answers
    assert res.attrs["sim_model_e0_rel_median_abs"] < 1e-9
    # Algorithm 1's own integration error at dt = 1e-3 s is small but not zero
    assert 0 < res.attrs["sim_ref_e0_rel_median_abs"] < 0.02
    assert res.attrs["sim_ref_t_flight_rel_median_abs"] < 0.01


@pytest.mark.slow
def test_table51_run_reaches_a_steady_state():
    ds = run_saltation(TABLE51, seed=0, progress=False)
    assert ds.attrs["steady_state"] == 1
    assert 0.01 < ds.attrs["Q"] < 1.0
    assert 0.005 < ds.attrs["saltation_height"] < 0.1
