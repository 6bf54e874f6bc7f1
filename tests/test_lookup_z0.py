"""A database of several roughness lengths: the lookup answers each z0 it holds as a database of that z0 alone
(bit for bit), refuses the others in one line, and at the calibrated presets' z0 = 8.07e-6 m agrees with
direct integration as validated (the shipped data/surrogate.nc, slow)."""

from pathlib import Path

import numpy as np
import pytest

from trajdb import lookup_cache
from trajdb.database import build_database
from trajdb.grid import GridSpec
from trajdb.surrogate import STATUS_OUTSIDE, TrajectoryLookup
from trajdb.trajectory import DirectTrajectories

from .cli_helpers import one_line_error, run

Z0_CAL = 8.07e-6  # d/30 at d = 242 um: pipelines/calibrated/*.toml
Z0S = (Z0_CAL, 1e-3)
OUT = ("e0", "theta0", "phi0", "t_impact", "x_impact", "y_impact", "z_max", "status")


def _grid(z0):
    return GridSpec(e1=tuple(np.geomspace(1e-8, 1e-6, 5)), theta1=(20.0, 40.0, 60.0), phi1=(0.0, 30.0, 60.0),
                    d=(2e-4, 3e-4), ustar=(0.3, 0.5), z0=tuple(z0), name="z0_test")


@pytest.fixture(scope="module")
def dbs(tmp_path_factory):
    """The two-z0 database and a database of each of its z0 alone."""
    folder = tmp_path_factory.mktemp("z0db")
    out = {}
    for key, z0 in (("both", Z0S), (Z0S[0], Z0S[:1]), (Z0S[1], Z0S[1:])):
        out[key] = folder / f"db_{len(out)}.nc"
        build_database(_grid(z0), out[key], method="adaptive", scheduler="synchronous", progress=False)
    return out


def _queries(n=400, seed=2, z0=Z0_CAL):
    rng = np.random.default_rng(seed)
    return {"e1": np.exp(rng.uniform(np.log(1e-8), np.log(1e-6), n)), "theta1": rng.uniform(20, 60, n),
            "phi1": rng.uniform(-60, 60, n), "d": rng.uniform(2e-4, 3e-4, n), "ustar": rng.uniform(0.3, 0.5, n),
            "z0": np.full(n, z0)}


def _same(a, b):
    assert set(a) == set(b)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_each_z0_is_answered_as_by_a_database_of_it_alone(dbs):
    both = TrajectoryLookup(dbs["both"], cache=False)
    assert both.ranges()["z0"] == Z0S and len(both._parts) == 2 and not both._table.flags.writeable
    for z0 in Z0S:
        alone = TrajectoryLookup(dbs[z0], cache=False)
        q = _queries(z0=z0)
        _same(both.impact_arrays(**q), alone.impact_arrays(**q))
        _same(both.fixed(2.42e-4, 0.4, z0).impact_arrays(q["e1"], q["theta1"], q["phi1"]),
              alone.fixed(2.42e-4, 0.4, z0).impact_arrays(q["e1"], q["theta1"], q["phi1"]))
        assert (both.impact_arrays(**q)["status"] == 0).all()
    # a batch of both z0: each query as in a batch of its z0 alone, in its place
    q = _queries()
    q["z0"][::3] = 1e-3
    mixed = both.impact_arrays(**q, fields=("e0", "phi0"))
    for z0 in Z0S:
        sel = q["z0"] == z0
        alone = TrajectoryLookup(dbs[z0], cache=False).impact_arrays(**{k: v[sel] for k, v in q.items()},
                                                                      fields=("e0", "phi0"))
        _same({k: v[sel] for k, v in mixed.items()}, alone)


def test_the_calibrated_z0_differs_from_the_thesis_z0(dbs):
    """The two slabs are not the same table: z0 changes the flights (less roughness, faster wind near the bed)."""
    both = TrajectoryLookup(dbs["both"], cache=False)
    q = _queries()
    cal = both.impact_arrays(**q)
    thesis = both.impact_arrays(**{**q, "z0": np.full(q["e1"].size, 1e-3)})
    assert np.median(cal["x_impact"] / thesis["x_impact"]) > 1.05


def test_a_z0_the_database_does_not_hold_is_refused_in_one_line(dbs, capsys):
    lk = TrajectoryLookup(dbs["both"], cache=False)
    q = _queries()
    for z0 in (1e-4, 7.9e-6, 1.1e-3):  # between, below and above the held z0: never interpolated
        with pytest.raises(ValueError, match=rf"z0 = {z0!r} m is not one of the database's roughness lengths "
                                             r"\(z0 in \{8\.07e-06, 0\.001\} m"):
            lk.impact_arrays(**{**q, "z0": np.full(q["e1"].size, z0)})
        with pytest.raises(ValueError, match="is not one of the database's roughness lengths"):
            lk.fixed(2.42e-4, 0.4, z0).impact_arrays(q["e1"], q["theta1"], q["phi1"])
    one_line_error(run(capsys, "query", "--database", str(dbs["both"]), "--e1", "5e-8", "--theta1", "45",
                       "--phi1", "0", "--d", "2.5e-4", "--ustar", "0.4", "--z0", "1e-4"),
                   "z0 = 0.0001 m is not one of the database's roughness lengths")
    # within 1e-9 relative of a held z0: that z0
    _same(lk.impact_arrays(**{**q, "z0": q["z0"] * (1 + 5e-10)}), lk.impact_arrays(**q))


def test_outside_policies_for_a_z0_not_held(dbs):
    q = _queries(n=60)
    q["z0"][::2] = 1e-4
    held = q["z0"] == Z0_CAL
    ref = TrajectoryLookup(dbs[Z0_CAL], cache=False).impact_arrays(**{k: v[held] for k, v in q.items()})
    nan = TrajectoryLookup(dbs["both"], cache=False, outside="nan").impact_arrays(**q)
    assert (nan["status"][~held] == STATUS_OUTSIDE).all() and np.isnan(nan["e0"][~held]).all()
    _same({k: v[held] for k, v in nan.items()}, ref)
    hybrid = TrajectoryLookup(dbs["both"], cache=False, outside="integrate").impact_arrays(**q)
    direct = DirectTrajectories(method="adaptive").impact_arrays(**{k: v[~held] for k, v in q.items()})
    _same({k: v[~held] for k, v in hybrid.items()}, direct)


def test_the_table_of_several_z0_is_cached_and_read_back(dbs, tmp_path, monkeypatch):
    monkeypatch.setenv("TRAJDB_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(lookup_cache, "_warned", set())
    first = TrajectoryLookup(dbs["both"])
    second = TrajectoryLookup(dbs["both"])
    assert first.table_source.endswith("(written now)") and second.table_source.startswith("read from")
    assert all(p.table_source == second.table_source for p in second._parts)
    np.testing.assert_array_equal(first._table, second._table)
    q = _queries()
    q["z0"][::2] = 1e-3
    _same(first.impact_arrays(**q), second.impact_arrays(**q))


SURROGATE = Path(__file__).resolve().parents[1] / "data" / "surrogate.nc"


@pytest.mark.slow  # opens the shipped 294 MB database
@pytest.mark.skipif(not SURROGATE.is_file(), reason="data/surrogate.nc not built (make database)")
def test_the_shipped_surrogate_answers_the_calibrated_z0_within_its_validated_accuracy():
    """At the calibrated presets' z0 and d (8.07e-6 m, 242 um), against direct integration at rtol 1e-10:
    `trajdb validate` measured e0 p99 0.96 %, max 1.52 %, theta0 max 0.18 degree on 5,000 ejections; 400 here
    stay within the max."""
    lk = TrajectoryLookup(SURROGATE)
    if Z0_CAL not in lk.axes["z0"]:
        pytest.skip("data/surrogate.nc is of an older grid without z0 = 8.07e-6 m (make database)")
    rng = np.random.default_rng(7)
    n = 400
    q = {"e1": np.exp(rng.uniform(np.log(1e-9), np.log(1e-5), n)), "theta1": rng.uniform(10, 80, n),
         "phi1": rng.uniform(-80, 80, n), "d": np.full(n, 2.42e-4), "ustar": rng.uniform(0.2, 0.7, n),
         "z0": np.full(n, Z0_CAL)}
    got = lk.impact_arrays(**q)
    ref = DirectTrajectories(method="adaptive", rtol=1e-10).impact_arrays(**q)
    assert (got["status"] == 0).all() and (ref["status"] == 0).all()
    assert np.max(np.abs(got["e0"] / ref["e0"] - 1)) <= 0.03
    assert np.max(np.abs(got["theta0"] - ref["theta0"])) <= 0.5
    assert np.median(np.abs(got["e0"] / ref["e0"] - 1)) <= 0.01


def test_a_setup_at_a_z0_the_database_does_not_hold_is_refused_before_it_runs(dbs):
    from trajdb.setup import load_setup
    from trajdb.setup.common import check_coverage

    lk = TrajectoryLookup(dbs["both"], cache=False)
    with pytest.raises(ValueError, match=r"flow.z0 = 0.0001 m is not covered by the trajectory database .* "
                                         r"\(z0 in \{8.07e-06, 0.001\}, not interpolated\)"):
        check_coverage(load_setup("pipelines/table53.toml", {"flow.z0": 1e-4, "flow.ustar": 0.4}), lk)
    # a held z0 passes (the next item, the bed's d = 0.5 mm, is outside this small grid)
    with pytest.raises(ValueError, match=r"d = 0.0005 m is not covered"):
        check_coverage(load_setup("pipelines/table53.toml", {"flow.z0": Z0_CAL, "flow.ustar": 0.4}), lk)
