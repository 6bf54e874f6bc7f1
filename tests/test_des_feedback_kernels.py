"""The compiled discrete-event simulation with wind feedback (trajdb.simulate.des_feedback_kernels) against
its Python loop (engine="reference"), and the kernels it is made of."""

import math

import numpy as np
import pytest

from trajdb.beds import DiracDiameter
from trajdb.family import FamilyLookup
from trajdb.impact.kokrenno import SplashKokRenno2009, _impact_dirac, impact_dirac_arrays
from trajdb.impact.model import splash_inputs
from trajdb.physics import particle_mass
from trajdb.simulate import des_feedback
from trajdb.simulate import des_feedback_kernels as FK
from trajdb.simulate.des_feedback import simulate_des_feedback

from tests.feedback_helpers import D, des_feedback_setup, small_family


@pytest.fixture(scope="module")
def family_folder(tmp_path_factory):
    return small_family(tmp_path_factory.mktemp("family"))


def _setup(folder, **over):
    return des_feedback_setup(folder, 0.35, 0.2, 0.01, **over)


def _assert_same_run(a, b):
    for k in ("N", "ustar_surface", "tau_p_surface"):
        np.testing.assert_array_equal(a[k].values, b[k].values)
    for k in ("Q", "mean_N", "tau_p_surface", "ustar_surface", "n_impacts", "n_fluid", "n_settled_below_energy_range",
              "n_without_impact", "stop_reason", "t_end", "steady_state"):
        np.testing.assert_equal(a.attrs[k], b.attrs[k], err_msg=k)  # (NaN equals NaN)


def test_compiled_engine_is_the_python_loop_to_the_bit(family_folder, monkeypatch):
    setup = _setup(family_folder)
    model = FamilyLookup(family_folder)
    ref = simulate_des_feedback(setup, model, np.random.default_rng(5), engine="reference")
    fast = simulate_des_feedback(setup, model, np.random.default_rng(5))
    assert fast.attrs["des_feedback_engine"] == "compiled" and ref.attrs["des_feedback_engine"] == "reference"
    assert fast.attrs["n_impacts"] > 2000 and fast.attrs["n_fluid"] > 0
    _assert_same_run(fast, ref)
    # launches left to Python (no room: the store grows; large batches: the lookup's pre-interpolated table,
    # which the Python loop uses for them too) change nothing
    monkeypatch.setattr(des_feedback, "_AIR_ROOM", 8)
    _assert_same_run(simulate_des_feedback(setup, model, np.random.default_rng(5)), ref)
    monkeypatch.setattr(model._lookup, "_auto_fixed_min", 40)
    _assert_same_run(simulate_des_feedback(setup, model, np.random.default_rng(5)),
                     simulate_des_feedback(setup, model, np.random.default_rng(5), engine="reference"))


def _recorded(setup, model, engine, seed=5):
    loop = des_feedback.FeedbackEventLoop(setup, model, np.random.default_rng(seed), engine, record_launches=True)
    loop.run()
    return loop.dataset(), np.array(loop.launches())


def test_both_engines_record_the_same_launches_of_the_window(family_folder, monkeypatch):
    """The launch record (what the shape iteration flies) is the same to the bit in both engines, recording
    changes no run, and the window's record is the tail of the whole run's (t_transient changes no event)."""
    model = FamilyLookup(family_folder)
    setup = _setup(family_folder)
    ds_ref, ref = _recorded(setup, model, "reference")
    ds_fast, fast = _recorded(setup, model, "auto")
    assert ds_fast.attrs["des_feedback_engine"] == "compiled"
    _assert_same_run(ds_fast, simulate_des_feedback(setup, model, np.random.default_rng(5)))
    _assert_same_run(ds_ref, ds_fast)
    assert ref.shape[0] == 4 and ref.shape[1] > 1000
    np.testing.assert_array_equal(fast, ref)
    monkeypatch.setattr(des_feedback, "_AIR_ROOM", 8)  # a record with no room: its launches go back to Python
    np.testing.assert_array_equal(_recorded(setup, model, "auto")[1], ref)
    _, whole = _recorded(_setup(family_folder, **{"des.t_transient": 0.0}), model, "auto")
    np.testing.assert_array_equal(whole[:, whole.shape[1] - ref.shape[1]:], ref)
    assert whole.shape[1] > ref.shape[1]
    np.testing.assert_array_equal(whole[3], D)
    lo = model.ranges()
    assert whole[0].min() >= lo["e1"][0] and whole[1].min() >= lo["theta1"][0]  # flown grains only
    with pytest.raises(RuntimeError, match="not recorded"):
        des_feedback.FeedbackEventLoop(setup, model, np.random.default_rng(0)).launches()


def test_compiled_engine_stops_at_the_caps_like_the_python_loop(family_folder):
    model = FamilyLookup(family_folder)
    for over in ({"des.max_particles": 150}, {"des.max_events": 500}):
        setup = _setup(family_folder, **over)
        fast = simulate_des_feedback(setup, model, np.random.default_rng(2))
        assert fast.attrs["stop_reason"] in ("particle_cap", "event_cap") and fast.attrs["t_end"] < 0.35
        _assert_same_run(fast, simulate_des_feedback(setup, model, np.random.default_rng(2), engine="reference"))


class _PlainFamily(FamilyLookup):
    kernel_grid = None  # a model the compiled engine cannot query


def test_engine_choice_is_checked(family_folder):
    setup = _setup(family_folder, **{"des.t_final": 0.1, "des.t_transient": 0.05})
    with pytest.raises(ValueError, match="engine = 'fast' is not known"):
        simulate_des_feedback(setup, FamilyLookup(family_folder), np.random.default_rng(0), engine="fast")
    with pytest.raises(ValueError, match="engine = 'compiled' needs"):
        simulate_des_feedback(setup, _PlainFamily(family_folder), np.random.default_rng(0), engine="compiled")
    auto = simulate_des_feedback(setup, _PlainFamily(family_folder), np.random.default_rng(0))
    assert auto.attrs["des_feedback_engine"] == "reference"
    _assert_same_run(auto, simulate_des_feedback(setup, FamilyLookup(family_folder), np.random.default_rng(0)))


def test_pairwise_sum_is_numpys_sum():
    rng = np.random.default_rng(1)
    for n in list(range(0, 300)) + [1000, 4097, 12345]:
        a = rng.standard_normal(n) * 10.0 ** rng.uniform(-5, 5, n)
        assert FK.pairwise_sum(a, 0, n) == float(np.sum(a)), n
    a = rng.standard_normal(500)
    assert FK.pairwise_sum(a, 100, 200) == float(np.sum(a[100:300]))


def test_slab_of_is_the_slab_loops_test():
    dt, n = 0.005, 1200
    rng = np.random.default_rng(3)
    t = np.concatenate([rng.uniform(0, 6.5, 2000), np.arange(1, n + 2) * dt, np.nextafter(np.arange(1, 50) * dt, 0)])
    for x in t:
        k = FK.slab_of(x, dt, n, 0)
        first = next((j for j in range(n) if x < (j + 1) * dt), n)  # the slab whose test t < t1 it passes first
        assert k == first, x
    assert FK.slab_of(0.001, dt, n, 7) == 7 and FK.slab_of(math.inf, dt, n, 0) == n


@pytest.mark.parametrize("law", ["none", "linear"])
def test_the_compiled_splash_is_the_models_numpy_arithmetic(law):
    """impact_dirac_arrays (the impact's inputs in the kernel) against the numpy methods feeding _impact_dirac."""
    model = SplashKokRenno2009(diameters=DiracDiameter(D), angle_law=law)
    m = float(particle_mass(D))
    rng = np.random.default_rng(4)
    n = 400
    v, th, ph = rng.uniform(0.3, 6.0, n), rng.uniform(0.0, 90.0, n), rng.uniform(-30, 30, n)
    e0, theta0, phi0, d0, m0, v_i = splash_inputs(model, 0.5 * m * v * v, th, ph, rng, np.full(n, D))
    state = rng.bit_generator.state
    got = impact_dirac_arrays(rng, e0, theta0, phi0, d0, m0, model.dirac_pack())
    after = rng.random()
    rng.bit_generator.state = state
    pack = model.dirac_pack()
    want = _impact_dirac(rng, model.rebound_probability(v_i), model.mean_ejecta(v_i, d0), v_i, m0,
                         *model._rebound_draws(theta0), e0, phi0, d0, pack[11], pack[12], model.alpha_ej_divisor,
                         model.a, math.sqrt(model.physics.g * D), model.ejecta_angle, *model.phi_spread, model.e_min)
    assert rng.random() == after
    for x, y in zip(got, want):
        np.testing.assert_array_equal(x, y)


@pytest.mark.slow
def test_compiled_engine_is_the_python_loop_over_a_long_run(family_folder):
    """Three seeds of 3 s (thousands of grains in flight, the state moving through the family) to the bit."""
    setup = _setup(family_folder, **{"des.t_final": 3.0, "des.t_transient": 1.5})
    model = FamilyLookup(family_folder)
    for seed in range(3):
        fast = simulate_des_feedback(setup, model, np.random.default_rng(seed))
        assert fast.attrs["n_impacts"] > 50_000
        _assert_same_run(fast, simulate_des_feedback(setup, model, np.random.default_rng(seed), engine="reference"))


def test_fluid_draws_are_numpys_uniform_draws():
    """The lifted grains' draws (FluidEjection.sample and the compiled loop) are numpy's rng.uniform, in order."""
    from trajdb.entrainment import fluid_draws

    got = fluid_draws(np.random.default_rng(8), 50, 1e-9, 1e-8, 30.0, 80.0, -80.0, 80.0)
    rng = np.random.default_rng(8)
    want = (rng.uniform(1e-9, 1e-8, 50), rng.uniform(30.0, 80.0, 50), rng.uniform(-80.0, 80.0, 50))
    for x, y in zip(got, want):
        np.testing.assert_array_equal(x, y)
    again = np.random.default_rng(8)
    fluid_draws(again, 50, 1e-9, 1e-8, 30.0, 80.0, -80.0, 80.0)
    assert again.random() == rng.random()  # the Generator left in the same state


class _SomeWithoutImpact:
    """A family lookup that answers every launch above e1_cut with no impact (status 3), counting them."""

    def __init__(self, folder, e1_cut):
        self._lk, self.e1_cut, self.n_refused = FamilyLookup(folder), e1_cut, 0

    def __getattr__(self, name):
        if name == "kernel_grid":  # not the compiled engine's table: its launches come through impact_arrays
            raise AttributeError(name)
        return getattr(self._lk, name)

    def impact_arrays(self, e1, theta1, phi1, d, ustar, z0, fields=None):
        res = dict(self._lk.impact_arrays(e1, theta1, phi1, d, ustar, z0))
        cut = np.asarray(e1) > self.e1_cut
        res["status"] = np.where(cut, 3, np.asarray(res["status"]))
        self.n_refused += int(cut.sum())
        return res


def test_grains_given_no_impact_are_counted(family_folder):
    """Launches the model answers with no impact are not flown further, and the run says how many."""
    setup = _setup(family_folder)
    plain = simulate_des_feedback(setup, FamilyLookup(family_folder), np.random.default_rng(5))
    assert plain.attrs["n_without_impact"] == 0
    model = _SomeWithoutImpact(family_folder, 3e-8)
    run = simulate_des_feedback(setup, model, np.random.default_rng(5), engine="reference")
    assert model.n_refused > 0 and run.attrs["n_without_impact"] == model.n_refused
