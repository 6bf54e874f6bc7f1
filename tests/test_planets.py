"""Planet presets, the per-planet threshold study (ladder, cache), the measured-threshold file, table and figure."""

import dataclasses
import math

import numpy as np
import pytest
import xarray as xr

from trajdb.fluid_thresholds import fluid_threshold
from trajdb.physics import particle_mass
from trajdb.setup import load_saltation_config
from trajdb.studies import planets as study

EARTH_PRESET = "calibrated/creyssels242"
SPLASH_KEYS = ("B", "a", "alpha_ej_divisor", "ejecta_angle", "angle_law", "e_a", "e_b", "e_spread",
               "rebound_angle_0", "rebound_angle_slope")


def _grain_units(cfg):
    d = cfg.impact.diameters.d
    p = cfg.physics
    mgd = float(particle_mass(np.array([d]), p)[0]) * p.g * d
    return {"gamma_grain": cfg.impact.gamma * math.sqrt(p.g * d), "e1_grain": np.array(cfg.entrainment.e1) / mgd,
            "z0_over_d": cfg.flow.z0 / d}


def test_earth_preset_is_the_calibrated_one():
    a, b = load_saltation_config(EARTH_PRESET), load_saltation_config("planets/earth")
    for f in dataclasses.fields(a):
        if f.name not in ("name", "description", "toml", "source"):
            assert getattr(a, f.name) == getattr(b, f.name), f.name


@pytest.mark.parametrize("planet", ["mars", "titan", "venus"])
def test_planet_presets_carry_the_earth_splash_in_grain_units(planet):
    e, p = load_saltation_config(EARTH_PRESET), load_saltation_config(study.planet_preset(planet))
    for k in SPLASH_KEYS:
        assert getattr(p.impact, k) == getattr(e.impact, k), k
    ge, gp = _grain_units(e), _grain_units(p)
    assert gp["gamma_grain"] == pytest.approx(ge["gamma_grain"], rel=1e-3)
    np.testing.assert_allclose(gp["e1_grain"], ge["e1_grain"], rtol=1e-3)
    assert gp["z0_over_d"] == pytest.approx(1 / 30, rel=1e-3)
    assert p.entrainment.onset == "iversen_white_1982"
    assert p.sampling.z_max < p.box.lz and p.feedback.z_top < p.box.lz


@pytest.mark.parametrize("planet", study.PLANETS)
def test_every_constant_has_a_source(planet):
    from trajdb.reports.planets import preset_constants

    c = preset_constants(planet)
    keys = {k for k, _, _ in c["rows"]}
    assert {"physics.rho_air", "physics.rho_sand", "physics.g", "physics.nu_air", "impact.diameters.d"} <= keys
    assert all(len(src) > 10 for _, _, src in c["rows"]), c["rows"]
    assert "Pa" in c["conditions"] and "K" in c["conditions"]
    text = open(f"pipelines/planets/{planet}.toml").read()
    assert "NOTHING is refitted" in text


def _summary(n1, n2, capped=False):
    return {"n_airborne": 0.5 * (n1 + n2), "n_first": n1, "n_second": n2, "tolerance": 0.15, "box_fits_flight": 1,
            "stop_reason": "particle_cap" if capped else "completed"}


def _fake_runs(u_true, n_at):
    """A run_once stand-in: a steady layer of N = n_at (u^2/u_true^2 - 1) above u_true, a decaying one below."""
    calls = []

    def run_once(config, overrides, seed):
        u = overrides["flow.ustar"]
        calls.append(u)
        if u > u_true:
            n = n_at * (u * u / u_true ** 2 - 1)
            return _summary(n, n)
        return _summary(30.0, 10.0)
    return run_once, calls


def test_verdict_counts_growth_and_the_cap_as_sustained():
    v = study.sustains_saltation
    assert v(_summary(100, 100), 20) == (True, False, True)
    assert v(_summary(100, 400), 20) == (True, False, False)      # growing: sustained, not steady
    assert v(_summary(100, 80), 20) == (False, False, False)      # decaying by more than the tolerance
    assert v(_summary(21, 19), 20) == (False, False, False)       # below n_min
    assert v(_summary(float("nan"), float("nan"), capped=True), 20) == (True, True, False)


@pytest.mark.parametrize("planet, factor", [("mars", 0.15), ("venus", 2.3)])
def test_ladder_brackets_the_threshold_and_bisects(monkeypatch, planet, factor):
    cfg = load_saltation_config(study.planet_preset(planet))
    u_ft = float(fluid_threshold("iversen_white_1982", 2e-4, cfg.physics))
    fake, calls = _fake_runs(factor * u_ft, 1e6)   # N >= n_min from 1.00001 u_true on
    monkeypatch.setattr(study, "run_once", fake)
    r = study.impact_ladder(study.planet_preset(planet), 2e-4, bisect=True, tol=0.01)
    assert r["ustar_ft"] == pytest.approx(u_ft)
    assert r["ustar_it_lo"] <= factor * u_ft < r["ustar_it_hi"]
    assert r["ustar_it_hi"] / r["ustar_it_lo"] <= math.sqrt(1 / 0.6) + 1e-9
    assert 0 <= r["ustar_it_bisect"] - factor * u_ft <= 0.01 * u_ft + 1e-5 * factor * u_ft
    assert r["ustar_it_fit"] == pytest.approx(factor * u_ft, rel=1e-9)   # the fake's N = c (u^2 - u0^2)
    assert r["n_runs"] == len(calls) == len(r["runs"])


def test_capped_runs_sustain_but_stay_out_of_the_fit(monkeypatch):
    u0 = 0.2 * 1.8144

    def fake(config, overrides, seed):
        u = overrides["flow.ustar"]
        if u > 0.9 * 1.8144:
            return _summary(float("nan"), float("nan"), capped=True)
        n = 1000 * (u * u / u0 ** 2 - 1)
        return _summary(n, n) if u > u0 else _summary(30, 5)
    monkeypatch.setattr(study, "run_once", fake)
    r = study.impact_ladder("planets/mars", 2e-4)
    assert r["ustar_it_lo"] <= u0 < r["ustar_it_hi"]
    assert r["ustar_it_fit"] == pytest.approx(u0, rel=1e-9)
    assert r["runs"][0][4:7] == (1, 1, 0)  # the first run: sustains, capped, not in the fit


def test_cache_is_reused_only_for_the_same_settings(monkeypatch, tmp_path):
    calls = []

    def table(planet, **kw):
        calls.append(kw)
        d = np.asarray(kw.get("diameters", study.DIAMETERS))
        cfg = load_saltation_config(study.planet_preset(planet), {**study.RUN_OVERRIDES, **study.SPLASH_ONLY})
        return xr.Dataset({"x": ("diameter", np.ones(d.size))}, coords={"diameter": d},
                          attrs={"protocol": study.PROTOCOL, "setup_toml": cfg.toml, "seed": 0, "n_min": 20.0, "tol": 0.02, "bisect_d": 2e-4,
                                 "run_overrides": study.json.dumps(study.RUN_OVERRIDES, sort_keys=True)})
    monkeypatch.setattr(study, "planet_table", table)
    a, reused_a = study.planet_thresholds("venus", tmp_path)
    b, reused_b = study.planet_thresholds("venus", tmp_path)
    c, reused_c = study.planet_thresholds("venus", tmp_path, seed=1)
    assert (reused_a, reused_b, reused_c) == (False, True, False) and len(calls) == 2
    assert "provenance" in (tmp_path / "thresholds_venus.nc").name or (tmp_path / "thresholds_venus.nc").exists()


def test_measured_thresholds_have_sources_and_the_law_at_their_conditions(tmp_path):
    rows = study.measured_planet_thresholds()
    assert {r["planet"] for r in rows} <= set(study.PLANETS) and rows
    for r in rows:
        assert r["source"] and r["how"] and r["ustar"] > 0 and r["ustar_law"] > 0
    bad = tmp_path / "bad.toml"
    bad.write_text('[[threshold]]\nplanet = "mars"\nkind = "fluid"\n')
    with pytest.raises(ValueError, match=r"threshold\[0\]: missing \['d',"):
        study.measured_planet_thresholds(bad)
    with pytest.raises(ValueError, match="planet = 'pluto'"):
        study.planet_preset("pluto")


def test_figure_and_markdown_draw_what_they_are_given():
    from trajdb.plots.planets import fig_planet_thresholds
    from trajdb.reports.planets import planets_markdown

    d = np.array([1e-4, 2e-4])
    nan = math.nan
    tab = xr.Dataset({"ustar_ft": ("diameter", [0.2, 0.25]), "ustar_ft_shao_lu": ("diameter", [0.21, 0.26]),
                      "ustar_ft_iversen_white": ("diameter", [0.2, 0.25]),
                      "ustar_it_lo": ("diameter", [0.1, 0.15]), "ustar_it_hi": ("diameter", [0.12, 0.18]),
                      "ustar_it_fit": ("diameter", [0.11, nan]), "ustar_it_bisect": ("diameter", [nan, 0.16]),
                      "n_runs": ("diameter", [4, 9]), "wall_time": ("diameter", [10.0, 30.0]),
                      "note": ("diameter", np.array(["", ""]))}, coords={"diameter": d},
                     attrs={"fluid_law": "shao_lu"})
    curves = xr.Dataset({"ustar_ft": ("d", [0.2, 0.25])}, coords={"d": d}, attrs={"law": "shao_lu"})
    fig = fig_planet_thresholds([{"planet": "earth", "curves": curves, "table": tab}],
                                [{"planet": "earth", "kind": "fluid", "d": 2.1e-4, "ustar": 0.22, "source": "x",
                                  "ustar_law": 0.26}])
    assert len(fig.axes[0].lines) >= 4
    md = planets_markdown({"earth": tab}, [], {"earth": True})
    assert "| earth | shao_lu | 0.2500 |" in md and "0.1500-0.1800 | 0.1600 |" in md


def test_grain_overrides_keep_the_splash_in_grain_units():
    from trajdb.scaling import GrainUnitsWarning

    cfg0 = load_saltation_config("planets/venus")
    over = study.grain_overrides("planets/venus", 5e-4)
    with pytest.warns(GrainUnitsWarning, match="box.lz"):  # the box stays absolute on purpose (its fit is recorded)
        cfg = load_saltation_config("planets/venus", over)
    g0, g1 = _grain_units(cfg0), _grain_units(cfg)
    assert cfg.impact.diameters.d == 5e-4
    assert g1["gamma_grain"] == pytest.approx(g0["gamma_grain"], rel=1e-12)
    assert g1["z0_over_d"] == pytest.approx(1 / 30, rel=1e-12)


@pytest.mark.slow  # Algorithm 1 runs (a few minutes on a busy machine)
def test_a_real_ladder_on_venus_brackets_its_threshold():
    r = study.impact_ladder("planets/venus", 2e-4, overrides=study.QUICK["overrides"])
    assert r["note"] == "" and r["ustar_it_lo"] < r["ustar_it_hi"]
    by_u = {u: ok for u, _, _, _, ok, _, _, _ in r["runs"]}
    assert by_u[r["ustar_it_hi"]] == 1 and by_u[r["ustar_it_lo"]] == 0
    assert all(ok == 0 for u, ok in by_u.items() if u < r["ustar_it_lo"])


def test_make_planets_quick_writes_tables_figure_and_reads_its_cache_back(monkeypatch, tmp_path):
    from trajdb.reports import planets as rep

    fake, calls = _fake_runs(0.5, 1e4)   # every planet: "threshold" at u* = 0.5 m/s
    monkeypatch.setattr(study, "run_once", fake)
    files = rep.make_planets(tmp_path, planets=["venus"], quick=True, progress=False, flux=False)
    names = {p.name for p in files}
    assert {"planets.md", "planets.csv", "fig_planet_thresholds.png", "thresholds_venus.nc"} <= names
    assert all(p.parent == tmp_path / "quick" for p in files)
    n = len(calls)
    md = (tmp_path / "quick" / "planets.md").read_text()
    assert "| venus | iversen_white_1982 |" in md and "Measured" not in md.split("## Venus")[1]
    rep.make_planets(tmp_path, planets=["venus"], quick=True, progress=False, flux=False)
    assert len(calls) == n   # read back from the cache: no run


@pytest.mark.filterwarnings("ignore::trajdb.scaling.GrainUnitsWarning")  # the tables' own grain moves
@pytest.mark.parametrize("planet", study.PLANETS)
def test_the_ladder_remakes_the_committed_table_from_its_own_runs(monkeypatch, planet):
    """The committed figures/planets/thresholds_<planet>.nc keeps every run of its ladders; handing the ladder those
    runs back (by their u*, to the bit) must ask for exactly them, in order, and give the table's every column to
    the bit: the protocol's steps (trajdb.studies.threshold_search) are the ones that made it."""
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "figures" / "planets" / f"thresholds_{planet}.nc"
    if not path.is_file():
        pytest.skip(f"{path} not there")
    with xr.open_dataset(path) as t:
        t = t.load()
    tol = float(load_saltation_config(study.planet_preset(planet)).sampling.steady_tolerance)
    kept = {}
    for j in range(t.sizes["run"]):
        r = {k: float(t[f"run_{k}"].values[j]) for k in ("ustar", "n_airborne", "n_first", "n_second", "capped",
                                                          "box_fits", "sustains", "steady")}
        kept.setdefault(float(t.run_diameter.values[j]), []).append(r)
    asked = []

    def run_once(config, overrides, seed):
        d, u = float(overrides["impact.diameters.d"]), overrides["flow.ustar"]
        r = kept[d][sum(1 for x in asked if x[0] == d)]
        asked.append((d, u))
        assert u == r["ustar"], (d, u, r["ustar"])  # the same u*, to the bit, in the same order
        return {"n_airborne": r["n_airborne"], "n_first": r["n_first"], "n_second": r["n_second"], "tolerance": tol,
                "box_fits_flight": int(r["box_fits"]), "stop_reason": "particle_cap" if r["capped"] else "completed"}

    monkeypatch.setattr(study, "run_once", run_once)
    a = t.attrs
    new = study.planet_table(planet, t.diameter.values, bisect_d=float(a["bisect_d"]), tol=float(a["tol"]),
                             n_min=float(a["n_min"]), seed=int(a["seed"]),
                             overrides=study.json.loads(a["run_overrides"]))
    assert len(asked) == t.sizes["run"]
    for k in new.data_vars:
        if k != "wall_time":
            np.testing.assert_array_equal(new[k].values, t[k].values, err_msg=k)
