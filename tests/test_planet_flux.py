"""Transport per planet (trajdb.studies.planet_flux, trajdb.reports.planet_flux): closed forms of the hop length
and zq, the threshold scan, the comparison's ratios and the report's files on stand-in runs; one real quick point
(slow)."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
import xarray as xr

from trajdb.paths import preset_path
from trajdb.physics import particle_mass
from trajdb.setup import load_saltation_config
from trajdb.studies import planet_flux as pf

PRESET = str(preset_path("calibrated/creyssels242.toml"))


def test_hop_length_closed_form():
    """N grains each hopping L at speed v in a box of area A: Q = N m v / A, impacts N v / L per second."""
    cfg = load_saltation_config(PRESET, {"time.t_final": 1.0, "sampling.t_start": 0.5})
    m = float(particle_mass(np.array([pf.preset_diameter(cfg)]), cfg.physics)[0])
    n, v, L, dt = 500, 1.3, 0.04, cfg.time.dt
    t = np.arange(0, 1001) * dt
    area = cfg.box.lx * cfg.box.ly
    ds = xr.Dataset({"n_impacts": ("time", np.full(t.size, n * v / L * dt))}, coords={"time": t})
    ds.attrs.update({"Q_total": n * m * v / area, "dt_s": dt})
    assert pf.hop_length(ds, cfg) == pytest.approx(L, rel=1e-9)
    ds["n_impacts"][:] = 0.0
    assert math.isnan(pf.hop_length(ds, cfg))


def test_layer_zq_exact_exponential_and_empty():
    z = (np.arange(150) + 0.5) * 2e-3
    zq, se = pf.layer_zq(z, 0.3 * np.exp(-z / 0.012))
    assert zq == pytest.approx(0.012, rel=1e-9) and se < 1e-9
    assert all(math.isnan(x) for x in pf.layer_zq(z, np.zeros_like(z)))


def _threshold_runner(u_true):
    calls = []

    def run(config, overrides, seed):
        calls.append(overrides["flow.ustar"])
        assert overrides["entrainment.P"] == 0.0  # splash only
        ok = overrides["flow.ustar"] >= u_true
        n = 100.0 if ok else 0.0
        return {"steady_state": int(ok), "n_airborne": n, "n_first": n, "n_second": n}

    run.calls = calls
    return run


def test_threshold_scan_brackets_the_threshold(tmp_path):
    cfg = load_saltation_config(PRESET)
    u_ft = pf.fluid_threshold_of(cfg, pf.preset_diameter(cfg))
    run = _threshold_runner(0.37 * u_ft)
    res = pf.impact_threshold_scan(PRESET, workers=1, per_round=2, ratio=1.08, runner=run, cache=tmp_path)
    assert res["ustar_it_lo"] < 0.37 * u_ft <= res["ustar_it"]
    assert res["ustar_it"] / res["ustar_it_lo"] <= 1.08 and not res["note"]
    n = len(run.calls)
    again = pf.impact_threshold_scan(PRESET, workers=1, per_round=2, ratio=1.08, runner=run, cache=tmp_path)
    assert len(run.calls) == n and again["ustar_it"] == res["ustar_it"]  # every point read from the cache
    low = pf.impact_threshold_scan(PRESET, runner=_threshold_runner(0.05 * u_ft), cache=None)
    capped = pf.impact_threshold_scan(PRESET, runner=lambda c, o, s: {"steady_state": 0, "n_airborne": 0.0,
                                                                     "stop_reason": "particle_cap"}, cache=None)
    assert "already sustains" in capped["note"]  # a run that grew past the particle cap sustains saltation
    growing = {"steady_state": 0, "n_airborne": 50.0, "n_first": 30.0, "n_second": 70.0, "stop_reason": "completed"}
    assert pf.sustains_or_grows(growing, 20.0, 0.15) and not pf.sustains_or_grows({**growing, "n_second": 19.0}, 20.0, 0.15)
    leaking = {**growing, "n_first": 805.0, "n_second": 782.0, "n_airborne": 793.0}  # steady, verdict withheld
    assert pf.sustains_or_grows(leaking, 20.0, 0.15) and not pf.sustains_or_grows({**leaking, "n_second": 600.0}, 20.0, 0.15)
    assert "already sustains" in low["note"]
    none = pf.impact_threshold_scan(PRESET, runner=_threshold_runner(10 * u_ft), cache=None)
    assert math.isnan(none["ustar_it"]) and "nothing up to" in none["note"]


@functools.lru_cache
def _u_ft(d):
    return pf.fluid_threshold_of(load_saltation_config(PRESET, pf.grain_overrides(PRESET, d)), d)


def _alg1_stub(config, overrides, seed):
    """Saltation sustained from half the fluid threshold of the run's d up, Q ~ u*^3."""
    u = overrides["flow.ustar"]
    d = float(overrides.get("impact.diameters.d", 2.42e-4))
    on = u >= 0.5 * _u_ft(d)
    n = 1000 * u * (1 - 0.01 * seed) * on
    return {"Q": 0.1 * u ** 3 * (1 + 0.01 * seed), "n_airborne": n, "n_first": n, "n_second": n,
            "ustar_surface": 0.2, "steady_state": int(on), "wall_time": 2.0, "zq": 0.01 * u, "zq_se": 1e-4,
            "zq_run": 0.01 * u, "hop_length": 0.05 * u, "lid_share": 0.0, "Q_profile": 0.1, "saltation_height": 0.01,
            "stop_reason": "completed", "n_wind": 0.0, "seed": seed, "ustar": u, "d": d}


def test_compare_paths_ratios_and_standard_errors(tmp_path):
    def des(config, overrides, seeds):
        u = overrides["flow.ustar"]
        assert overrides["turbulence.model"] == "none"
        return {"Q": 0.1 * u ** 3 * 1.2, "Q_se": 0.001, "N": 1000 * u * 0.99, "N_se": 5.0, "ustar_surface": 0.2,
                "steady": 1, "wall": 30.0, "wall_family": 20.0, "converged": 1, "iterations": 4, "seeds": seeds}

    rows = pf.compare_paths(PRESET, [0.4, 0.6], seeds=3, runner=_alg1_stub, des_runner=des, cache=tmp_path)
    r = rows[1]
    q = [0.1 * 0.6 ** 3 * (1 + 0.01 * s) for s in range(3)]
    assert r["Q_alg1"] == pytest.approx(np.mean(q)) and r["Q_alg1_se"] == pytest.approx(np.std(q, ddof=1) / 3 ** .5)
    assert r["Q_ratio"] == pytest.approx(1.2 / 1.01, rel=1e-9)
    rel = math.hypot(0.001 / r["Q_des"], r["Q_alg1_se"] / r["Q_alg1"])
    assert r["Q_ratio_se"] == pytest.approx(r["Q_ratio"] * rel)
    assert (r["Q_met"], r["N_met"]) == (0, 1) and r["wall_alg1"] == 6.0 and r["wall_des"] == 30.0


def test_run_planet_flux_writes_files_and_physical_order(tmp_path, monkeypatch):
    """The report on stand-in runs: the files, a table row per run, Q rising with u* and the threshold used."""
    monkeypatch.setattr(pf, "alg1_point", _alg1_stub)
    monkeypatch.setattr(pf, "des_point", lambda config, overrides, **k: {
        "Q": 0.1 * overrides["flow.ustar"] ** 3, "Q_se": 1e-4, "N": 1000 * overrides["flow.ustar"], "N_se": 1.0,
        "ustar_surface": 0.2, "steady": 1, "wall": 1.0, "wall_family": 0.5, "converged": 1, "iterations": 3})
    from trajdb.reports.planet_flux import run_planets_flux

    (res,) = run_planets_flux([PRESET], tmp_path, quick=True, workers=1, cache=tmp_path / "cache", ustar_it=0.2)
    names = sorted(p.name for p in res["files"])
    assert names == ["flux_creyssels242.csv", "flux_creyssels242.md", "flux_creyssels242.png", "flux_summary.md"]
    assert len(res["sweep"]) == len(pf.QUICK_USTAR_FACTORS) * len(pf.DIAMETER_FACTORS)
    for fd in pf.DIAMETER_FACTORS:
        q = [r["Q"] for r in res["sweep"] if r["d_factor"] == fd]
        assert np.all(np.diff(q) > 0)
    big = [r for r in res["sweep"] if r["d_factor"] == 2.0]
    u_half = 0.5 * _u_ft(4.84e-4)  # where the stand-in starts to sustain saltation at 2 d
    assert u_half <= big[0]["ustar_it_d"] <= 1.15 * u_half  # scanned at 2 d, to the quick scan's ratio
    assert res["at_1p5"]["ustar"] == pytest.approx(0.3)
    text = (tmp_path / "flux_creyssels242.md").read_text()
    assert "turbulence OFF" in text and "trajdb_git_commit" in text
    assert "creyssels242" in (tmp_path / "flux_summary.md").read_text()


def test_grain_overrides_restate_si_values_in_grain_units():
    """A preset's SI lifted-grain energies and gamma move with d as m g d and gamma sqrt(g d); at its own d nothing
    changes."""
    from trajdb.paths import resolve_preset

    path = resolve_preset("planets/mars")
    base = load_saltation_config(path)
    d0 = pf.preset_diameter(base)
    same = load_saltation_config(path, pf.grain_overrides(path, d0))
    assert same.entrainment.e1 == pytest.approx(base.entrainment.e1, rel=1e-12)
    assert same.flow.z0 == pytest.approx(base.flow.z0, rel=1e-3)
    big = load_saltation_config(path, pf.grain_overrides(path, 2 * d0))
    assert np.allclose(np.array(big.entrainment.e1) / np.array(base.entrainment.e1), 16.0)  # m g d ~ d^4
    assert big.flow.z0 == pytest.approx(2 * d0 / 30) and pf.preset_diameter(big) == pytest.approx(2 * d0)


@pytest.mark.slow
def test_real_quick_point_des_against_algorithm1(tmp_path):
    """One real point (Earth quartz, quick): Algorithm 1 and the DES with feedback, turbulence off, 2 seeds each;
    Q and N within 10 % + 3 standard errors, and the hop length between the flight-time bounds of Little's law."""
    over = {**pf.quick_overrides(PRESET), "box.lx": 0.03, "box.ly": 0.03}
    (r,) = pf.compare_paths(PRESET, [0.41], overrides=over, seeds=2, cache=tmp_path / "c",
                            family_cache=tmp_path / "f")
    assert abs(r["Q_ratio"] - 1) <= pf.RATIO_TARGET + 3 * r["Q_ratio_se"]
    assert abs(r["N_ratio"] - 1) <= pf.RATIO_TARGET + 3 * r["N_ratio_se"]
    a = pf.run_points(PRESET, [({**over, **pf.TURBULENCE_OFF, "flow.ustar": 0.41}, 0)], cache=tmp_path / "c")[0]
    assert 0.005 < a["hop_length"] < 0.5 and a["zq"] > 0


def test_family_states_keep_four_intervals_at_low_ustar():
    """Venus and Titan u* (~0.05-0.2 m/s): the families' u*_s states are made finer; Earth's from 0.4 m/s keep 0.1."""
    from trajdb.studies.family_shape import MIN_STATE_INTERVALS, state_step_for
    from trajdb.studies.lookup_feedback import STATE_STEP, family_states

    assert state_step_for(0.4) == STATE_STEP and state_step_for(0.7) == STATE_STEP
    assert state_step_for(0.08) == pytest.approx(0.08 / MIN_STATE_INTERVALS)
    states = family_states(0.08, state_step_for(0.08))
    assert states.size == MIN_STATE_INTERVALS + 1 and states[-1] == 0.08


def test_no_impact_threshold_falls_back_to_the_fluid_threshold(tmp_path, monkeypatch):
    """Splash alone sustaining nothing up to 3 u*_ft (Venus): the sweep runs in units of the fluid threshold."""
    def stub(config, overrides, seed):
        r = _alg1_stub(config, overrides, seed)
        return r if overrides.get("entrainment.P") != 0.0 else {**r, "steady_state": 0, "n_airborne": 0.0,
                                                                "n_first": 0.0, "n_second": 0.0}

    monkeypatch.setattr(pf, "alg1_point", stub)
    import trajdb.reports.planet_flux as rep
    from trajdb.reports.planet_flux import run_planet_flux

    monkeypatch.setattr(rep, "fig_planet_flux", lambda *a, **k: None)  # the figure is the other test's
    monkeypatch.setattr(rep, "save_figure", lambda fig, path, **k: path)

    res = run_planet_flux(PRESET, tmp_path, quick=True, workers=1, cache=None, compare=False)
    t = res["threshold"]
    assert t["ref"] == "fluid" and math.isnan(t["ustar_it"]) and t["ustar_ref"] == t["ustar_ft"]
    assert res["at_1p5"]["ustar"] == pytest.approx(1.5 * t["ustar_ft"])
    assert "splash alone does not sustain saltation" in (tmp_path / "flux_creyssels242.md").read_text()


def test_next_shape_damped_always_when_asked():
    from trajdb.studies.family_shape import next_shape

    s, new = np.array([1.0, 0.5, 0.2]), np.array([1.0, 0.7, 0.4])
    got, change = next_shape(s, new, None, damping=0.5)
    assert np.allclose(got, [1.0, 0.6, 0.3]) and np.allclose(change, new - s)
    assert np.array_equal(next_shape(s, new, None)[0], new)  # the default: a first change is taken whole


def test_planet_names_resolve_to_the_planet_presets():
    from trajdb.reports.planet_flux import _planet_preset

    assert _planet_preset("mars") == _planet_preset("planets/mars") and _planet_preset("mars").stem == "mars"
    with pytest.raises(FileNotFoundError):
        _planet_preset("pluto")


def test_a_point_is_the_one_run_summary_under_the_cached_names(monkeypatch):
    """alg1_point keeps of trajdb.studies.flux.run_once what a kept point holds (CACHE_VERSION 2: the same names and
    meanings, so the kept points stay valid): zq of the layer fit as zq, the run's own zq as zq_run, the call's wall
    time, no profiles."""
    run = {k: float(i) for i, k in enumerate(set(pf.POINT_KEYS.values()))}
    run.update({"stop_reason": "completed", "box_fits_flight": 1, "z": np.arange(3.0), "mass_flux": np.ones(3)})
    monkeypatch.setattr(pf, "run_once", lambda config, overrides, seed: dict(run))
    p = pf.alg1_point(PRESET, {}, 0)
    assert list(p) == ["Q", "Q_profile", "zq", "ustar_surface", "saltation_height", "steady_state", "stop_reason",
                       "n_airborne", "n_wind", "zq_run", "zq_se", "hop_length", "lid_share", "box_fits_flight",
                       "n_first", "n_second", "tolerance", "wall_time", "seed", "ustar", "d"]
    assert (p["zq"], p["zq_run"], p["zq_se"]) == (run["zq_layer"], run["zq"], run["zq_layer_se"])
    assert p["wall_time"] == run["call_wall_time"] and p["box_fits_flight"] == 1.0
    assert isinstance(p["box_fits_flight"], float)
