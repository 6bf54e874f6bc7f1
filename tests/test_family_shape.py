"""The wind family's shape without Algorithm 1 (trajdb.studies.family_shape) and its command (trajdb des)."""

import json

import numpy as np
import pytest

import trajdb
from trajdb.flight_path import trajectory_path
from trajdb.kinematics import ejection_velocity
from trajdb.physics import Physics, particle_mass
from trajdb.studies.family_shape import (D_START, DAMPING, MIN_WEIGHT, next_shape, hop_stress, initial_shape,
                                         preset_levels, relaxed_shape, self_consistent_family, start_shape)
from trajdb.studies.flux_map import QUICK_AXES
from trajdb.wind import log_levels, profile_from_stress

from tests.cli_helpers import one_line_error, run

D, USTAR, Z0, DT = 2.42e-4, 0.4, 8.07e-6, 1e-3
PHYS = Physics(rho_sand=2650.0)
PRESET = "feedback/quartz242"
#: a tiny case of the preset: a 2 cm box, 1 s (0.5 s of statistics), u* = 0.3 m/s
TINY = ["--set", "flow.ustar=0.3", "--set", "time.t_final=1.0", "--set", "sampling.t_start=0.5",
        "--set", "box.lx=0.02", "--set", "box.ly=0.02"]


def _step_crossings(path, z_k):
    """m vx summed over the crossings of z_k along a recorded Newmark path, vx the mean of the crossing step
    (upward -, downward +), and at the bed the impact's vx: Algorithm 1's count, from the path."""
    z, vx = path.z.values, path.vx.values
    out = np.zeros(z_k.size)
    for k, zk in enumerate(z_k):
        if zk <= 0.0:
            out[k] = vx[-1] - vx[0]  # leaves the bed with vx[0], lands with the impact's vx
            continue
        up = (z[:-1] < zk) & (z[1:] >= zk)
        down = (z[:-1] >= zk) & (z[1:] < zk)
        mid = 0.5 * (vx[:-1] + vx[1:])
        mid[-1] = vx[-1]  # the impact step: the levels it crosses count the impact's vx
        out[k] = mid[down].sum() - mid[up].sum()
    return out


def test_hop_stress_counts_the_crossings_of_each_flight():
    z, dl = log_levels(Z0, 0.5, 64)
    wind = profile_from_stress(0.1 * np.exp(-z / 0.02), USTAR, Z0, dl, PHYS)  # half of rho u*^2 at the bed
    e1, th, ph = np.array([2e-8, 1e-7, 5e-9]), np.array([30.0, 50.0, 70.0]), np.array([0.0, 20.0, 0.0])
    m = float(particle_mass(D, PHYS))
    got = hop_stress(e1, th, ph, D, wind=wind, ustar=USTAR, z0=Z0, level_z=z, dl=dl, dt=DT, physics=PHYS)
    ref = np.zeros(z.size)
    for i in range(e1.size):
        path = trajectory_path(e1[i], th[i], ph[i], D, USTAR, Z0, method="newmark", dt=DT, physics=PHYS, wind=wind)
        ref += m * _step_crossings(path, z)
    # the bed: the impact's vx is the engine's (integrate, same step) minus the launch vx
    imp = trajdb.integrate(e1, th, ph, D, USTAR, Z0, method="newmark", dt=DT, physics=PHYS, wind=wind)
    vx_imp = ejection_velocity(imp.e0.values, imp.theta0.values, imp.phi0.values, m)[0]
    vx_launch = ejection_velocity(e1, th, ph, m)[0]
    np.testing.assert_allclose(got[0], m * np.sum(vx_imp - vx_launch), rtol=1e-9)
    np.testing.assert_allclose(got[1:], ref[1:], rtol=1e-9, atol=1e-12 * m)
    top = float(imp.z_max.max())
    assert np.all(got[z > top] == 0.0)  # nothing above the highest apex
    slow = hop_stress(1e-9, 10.0, 0.0, D, wind=wind, ustar=USTAR, z0=Z0, level_z=z, dl=dl, dt=DT, physics=PHYS)
    assert slow[0] > 0  # a slow, steep ejectum lands faster along the wind: the wind gave it momentum


def test_next_shape_damps_only_a_change_that_turns_back():
    s = np.array([1.0, 0.6, 0.3])
    up = np.array([1.0, 0.8, 0.4])
    nxt, change = next_shape(s, up)  # the first iteration: the new shape itself
    assert np.array_equal(nxt, up) and np.array_equal(change, up - s)
    nxt, _ = next_shape(up, np.array([1.0, 0.9, 0.5]), change)  # the same direction: undamped
    np.testing.assert_array_equal(nxt, [1.0, 0.9, 0.5])
    down = np.array([1.0, 0.6, 0.3])  # back to where it was: a period-2 oscillation
    nxt, change2 = next_shape(up, down, change)
    np.testing.assert_allclose(nxt, up + DAMPING * (down - up), rtol=0, atol=1e-15)
    assert 0 < DAMPING < 1 and np.all((nxt > down - 1e-15) & (nxt < up + 1e-15))


def test_relaxed_shape_keeps_halving_after_the_first_turn():
    """Adaptive damping: whole steps until the change turns back; from then on the step's weight stays halved,
    and is halved again at each further turn, not below MIN_WEIGHT; a fixed ``damping`` overrides it."""
    s0, up, down = np.array([1.0, 0.6, 0.3]), np.array([1.0, 0.8, 0.4]), np.array([1.0, 0.5, 0.2])
    nxt, change, w = relaxed_shape(s0, up)
    assert w == 1.0 and nxt is not None and np.array_equal(nxt, up)  # whole: the new shape itself, to the bit
    nxt, change, w = relaxed_shape(up, down, change, w)  # turns back: half the step
    assert w == DAMPING
    np.testing.assert_allclose(nxt, up + DAMPING * (down - up), rtol=0, atol=1e-15)
    # the same direction again: still damped (the rule before took this step whole)
    nxt2, change2, w = relaxed_shape(nxt, nxt - 0.1 * (up - down), change, w)
    assert w == DAMPING and not np.array_equal(nxt2, nxt - 0.1 * (up - down))
    np.testing.assert_array_equal(next_shape(nxt, nxt - 0.1 * (up - down), change)[0], nxt - 0.1 * (up - down))
    weights = []
    for k in range(5):  # turning back every time: 0.25, 0.125, then the floor
        nxt2, change2, w = relaxed_shape(nxt2, nxt2 + (-1) ** k * 0.1 * (up - down), change2, w)
        weights.append(w)
    assert weights == [DAMPING ** 2, DAMPING ** 3, MIN_WEIGHT, MIN_WEIGHT, MIN_WEIGHT] and MIN_WEIGHT == DAMPING ** 3
    assert relaxed_shape(s0, up, None, 0.25, damping=0.7)[2] == 0.7


def test_start_shape_scales_the_closed_form_with_d():
    z, _ = log_levels(Z0, 0.5, 32)
    np.testing.assert_array_equal(start_shape(z, 0.5, D_START), initial_shape(z, 0.5))
    np.testing.assert_allclose(start_shape(z, 0.6, 5e-4), initial_shape(z, 0.6, scale=5e-4 / D_START), rtol=1e-15)
    assert np.all(start_shape(z, 0.6, 5e-4)[1:] > initial_shape(z, 0.6)[1:])  # larger grains: stress carried higher


def test_initial_shape_is_one_at_the_bed_and_decays():
    z, _ = log_levels(Z0, 0.5, 32)
    s = initial_shape(z, 0.5)
    assert s[0] == 1.0 and np.all(np.diff(s) < 0)
    np.testing.assert_allclose(initial_shape([0.065], 0.5), 0.25 * np.exp(-0.065 / 0.004) + 0.75 * np.exp(-1.0),
                               rtol=1e-12)


@pytest.mark.slow
def test_iteration_forgets_its_start(tmp_path):
    """From two starting shapes (heights 0.3 and 3 times the default's) the tiny case's iteration converges to
    one shape: the fixed point, not the guess."""
    over = {"time.t_final": 2.0, "sampling.t_start": 1.0, "box.lx": 0.03, "box.ly": 0.03}
    from trajdb.setup import load_saltation_config

    cfg = load_saltation_config(PRESET, {**over, "flow.ustar": 0.4})
    z, _ = preset_levels(cfg)
    kw = dict(overrides=over, axes=QUICK_AXES, coarse_axes=QUICK_AXES, state_step=0.2, max_iter=6, shape_tol=0.05)
    shapes, qs = [], []
    starts = [initial_shape(z, 0.4, scale=scale) for scale in (0.3, 3.0)]
    assert np.max(np.abs(starts[0] - starts[1])) > 0.4  # far apart: 0.53 at the largest
    for scale in (0.3, 3.0):
        folder, ds, hist = self_consistent_family(PRESET, 0.4, tmp_path, start=initial_shape(z, 0.4, scale=scale),
                                                  **kw)
        assert hist[-1]["converged"] == 1, hist
        shapes.append(json.loads((folder / "family.json").read_text())["shape"])
        qs.append(ds.attrs["Q"])
    assert np.max(np.abs(np.subtract(*shapes))) <= 2 * 0.05
    assert abs(qs[0] / qs[1] - 1) < 0.1


def test_cli_des_feedback_preset_errors(capsys, tmp_path):
    one_line_error(run(capsys, "des", "--config", PRESET, "--set", "flow.feedback=none"), "flow.feedback = 'none'",
                   "kok2009")
    one_line_error(run(capsys, "des", "--config", PRESET, "--set", "flow.ustar=-1"), "flow.ustar")
    one_line_error(run(capsys, "des", "--config", PRESET, "--database", "data/surrogate.nc"), "--database",
                   "does not apply")
    one_line_error(run(capsys, "des", "--config", PRESET, "--direct"), "--direct")
    one_line_error(run(capsys, "des", "--config", "table53", "--family-cache", str(tmp_path)), "--family-cache",
                   "Algorithm 1 feedback preset")
    f = tmp_path / "a_file"
    f.write_text("")
    one_line_error(run(capsys, "des", "--config", PRESET, "--family-cache", str(f)), "--family-cache")
    one_line_error(run(capsys, "des", "--config", PRESET, "--shape-iterations", "0"), "--shape-iterations")
    assert not any(tmp_path.glob("d*um_*"))  # nothing built


def test_cli_des_feedback_builds_keeps_and_reuses_the_family(capsys, tmp_path):
    import xarray as xr

    from trajdb.cli import main

    cache, out1, out2 = tmp_path / "families", tmp_path / "a.nc", tmp_path / "b.nc"
    args = ["des", "--config", PRESET, *TINY, "--shape-iterations", "1", "--family-cache", str(cache), "--quiet"]
    assert main([*args, "--out", str(out1)]) == 0
    first = capsys.readouterr().out
    assert "wind family made" in first and "in 1 iterations" in first
    folders = sorted(p.name for p in cache.glob("d242um_ustar0.300_*"))
    records = sorted(cache.glob("shapes/*.json"))
    assert len(folders) == 1 and len(records) == 1
    assert main([*args, "--out", str(out2)]) == 0
    assert "wind family reused" in capsys.readouterr().out
    assert sorted(p.name for p in cache.glob("d242um_ustar0.300_*")) == folders  # nothing new built
    with xr.open_dataset(out1) as a, xr.open_dataset(out2) as b:
        np.testing.assert_array_equal(a.N.values, b.N.values)  # same seed, same family: the same run
        assert a.attrs["family_reused"] == 0 and b.attrs["family_reused"] == 1
        assert "ustar = 0.3" in a.attrs["setup_toml"]
        assert a.attrs["root_seed"] and a.attrs["trajdb_git_commit"] and a.attrs["shape_history"]
        assert a.attrs["family_folder"].endswith(folders[0])
    # another seed is another record (its iteration differs), the setup's digest is the key
    assert main([*args, "--seed", "3", "--out", str(tmp_path / "c.nc")]) == 0
    assert "wind family made" in capsys.readouterr().out
    assert len(list(cache.glob("shapes/*.json"))) == 2


class _Calls(list):
    hints: list


def _fake_iterations(monkeypatch, changes):
    """self_consistent_family's iterations replaced by rows of the given shape changes (steady runs, no noise):
    the calls' (stage, des_turbulence, des_seed given) in order."""
    import trajdb.studies.family_shape as fs

    calls, hints = _Calls(), []
    calls.tops = []

    def fake(cfg, config, ustar, shape, root, axes, rtol, state_step, seed, it, over, des_times, max_hops, level_z,
             dl, stage, des_seed=None, des_turbulence=True, surface_hint=None, launch_top=None):
        calls.append((stage, bool(des_turbulence), des_seed is not None))
        hints.append(surface_hint)
        calls.tops.append(launch_top)
        row = {"iteration": it, "stage": stage, "Q": 1.0, "mean_N": 1.0, "ustar_surface": 0.2, "steady": 1,
               "e1_launch_max": 1e-7 * (it + 1),
               "shape_change": changes[min(it, len(changes) - 1)], "shape_noise": 0.0, "no_saltation": 0,
               "wall_family": 0.0, "wall_des": 0.0, "wall_flights": 0.0}
        return row, np.asarray(shape, float), tmp_folder, None

    tmp_folder = "unused"
    monkeypatch.setattr(fs, "_one_iteration", fake)
    calls.hints = hints
    return calls


TURBULENT = "pipelines/calibrated/creyssels242.toml"


def test_turbulent_preset_iterates_on_the_deterministic_des_then_one_turbulent_step(monkeypatch, tmp_path):
    """With turbulence on: coarse and final stages on the deterministic DES until the final stage meets the
    criterion, then one turbulent step (the only stochastic family built), which alone may mark convergence;
    turbulent_steps=None keeps every iteration on the turbulent DES; a preset without turbulence never has a
    turbulent stage."""
    calls = _fake_iterations(monkeypatch, [0.3, 0.04, 0.2, 0.01, 0.02])
    _, _, hist = self_consistent_family(TURBULENT, 0.4, tmp_path, des_seed=1)
    assert calls == [("coarse", False, False), ("coarse", False, False), ("final", False, False),
                     ("final", False, False), ("turbulent", True, True)]
    assert [h["converged"] for h in hist] == [0, 0, 0, 0, 1] and hist[3]["stage_done"] == 1
    assert calls.hints == [None, None, None, None, 0.2]  # the turbulent step's states thinned about the last u*_s
    assert calls.tops == [None, None, None, None, 4e-7]  # its e1 axis cut above the last DES's largest launch
    calls = _fake_iterations(monkeypatch, [0.3, 0.04, 0.2, 0.01, 0.02])
    self_consistent_family(TURBULENT, 0.4, tmp_path, thin_states=False, cut_e1=False)
    assert calls.hints == [None] * 5 and calls.tops == [None] * 5
    # the turbulent step misses the criterion: it is the result all the same (one step), not converged
    calls = _fake_iterations(monkeypatch, [0.3, 0.04, 0.2, 0.01, 0.2])
    _, _, hist = self_consistent_family(TURBULENT, 0.4, tmp_path, des_seed=1)
    assert calls[-1] == ("turbulent", True, True) and len(calls) == 5 and hist[-1]["converged"] == 0
    # two turbulent steps allowed: the second one ends it
    calls = _fake_iterations(monkeypatch, [0.3, 0.04, 0.2, 0.01, 0.2, 0.01])
    _, _, hist = self_consistent_family(TURBULENT, 0.4, tmp_path, des_seed=1, turbulent_steps=2)
    assert [c[0] for c in calls][-2:] == ["turbulent", "turbulent"] and hist[-1]["converged"] == 1
    # iterations run out on the deterministic DES: the last max_iter slot is still turbulent
    calls = _fake_iterations(monkeypatch, [0.3])
    _, _, hist = self_consistent_family(TURBULENT, 0.4, tmp_path, max_iter=4)
    assert [c[0] for c in calls] == ["coarse", "coarse", "final", "turbulent"] and hist[-1]["converged"] == 0
    # every iteration turbulent (the schedule before): no deterministic DES
    calls = _fake_iterations(monkeypatch, [0.3, 0.04, 0.2, 0.01])
    _, _, hist = self_consistent_family(TURBULENT, 0.4, tmp_path, turbulent_steps=None)
    assert [c[1] for c in calls] == [True] * 4 and [c[0] for c in calls][-1] == "final" and hist[-1]["converged"]
    # no turbulence: the deterministic schedule, unchanged
    calls = _fake_iterations(monkeypatch, [0.3, 0.04, 0.2, 0.01])
    _, _, hist = self_consistent_family(PRESET, 0.4, tmp_path)
    assert [c[0] for c in calls] == ["coarse", "coarse", "final", "final"] and hist[-1]["converged"] == 1


def test_turbulent_steps_must_be_a_positive_integer(tmp_path):
    for bad in (0, -1, 1.5, "1"):
        with pytest.raises(ValueError, match="turbulent_steps"):
            self_consistent_family(TURBULENT, 0.4, tmp_path, turbulent_steps=bad)


@pytest.mark.slow
def test_des_preset_with_turbulence_builds_one_stochastic_family(tmp_path, monkeypatch):
    """``trajdb des --config`` on a preset with turbulence (tiny case, small axes, M = 20): the shape iterated on
    the deterministic DES (wind families, compiled engine), then one turbulent step: one stochastic family in the
    cache, the result the turbulent DES on it."""
    import trajdb.studies.turbulent_family as tf
    from trajdb.studies.des_preset import des_from_preset

    small = {"e1": tuple(np.geomspace(1e-11, 3e-6, 6)), "theta1": (10.0, 30.0, 50.0, 70.0, 85.0, 89.5),
             "phi1": (0.0, 90.0, 180.0)}
    monkeypatch.setattr(tf, "FAMILY_AXES_TURBULENT", small)
    monkeypatch.setattr(tf, "CENTER_AXES_TURBULENT", small)
    monkeypatch.setattr(tf, "ITERATION_REALISATIONS", 20)
    over = {"flow.ustar": 0.41234, "time.t_final": 1.0, "sampling.t_start": 0.5, "box.lx": 0.02, "box.ly": 0.02}
    ds = des_from_preset(TURBULENT, overrides=over, seeds=1, family_cache=tmp_path, progress=False,
                         axes=QUICK_AXES, coarse_axes=QUICK_AXES)
    hist = json.loads(ds.attrs["shape_history"])
    assert hist[-1]["stage"] == "turbulent" and len(hist) >= 2
    assert all(h["stage"] != "turbulent" and h["des_engine"] == "compiled" for h in hist[:-1])
    assert len(list(tmp_path.glob("*_turbulent"))) == 1 and ds.attrs["family_folder"].endswith("_turbulent")
    assert ds.attrs["Q"] > 0


def test_turbulent_states_keep_the_states_about_the_surface_wind_and_u_star():
    from trajdb.studies.family_shape import TURBULENT_STATE_MARGIN, turbulent_states
    from trajdb.studies.lookup_feedback import family_states

    st = family_states(0.69, 0.1)  # 0, 0.1, ..., 0.6, 0.69
    np.testing.assert_array_equal(turbulent_states(st), st)
    np.testing.assert_array_equal(turbulent_states(st, None), st)
    np.testing.assert_allclose(turbulent_states(st, 0.16), [0.0, 0.1, 0.2, 0.3, 0.69])
    assert TURBULENT_STATE_MARGIN == 0.15 and turbulent_states(st, 0.16).size == 5
    np.testing.assert_allclose(turbulent_states(st, 0.16, margin=0.05), [0.0, 0.1, 0.2, 0.69])
    np.testing.assert_array_equal(turbulent_states(st, 0.69), st)  # no saltation: u*_s = u*, all kept
