"""The impact-threshold protocol's steps (trajdb.studies.threshold_search) on a step function whose threshold is
known: each step keeps a true bracket, stops where it says, and the u*_0 fit finds the u0 of N = c (u^2 - u0^2)."""

import math

import pytest

from trajdb.studies import threshold_search as ts


def _search(u_true, scale=1.0, c=100.0):
    """Runs that sustain saltation from u_true up (steady, N = c (u^2 - u_true^2) + 20), one call per step."""
    calls = []

    def run(us):
        calls.append(list(us))
        return [{"steady_state": int(u >= u_true), "n_airborne": c * (u * u - u_true * u_true) + 20.0 * (u >= u_true)}
                for u in us]

    s = ts.Search(run, lambda r: ts.sustains(r, 20.0), scale=scale)
    return s, calls


def test_bracket_steps_keep_the_threshold_inside():
    s, calls = _search(0.37)
    v_lo, v_hi = s.test(0.1, 0.2)
    assert (v_lo, v_hi) == (False, False) and calls == [[0.1, 0.2]]  # both ends in one call (in parallel)
    lo, hi, v_hi = ts.raise_top(s, 0.1, 0.2, v_hi, up=lambda h: h * 1.5, top=1.0)
    assert v_hi and lo < 0.37 <= hi and hi == pytest.approx(0.45)
    lo2, hi2 = ts.bisect(s, lo, hi, 0.01)
    assert lo2 < 0.37 <= hi2 and hi2 - lo2 <= 0.01
    lo3, hi3 = ts.cut(s, lo, hi, ratio=1.02, k=3)
    assert lo3 < 0.37 <= hi3 <= 1.02 * lo3
    assert all(len(c) == 3 for c in calls[-2:])  # k points a round
    assert [u for u, *_ in s.runs] == [u for c in calls for u in c]  # every run kept, in order


def test_raise_stops_at_its_top_and_lower_stops_at_its_bottom():
    s, _ = _search(10.0)
    lo, hi, v = ts.raise_top(s, None, 0.2, False, up=lambda h: h * 2, top=1.0)
    assert not v and hi == 0.8 and lo == 0.4  # 1.6 > top: not run
    s, _ = _search(0.001, scale=2.0)
    lo, hi, v = ts.lower_bottom(s, 1.0, 1.0, True, down=lambda f: f * 0.5, bottom=0.1)
    assert v and lo == 0.125 and [u for u, *_ in s.runs] == [1.0, 0.5, 0.25]  # u* = f x scale


def test_ladder_steps_with_a_scale_and_the_fit():
    s, _ = _search(0.29, scale=0.5)  # threshold at f = 0.58
    (v,) = s.test(1.0)
    lo, hi, v_lo = ts.lower_bottom(s, 1.0, 1.0, v, down=lambda f: f * 0.6, bottom=0.005)
    assert not v_lo and lo < 0.58 <= hi
    lo, hi = ts.geometric_middle(s, lo, hi)
    assert lo < 0.58 <= hi
    ts.widen_fit(s, hi, step=0.6, x_max=4.0)
    pts = ts.steady_fit_points(s, hi * s.scale)
    assert max(pts) / min(pts) >= ts.FIT_SPAN
    u0 = ts.fit_u0([(u, r["n_airborne"] - 20.0) for u, r, ok, *_ in s.runs if ok])
    assert u0 == pytest.approx(0.29, rel=1e-9)
    assert math.isnan(ts.fit_u0([(0.4, 10.0), (0.4, 12.0)]))  # one u*: no fit
    assert ts.steady_fit_points(s, math.nan) == []


def test_window_verdict():
    run = {"n_first": 100.0, "n_second": 90.0, "tolerance": 0.15, "stop_reason": "completed"}
    assert ts.sustains_saltation(run, 20.0) == (True, False, True)
    assert ts.sustains_saltation({**run, "n_second": 80.0}, 20.0) == (False, False, False)
    assert ts.sustains_saltation({**run, "stop_reason": "particle_cap"}, 20.0) == (True, True, False)
