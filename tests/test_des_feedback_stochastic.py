"""The compiled DES with wind feedback on a stochastic wind family against its Python loop: the same run to the bit
(the draws of trajdb.stochastic_kernels from the run's Generator, in the Python loop's order)."""

import numpy as np
import pytest

from tests.feedback_helpers import D, PHYS, USTAR, Z0, des_feedback_setup
from tests.test_des_feedback_kernels import _assert_same_run
from trajdb.family import WindFamily
from trajdb.simulate import des_feedback
from trajdb.simulate.des_feedback import simulate_des_feedback
from trajdb.stochastic_db import StochasticSettings
from trajdb.stochastic_family import FAMILY_SETTINGS, StochasticFamilyLookup, stochastic_family_lookup
from trajdb.wind import log_levels

#: small, but wide enough that rebounds land inside it; theta1 up to 60 degree, so flatter launches are flown
#: at that edge (the ceiling both engines count)
AXES = {"e1": (1e-10, 1e-9, 1e-8, 1e-7), "theta1": (20.0, 40.0, 60.0), "phi1": (0.0, 90.0, 180.0)}


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    z, dl = log_levels(Z0, 0.5, 64)
    fam = WindFamily(d=D, ustar=USTAR, z0=Z0, dl=dl, shape=np.exp(-z / 0.02), states=[0.1, 0.25, USTAR],
                     physics=PHYS, source="test")
    settings = StochasticSettings.from_mapping({**FAMILY_SETTINGS, "realisations": 20})
    out = tmp_path_factory.mktemp("sfam") / "f"
    stochastic_family_lookup(fam, out, settings, **AXES)
    return out


def _setup(folder, **over):
    return des_feedback_setup(folder, 0.3, 0.1, 0.005, **{"turbulence.model": "langevin", "trajectory.outside": "nan",
                                                          "des.n0": 30, "entrainment.e1": [1e-9, 5e-8], **over})


def _run(setup, folder, engine="auto", seed=5, record=False):
    loop = des_feedback.FeedbackEventLoop(setup, StochasticFamilyLookup(folder), np.random.default_rng(seed), engine,
                                          record_launches=record)
    loop.run()  # its model: a copy drawing from the run's Generator, which counts the flattened launches
    return loop.dataset(), loop.model.n_flattened, (np.array(loop.launches()) if record else None)


def test_compiled_engine_on_a_stochastic_family_is_the_python_loop_to_the_bit(folder, monkeypatch):
    setup = _setup(folder)
    ref, flat_ref, rec_ref = _run(setup, folder, "reference", record=True)
    fast, flat_fast, rec_fast = _run(setup, folder, record=True)
    assert fast.attrs["des_feedback_engine"] == "compiled" and ref.attrs["des_feedback_engine"] == "reference"
    assert fast.attrs["n_impacts"] > 500 and fast.attrs["n_fluid"] > 0
    assert fast.attrs["n_without_impact"] > 0  # launches above the small grid's e1: counted, not flown
    _assert_same_run(fast, ref)
    assert flat_fast == flat_ref > 0  # launches flatter than 60 degree, flown at the edge, counted alike
    np.testing.assert_array_equal(rec_fast, rec_ref)
    # launches left to Python (no room in the store: Python draws them with the model) change nothing
    monkeypatch.setattr(des_feedback, "_AIR_ROOM", 8)
    again, flat_again, rec_again = _run(setup, folder, record=True)
    _assert_same_run(again, ref)
    assert flat_again == flat_ref
    np.testing.assert_array_equal(rec_again, rec_ref)
    other, _, _ = _run(setup, folder, seed=6)
    assert other.attrs["Q"] != fast.attrs["Q"]  # the draws follow the seed


def test_compiled_engine_on_a_stochastic_family_stops_at_the_caps_like_the_python_loop(folder):
    for over in ({"des.max_particles": 60}, {"des.max_events": 200}):
        setup = _setup(folder, **over)
        fast = _run(setup, folder, seed=2)[0]
        assert fast.attrs["stop_reason"] in ("particle_cap", "event_cap") and fast.attrs["t_end"] < 0.3
        _assert_same_run(fast, _run(setup, folder, "reference", seed=2)[0])


def test_a_family_that_raises_outside_its_grid_runs_the_python_loop(folder):
    """outside = "raise": the compiled draws would answer such a query with status 3, so the Python loop runs."""
    model = StochasticFamilyLookup(folder, outside="raise")
    assert model.kernel_grid(USTAR) is None and StochasticFamilyLookup(folder).kernel_grid(USTAR) is not None
