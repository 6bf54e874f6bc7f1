"""Stochastic databases built for real (a small grid, M small): format, seeds, resume, lookup, validation, CLI."""

import dataclasses

import numpy as np
import pytest
import xarray as xr

from tests.cli_helpers import one_line_error, run
from trajdb.grid import GridSpec
from trajdb.integrators.newmark import TimeStepRule
from trajdb.physics import DEFAULT_PHYSICS
from trajdb.stochastic_db import (CHANNELS, STOCHASTIC_LAYOUT, StochasticSettings, build_stochastic_database,
                                  load_stochastic, node_seed, node_statistics, open_center,
                                  open_stochastic_database, to_scaled)
from trajdb.stochastic_lookup import StochasticLookup
from trajdb.trajectory import _integrate, _output_arrays

RULE = TimeStepRule(e_axis="log10", dt_dmin_emin=1e-4, dt_dmin_emax=1e-3, dt_dmax_emin=1e-5, dt_dmax_emax=1e-4)
SPEC = GridSpec(e1=(1e-8, 1.5e-8), theta1=(35.0, 40.0), phi1=(0.0, 5.0), d=(2.42e-4,), ustar=(0.35, 0.4),
                z0=(8.07e-6,), name="tiny")
CENTER = GridSpec(e1=(1e-8, 1.25e-8, 1.5e-8), theta1=(35.0, 37.5, 40.0), phi1=(0.0, 2.5, 5.0), d=(2.42e-4,),
                  ustar=(0.35, 0.375, 0.4), z0=(8.07e-6,), name="tiny_center")
SETTINGS = StochasticSettings(realisations=200, levels=33, seed=7, rule=RULE)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    path = tmp_path_factory.mktemp("stoch") / "tiny.nc"
    build_stochastic_database(SPEC, path, SETTINGS, center=CENTER, workers=2, progress=False, keep_parts=True)
    return path


def test_file_layout_and_provenance(built):
    ds = open_stochastic_database(built)
    assert ds.attrs["trajdb_layout"] == STOCHASTIC_LAYOUT
    assert ds["quantile"].shape == (2, 2, 2, 1, 2, 1, len(CHANNELS), 33)
    assert ds["rank"].shape == (2, 2, 2, 1, 2, 1, 200, len(CHANNELS))
    assert (ds["n_landed"] == 200).all() and (ds["status"] == 0).all()
    assert ds.attrs["stochastic_realisations"] == 200 and ds.attrs["turbulence_model"].startswith("langevin")
    assert StochasticSettings.from_toml(ds.attrs["stochastic_settings_toml"]) == SETTINGS
    assert GridSpec.from_toml(ds.attrs["grid_spec_toml"]) == SPEC
    for k in ("history", "trajdb_git_commit", "date_created", "timestep_rule_e_axis"):
        assert k in ds.attrs
    assert ds["quantile"].attrs["units"] == "1" and "long_name" in ds["rank"].attrs
    center = open_center(built)
    assert GridSpec.from_toml(center.attrs["grid_spec_toml"]) == CENTER
    assert not built.with_name("tiny.center.nc").exists()


def test_node_statistics_follow_from_the_seed_and_node_index_alone(built):
    """One node recomputed alone, in this process, from SeedSequence(seed, spawn_key=(flat index,)) gives the
    file's quantiles and ranks to the bit (the build ran on 2 threads, blocks in any order)."""
    ds = open_stochastic_database(built)
    a, b, c, j = 1, 0, 1, 1
    idx = int(np.ravel_multi_index((a, b, c, 0, j, 0), SPEC.shape))
    rng = np.random.Generator(np.random.PCG64(node_seed(7, idx)))
    e1 = np.full(200, SPEC.e1[a])
    raw, m, _, _ = _integrate(e1, SPEC.theta1[b], SPEC.phi1[c], SPEC.d[0], SPEC.ustar[j], SPEC.z0[0],
                              SETTINGS.integrator, DEFAULT_PHYSICS, False, None, SETTINGS.turbulence, rng)
    q, r = node_statistics(to_scaled(_output_arrays(raw, m), e1, SPEC.theta1[b], SPEC.d[0], DEFAULT_PHYSICS),
                           SETTINGS.level_values)
    np.testing.assert_array_equal(ds["quantile"].values[a, b, c, 0, j, 0], q)
    np.testing.assert_array_equal(ds["rank"].values[a, b, c, 0, j, 0], r)


def test_a_node_draws_the_mean_of_its_own_realisations(built):
    """The node's form (Q levels with the sample minimum and maximum as end levels, the jittered ranks) keeps
    the mean of its M realisations (re-flown from the node's seed): per channel the draws' mean is within 4
    Monte Carlo standard errors of the draws (sd / sqrt(n)) of the realisations' mean.  The gap between the
    realisations and the model itself (the sampling error of M flights, sd / sqrt(M), shared by every run on
    the database) is not part of this: that is what M sets."""
    a, b, c, j = 1, 0, 1, 1
    idx = int(np.ravel_multi_index((a, b, c, 0, j, 0), SPEC.shape))
    e1, th, d = SPEC.e1[a], SPEC.theta1[b], SPEC.d[0]
    rng = np.random.Generator(np.random.PCG64(node_seed(7, idx)))
    raw, m, _, _ = _integrate(np.full(200, e1), th, SPEC.phi1[c], d, SPEC.ustar[j], SPEC.z0[0],
                              SETTINGS.integrator, DEFAULT_PHYSICS, False, None, SETTINGS.turbulence, rng)
    own = to_scaled(_output_arrays(raw, m), e1, th, d, DEFAULT_PHYSICS)
    n = 20_000
    res = StochasticLookup(built).impact_arrays(np.full(n, e1), np.full(n, th), np.full(n, SPEC.phi1[c]),
                                                np.full(n, d), np.full(n, SPEC.ustar[j]), np.full(n, SPEC.z0[0]),
                                                rng=np.random.default_rng(3))
    drawn = to_scaled(res, e1, th, d, DEFAULT_PHYSICS)
    se = drawn.std(axis=1) / np.sqrt(n)
    assert (se > 0).all()
    np.testing.assert_array_less(np.abs(drawn.mean(axis=1) - own.mean(axis=1)), 4 * se)


def test_resume_uses_the_parts_and_a_changed_setup_is_refused(built, tmp_path):
    import shutil

    from trajdb.database_files import _read_sessions

    out = tmp_path / "tiny.nc"
    shutil.copytree(built.with_name("tiny.nc.parts"), tmp_path / "tiny.nc.parts")
    build_stochastic_database(SPEC, out, SETTINGS, center=CENTER, workers=1, progress=False, keep_parts=True)
    assert _read_sessions(tmp_path / "tiny.nc.parts")[-1]["blocks"] == 0  # nothing recomputed
    a, b = open_stochastic_database(out), open_stochastic_database(built)
    for k in ("quantile", "rank", "status"):
        np.testing.assert_array_equal(a[k].values, b[k].values)
    with pytest.raises(ValueError, match="setup"):
        build_stochastic_database(SPEC, out, dataclasses.replace(SETTINGS, seed=8), center=CENTER, workers=1,
                                  progress=False, overwrite=True)


def test_lookup_on_a_node_draws_the_node_distribution(built):
    """On a node the lookup's draws have the node's quantiles: every stored inner quantile of e0 within 4 MC
    standard errors of the draws' (sqrt(p (1 - p) / n) / f(x_p), f from the draws' own spacing)."""
    lk = StochasticLookup(built, rng=np.random.default_rng(0))
    n = 20_000
    res = lk.impact_arrays(np.full(n, 1e-8), np.full(n, 35.0), np.full(n, 5.0), np.full(n, 2.42e-4),
                           np.full(n, 0.4), np.full(n, 8.07e-6))
    ds = open_stochastic_database(built)
    stored = ds["quantile"].values[0, 0, 1, 0, 1, 0, 0]  # log(e0 / e1)
    got = np.log(res["e0"] / 1e-8)
    for p, want in zip(SETTINGS.level_values[4:-4], stored[4:-4]):
        dens = 0.02 / (np.quantile(got, p + 0.01) - np.quantile(got, p - 0.01))
        assert abs(np.quantile(got, p) - want) < 4 * np.sqrt(p * (1 - p) / n) / dens


def test_validation_at_reduced_size_and_its_negative_control(built):
    """12 ejections x 300 realisations, 84 KS tests: an exact lookup passes 99 % +- 1.1 % (MC); asserted:
    the 95 % target less 3 MC standard errors of a 95 % rate (sqrt(0.05 0.95 / 84) = 0.024), i.e. >= 0.878.
    The negative control (every quantile of log(e0/e1) shifted by +0.05, about half a standard deviation)
    must fail e0 at most ejections."""
    from trajdb.stochastic_validation import direct_samples, validate_stochastic

    lk = StochasticLookup(built)
    ref = direct_samples(lk, 12, 300, seed=1)
    v = validate_stochastic(lk, 12, 300, seed=1, reference=ref)
    assert v.attrs["ks_tests"] == 84
    assert v.attrs["ks_pass_rate"] >= 0.95 - 3 * np.sqrt(0.05 * 0.95 / 84), v.ks_p.values
    ds = open_stochastic_database(built)
    ds["quantile"][..., 0, :] += 0.05
    biased = StochasticLookup(ds, center=open_center(built))
    vb = validate_stochastic(biased, 12, 300, seed=1, reference=ref)
    assert (vb.ks_p.sel(output="e0").values < 0.01).mean() > 0.5


@pytest.mark.slow
def test_cli_build_and_validate_write_table_and_figure(tmp_path, capsys):
    toml = tmp_path / "tiny.toml"
    spec_toml = SPEC.to_toml()
    center_toml = CENTER.to_toml().replace("[grid]", "[center]")
    toml.write_text(spec_toml + "\n" + SETTINGS.to_toml() + "\n" + center_toml)
    assert load_stochastic(toml) == (SPEC, SETTINGS, CENTER)
    out = tmp_path / "tiny.nc"
    assert run(capsys, "build", "--grid", str(toml), "--out", str(out), "--quiet", "--workers", "2")[0] == 0
    rc, _ = run(capsys, "validate", "--database", str(out), "--n", "3", "--realisations", "50",
                "--out-dir", str(tmp_path / "v"))
    assert rc == 0
    for suffix in (".md", ".csv", ".png", ".nc"):
        assert (tmp_path / "v" / f"stochastic_validation{suffix}").is_file()
    assert "KS pass rate" in (tmp_path / "v" / "stochastic_validation.md").read_text()


def test_cli_refuses_bad_input_in_one_line_before_work(built, tmp_path, capsys):
    toml = tmp_path / "tiny.toml"
    toml.write_text(SPEC.to_toml() + "\n" + SETTINGS.to_toml())
    one_line_error(run(capsys, "validate", "--database", str(built), "--n", "3", "--realisations", "5",
                       "--out-dir", str(tmp_path / "w")), "--realisations 5", "[20, inf)")
    one_line_error(run(capsys, "build", "--grid", str(toml), "--out", str(tmp_path / "x.nc"), "--method",
                       "adaptive"), "stochastic grid")
    bad = tmp_path / "bad.toml"
    bad.write_text(SPEC.to_toml() + "\n[stochastic]\nrealisations = 5\n")
    one_line_error(run(capsys, "build", "--grid", str(bad), "--out", str(tmp_path / "y.nc")),
                   "stochastic.realisations = 5", "[20, 32767]")
    assert not (tmp_path / "w").exists() and not (tmp_path / "x.nc").exists()
