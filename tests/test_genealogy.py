"""Algorithm 2 (genealogy tree): setups, bookkeeping, reproducibility, parallel seeds, bad input."""

import math
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from trajdb.impact import mean_n_ejected
from trajdb import setup as C
from trajdb.simulate.genealogy import run_genealogy, simulate_genealogy

from .conftest import StandInModel

ROOT = Path(__file__).resolve().parents[1]
TABLE52 = ROOT / "pipelines" / "table52.toml"


class VacuumModel(StandInModel):
    """A cheap stand-in trajectory model: no gain, a fixed impact angle, the vacuum flight time."""

    def __init__(self, gain=1.0, theta0=60.0):
        self.gain = gain
        self.theta0 = theta0
        self.calls = 0

    def impact_arrays(self, e1, theta1, phi1, d, ustar, z0, fields=None):
        self.calls += 1
        e1 = np.asarray(e1, float)
        m = 2650.0 * math.pi / 6 * np.asarray(d, float) ** 3
        v = np.sqrt(2 * e1 / m)
        t = 2 * v * np.cos(np.deg2rad(theta1)) / 9.81
        n = e1.size
        return {"e0": self.gain * e1, "theta0": np.full(n, self.theta0), "phi0": np.zeros(n),
                "t_impact": t, "x_impact": np.zeros(n), "y_impact": np.zeros(n), "z_max": np.zeros(n),
                "status": np.zeros(n, np.int8)}

    def impact(self, *args):  # pragma: no cover - the fast path is used
        raise AssertionError("impact_arrays should be used")

    def describe(self):
        return {"trajectory_model": "VacuumModel", "trajectory_model_repr": repr(self)}


class SpyModel(VacuumModel):
    """Reports narrow database ranges and fails if asked for any flight."""

    def ranges(self):
        return {"e1": (1e-9, 1e-5), "theta1": (10.0, 80.0), "phi1": (-90.0, 90.0), "d": (2e-4, 1e-3),
                "ustar": (0.2, 0.7), "z0": (1e-3, 1e-3)}

    def impact_arrays(self, *args, fields=None):
        raise AssertionError("a flight was asked for before the setup was checked")


@pytest.fixture(scope="module")
def table52():
    return C.load_genealogy_config(TABLE52)


def test_table52_is_the_thesis_setup(table52):
    s = table52
    assert (s.flow.ustar, s.flow.z0) == (0.5, 1e-3)
    assert (s.ancestors.e1, s.ancestors.theta1, s.ancestors.phi1, s.ancestors.d, s.ancestors.n) == \
        (1e-7, 45.0, 0.0, 5e-4, 1)
    assert (s.impact.dissipation.alpha_inf, s.impact.dissipation.alpha_sup) == (0.4, 0.6)
    assert type(s.impact.ejection).__name__ == "EjectionSequential" and s.impact.ejection.e_min == 5e-9
    assert s.impact.diameters.d == 5e-4 and s.genealogy.g_max == 15
    assert s.trajectory.model == "lookup" and s.trajectory.database == "data/surrogate.nc"
    # the TOML kept for provenance reloads to the same setup
    again = C.load_genealogy_config(s.mapping)
    assert again.toml == s.toml and again.impact == s.impact and again.ancestors == s.ancestors


def test_same_seed_same_tree_different_seed_different_tree(table52, lookup):
    s = table52.replace({"flow.ustar": 0.7, "genealogy.g_max": 8})
    a = simulate_genealogy(s, lookup, np.random.default_rng(5))
    b = simulate_genealogy(s, lookup, np.random.default_rng(5))
    xr.testing.assert_identical(a, b)
    c = simulate_genealogy(s, lookup, np.random.default_rng(6))
    assert not np.array_equal(a.grain_e1.values, c.grain_e1.values)


def test_bookkeeping_identities(table52, lookup):
    s = table52.replace({"flow.ustar": 0.6, "ancestors.n": 50, "genealogy.g_max": 6})
    ds = simulate_genealogy(s, lookup, np.random.default_rng(1))
    N = ds.N.values
    assert N[0] == 50
    np.testing.assert_array_equal(N[1:], ds.children.values[:-1])  # N(g+1) = grains ejected by generation g
    np.testing.assert_array_equal(ds.n_fathers + ds.n_childless, N)
    gen = ds.grain_generation.values
    for g in range(s.genealogy.g_max + 1):
        sel = gen == g
        assert sel.sum() == N[g]
        assert ds.grain_n_children.values[sel].sum() == ds.children.values[g]
        np.testing.assert_array_equal(ds.grain_father.values[sel], ds.grain_n_children.values[sel] > 0)
        assert ds.energy.values[g] == pytest.approx(ds.grain_e1.values[sel].sum(), rel=1e-12)
        ce = ds.grain_e1.values[sel][ds.grain_father.values[sel] == 0].sum()
        assert ds.childless_energy_fraction.values[g] == pytest.approx(ce / ds.energy.values[g], rel=1e-12)
    # every grain after the ancestors comes from an impact of >= e_min (Eq. 4.12)
    assert ds.grain_e1.values[gen > 0].min() >= s.impact.ejection.e_min
    assert ds.attrs["stop_reason"] == "g_max"


def test_first_generation_matches_the_closed_form(table52, lookup):
    """N(1) per ancestor against E[N_ej] = ln(e_post / e_min) (trajdb.impact.mean_n_ejected) averaged
    over alpha ~ U(0.4, 0.6), for the ancestor's impact energy."""
    n = 20000
    s = table52.replace({"ancestors.n": n, "genealogy.g_max": 0})
    ds = simulate_genealogy(s, lookup, np.random.default_rng(3), record_grains=True)
    e0 = lookup.impact_arrays(np.array([1e-7]), 45.0, 0.0, 5e-4, 0.5, 1e-3)["e0"][0]
    alpha = np.linspace(0.4, 0.6, 2001)
    theory = np.mean(mean_n_ejected(5e-9 / (alpha * e0)))
    per = ds.grain_n_children.values
    assert abs(per.mean() - theory) < 4 * per.std() / math.sqrt(n)


def test_particle_cap_and_extinction(table52, lookup):
    capped = simulate_genealogy(table52.replace({"flow.ustar": 0.7, "genealogy.max_grains": 30}), lookup,
                                np.random.default_rng(0))
    assert capped.attrs["stop_reason"] == "grain_cap"
    N = capped.N.values
    last = int(np.flatnonzero(np.isfinite(N))[-1])
    assert N[last] > 30 and np.isnan(N[last + 1:]).all()
    dead = simulate_genealogy(table52.replace({"impact.ejection.e_min": 1e-6}), lookup, np.random.default_rng(0))
    assert dead.attrs["stop_reason"] == "extinct"
    np.testing.assert_array_equal(dead.N.values, [1] + [0] * 15)


def test_seeds_do_not_depend_on_workers_and_prefixes_agree(table52):
    s = table52.replace({"impact.dissipation.alpha_inf": 0.6, "impact.dissipation.alpha_sup": 0.8,
                         "genealogy.g_max": 6})
    model = VacuumModel(gain=1.6)
    one = run_genealogy(s, seeds=4, trajectory_model=model, workers=1, root_seed=11)
    two = run_genealogy(s, seeds=4, trajectory_model=model, workers=2, root_seed=11)
    np.testing.assert_array_equal(one.N.values, two.N.values)
    np.testing.assert_array_equal(one.grain_e1.values, two.grain_e1.values)
    assert one.N.dims == ("seed", "generation") and not np.array_equal(one.N.values[0], one.N.values[1])
    three = run_genealogy(s, seeds=3, trajectory_model=model, root_seed=11)
    np.testing.assert_array_equal(three.N.values, one.N.values[:3])  # seed i is SeedSequence(root).spawn(n)[i]


def test_netcdf_output_has_provenance(tmp_path, table52):
    out = tmp_path / "gen.nc"
    ds = run_genealogy(TABLE52, seeds=1, out=out, trajectory_model=VacuumModel(gain=1.3), root_seed=7,
                       overrides={"genealogy.g_max": 5})
    back = xr.open_dataset(out)
    try:
        assert back.N.dims == ("generation",) and back.sizes["generation"] == 6
        np.testing.assert_array_equal(back.N.values, ds.N.values)
        for k in ("setup_toml", "root_seed", "trajectory_model", "trajdb_version", "trajdb_git_commit", "history"):
            assert k in back.attrs
        assert back.attrs["root_seed"] == "7" and back.attrs["trajectory_model"] == "VacuumModel"
        assert "g_max = 5" in back.attrs["setup_toml"]
        assert back.N.attrs["units"] == "1" and back.energy.attrs["units"] == "J"
    finally:
        back.close()


def test_netcdf_names_the_database(tmp_path, lookup):
    ds = run_genealogy(TABLE52, out=tmp_path / "g.nc", trajectory_model=lookup, overrides={"genealogy.g_max": 2})
    assert ds.attrs["database"].endswith("surrogate.nc") and ds.attrs["trajectory_model"] == "TrajectoryLookup"


@pytest.mark.parametrize("overrides, words", [
    ({"genealogy.g_max": -1}, ["genealogy.g_max", "-1"]),
    ({"genealogy.g_max": 1.5}, ["genealogy.g_max", "integer"]),
    ({"genealogy.colour": 1}, ["unknown", "colour", "[genealogy]"]),
    ({"impact.ejection.model": "nonsense", "impact.ejection.e_min": 5e-9}, ["impact.ejection.model", "nonsense"]),
    ({"trajectory.model": "oracle"}, ["trajectory.model", "oracle", "lookup"]),
    ({"flow.ustar": -0.5}, ["flow.ustar", "-0.5"]),
    ({"ancestors.theta1": 95.0}, ["ancestors.theta1", "95"]),
])
def test_bad_setups_are_named(table52, overrides, words):
    with pytest.raises(ValueError) as err:
        table52.replace(overrides)
    for w in words:
        assert w in str(err.value)


@pytest.mark.parametrize("overrides, words", [
    ({"flow.ustar": 0.8}, ["flow.ustar", "0.8", "ustar range [0.2, 0.7]"]),
    ({"impact.diameters.d": 1.5e-3}, ["impact.diameters.d", "0.0015"]),
    ({"ancestors.d": 1e-4}, ["ancestors.d"]),
    ({"flow.z0": 1e-4}, ["flow.z0", "z0 = 0.001"]),
    ({"impact.ejection.e_min": 1e-10}, ["impact.ejection.e_min"]),
])
def test_uncovered_setup_fails_before_anything_runs(table52, overrides, words):
    spy = SpyModel()
    with pytest.raises(ValueError) as err:
        run_genealogy(table52.replace(overrides), seeds=3, trajectory_model=spy)
    for w in words:
        assert w in str(err.value)
    with pytest.raises(ValueError):
        simulate_genealogy(table52.replace(overrides), spy, np.random.default_rng(0))


def test_rng_must_be_a_generator(table52):
    with pytest.raises(TypeError, match="Generator"):
        simulate_genealogy(table52, VacuumModel(), 42)


def test_simulators_do_not_import_the_models_by_name():
    """Every simulator takes a TrajectoryModel; none imports a model or an integrator by name.

    The one exception is Algorithm 1's box kernels, which step grains themselves with the
    Newmark step they share with the engine (``trajdb.integrators.newmark_step``).
    """
    import ast

    src = ROOT / "trajdb" / "simulate"
    files = sorted(src.rglob("*.py"))
    assert len(files) >= 10
    allowed = {"saltation/kernels.py": {"trajdb.integrators.newmark_step"}}
    for path in files:
        name = str(path.relative_to(src))
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                mods, names = [node.module or ""], [a.name for a in node.names]
            elif isinstance(node, ast.Import):
                mods, names = [a.name for a in node.names], []
            else:
                continue
            for m in mods:
                if m in allowed.get(name, ()):
                    continue
                assert not m.startswith(("trajdb.surrogate", "trajdb.integrators", "trajdb.trajectory")), (name, m)
            assert not {"TrajectoryLookup", "DirectTrajectories", "integrate"} & set(names), (name, names)


def test_every_model_has_the_declared_face(lookup):
    from trajdb.trajectory import DirectTrajectories, TrajectoryModel

    from .conftest import StandInModel

    for model in (lookup, DirectTrajectories(), VacuumModel(), SpyModel(), StandInModel()):
        assert isinstance(model, TrajectoryModel), type(model).__name__
    d = lookup.describe()
    assert d["trajectory_model"] == "TrajectoryLookup" and d["database"].endswith("test_surrogate.nc")
    assert DirectTrajectories().ranges() == {} and "integrator_method" in DirectTrajectories().describe()
