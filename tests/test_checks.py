"""trajdb.checks: the values the helpers return and the field, value and range their errors name."""

import dataclasses
import math
import re

import numpy as np
import pytest

from trajdb import checks
from trajdb.checks import (build_named, check_array, check_int, check_interval, check_memory, check_rng,
                           check_scalar, check_size, range_text)


def test_range_text_brackets_units_and_infinite_ends():
    assert range_text(0, 1) == "[0, 1]"
    assert range_text(0, 1, lo_open=True, units="m") == "(0, 1] m"
    assert range_text(0.2, 0.7, hi_open=True, units="m s-1") == "[0.2, 0.7) m s-1"
    assert range_text(0, math.inf, units="J") == "[0, inf) J"
    assert range_text(-math.inf, 5) == "(-inf, 5]"
    assert range_text("time.dt = 0.001", 10, units="s") == "[time.dt = 0.001, 10] s"
    assert range_text(1e-9, 1e-5) == "[1e-09, 1e-05]"


def test_check_scalar_returns_a_float_inside_the_range():
    v = check_scalar("flow.ustar", "0.5", 0.0, math.inf, lo_open=True, units="m s-1")
    assert v == 0.5 and type(v) is float
    assert check_scalar("x", np.float32(2.0), 0, 2) == 2.0  # closed ends are inside
    assert check_scalar("x", 0, 0, 2) == 0.0


@pytest.mark.parametrize("value,kw,expect", [
    (-0.1, dict(lo=0.0, lo_open=True, units="m s-1"), "flow.ustar = -0.1 is outside the allowed range (0, inf) m s-1"),
    (0.0, dict(lo=0.0, lo_open=True, units="m s-1"), "flow.ustar = 0.0 is outside the allowed range (0, inf) m s-1"),
    (2.0, dict(lo=0.0, hi=2.0, hi_open=True), "flow.ustar = 2.0 is outside the allowed range [0, 2)"),
    (math.nan, dict(), "flow.ustar = nan is outside the allowed range (-inf, inf)"),
    (math.inf, dict(lo=0.0), "flow.ustar = inf is outside the allowed range [0, inf)"),
])
def test_check_scalar_error_names_field_value_and_range(value, kw, expect):
    with pytest.raises(ValueError) as exc:
        check_scalar("flow.ustar", value, **kw)
    assert str(exc.value) == expect


@pytest.mark.parametrize("value", [True, "abc", None, [1.0]])
def test_check_scalar_refuses_what_is_not_a_number(value):
    with pytest.raises(ValueError, match=re.escape(f"x must be a number in [0, 1], got {value!r}")):
        check_scalar("x", value, 0, 1)


def test_check_scalar_bound_text_replaces_the_number():
    with pytest.raises(ValueError, match=re.escape("time.t_final = 0.0001 is outside the allowed range "
                                                   "(time.dt = 0.001, inf) s")):
        check_scalar("time.t_final", 1e-4, 1e-3, math.inf, lo_open=True, units="s", lo_text="time.dt = 0.001")


def test_check_array_returns_floats_and_names_the_first_bad_entry():
    a = check_array("d", [1, 2, 3], 0.0, math.inf, lo_open=True, units="m")
    assert a.dtype == float and a.tolist() == [1.0, 2.0, 3.0]
    assert check_array("d", 4.0, 0, 5).shape == ()
    with pytest.raises(ValueError, match=re.escape("d = -2.0 is outside the allowed range (0, inf) m "
                                                   "(finite values only)")):
        check_array("d", [1.0, -2.0, -3.0], 0.0, math.inf, lo_open=True, units="m")
    with pytest.raises(ValueError, match=re.escape("d = nan is outside")):
        check_array("d", [1.0, np.nan], 0.0, 10.0)
    with pytest.raises(ValueError, match=re.escape("d = 7.0 is outside the allowed range [0, 5]")):
        check_array("d", 7.0, 0, 5)


def test_check_interval_pairs():
    assert check_interval("band", (1, 2), 0, 10) == (1.0, 2.0)
    assert check_interval("band", [3, 3], 0, 10) == (3.0, 3.0)
    with pytest.raises(ValueError, match=re.escape("band = (3, 3) must satisfy 0 <= low < high <= 10 [m]")):
        check_interval("band", (3, 3), 0, 10, units="m", strict=True)
    with pytest.raises(ValueError, match=re.escape("band = (0, 3) must satisfy 0 < low <= high <= 10 [m]")):
        check_interval("band", (0, 3), 0, 10, units="m", lo_open=True)
    with pytest.raises(ValueError, match=re.escape("band = (2, 11) must satisfy")):
        check_interval("band", (2, 11), 0, 10)
    with pytest.raises(ValueError, match=re.escape("band = (5, 1) must satisfy")):
        check_interval("band", (5, 1), 0, 10)
    for bad in (3.0, (1, 2, 3), ("a", "b")):
        with pytest.raises(ValueError, match=re.escape(f"band must be a pair (low, high) within [0, 10] m, "
                                                       f"got {bad!r}")):
            check_interval("band", bad, 0, 10, units="m")


def test_check_int_accepts_integral_values_only():
    assert check_int("n", 3) == 3 and check_int("n", np.int64(4)) == 4
    v = check_int("n", 1e6)
    assert v == 1_000_000 and type(v) is int
    for bad in (True, 2.5, "3", None):
        with pytest.raises(ValueError, match=re.escape(f"n must be an integer in [0, inf], got {bad!r}")):
            check_int("n", bad)
    with pytest.raises(ValueError, match=re.escape("n = 11 is outside the allowed range [1, 10]")):
        check_int("n", 11, 1, 10)
    with pytest.raises(ValueError, match=re.escape("n = -1 is outside the allowed range [0, inf]")):
        check_int("n", -1)


def test_check_rng_needs_a_generator():
    g = np.random.default_rng(1)
    assert check_rng(g) is g
    for bad in (1, np.random.RandomState(1), None):
        with pytest.raises(TypeError, match=f"rng must be a numpy.random.Generator .*got {type(bad).__name__}"):
            check_rng(bad)


def test_check_size():
    assert check_size(0) == 0 and check_size(np.int32(5)) == 5 and check_size(3.0) == 3
    with pytest.raises(ValueError, match=re.escape("n = -1 must be a non-negative integer")):
        check_size(-1)
    with pytest.raises(ValueError, match=re.escape("count = 2.5 must be a non-negative integer")):
        check_size(2.5, "count")
    with pytest.raises(ValueError, match=re.escape("n must be a non-negative integer, got 'x'")):
        check_size("x")


@dataclasses.dataclass(frozen=True)
class _Linear:
    a: float
    b: float = 0.0


@dataclasses.dataclass(frozen=True)
class _Const:
    c: float = 1.0


REGISTRY = {"linear": _Linear, "const": _Const}


def test_build_named_builds_the_named_class():
    table = {"model": "linear", "a": 2.0}
    assert build_named("impact.demo", table, REGISTRY) == _Linear(2.0, 0.0)
    assert table == {"model": "linear", "a": 2.0}  # the caller's table is not changed
    assert build_named("impact.demo", {"model": "const"}, REGISTRY) == _Const()


@pytest.mark.parametrize("table,fragment", [
    ({"model": "quadratic"}, "impact.demo.model = 'quadratic'; allowed: ['const', 'linear']"),
    ({"a": 1.0}, "impact.demo.model = None; allowed: ['const', 'linear']"),
    ({"model": "linear", "a": 1.0, "q": 2}, "unknown impact.demo parameter(s) ['q'] for model 'linear'; "
                                             "allowed: ['a', 'b']"),
    ({"model": "linear", "b": 1.0}, "impact.demo: model 'linear' needs parameter(s) ['a']"),
    ([("model", "linear")], "[impact.demo] must be a table, got [('model', 'linear')]"),
])
def test_build_named_errors(table, fragment):
    with pytest.raises(ValueError, match=re.escape(fragment)):
        build_named("impact.demo", table, REGISTRY)


def test_available_memory_is_positive_and_check_memory_refuses_more(monkeypatch):
    assert checks.available_memory() > 0
    monkeypatch.setattr(checks, "available_memory", lambda: 2 * 2**30)
    check_memory(2 * 2**30, "grid")  # exactly what is there: fine
    with pytest.raises(MemoryError, match=re.escape("grid: one block needs about 3 GiB of memory; 2 GiB is "
                                                    "available; use smaller blocks")):
        check_memory(3 * 2**30, "grid: one block", "use smaller blocks")
    with pytest.raises(MemoryError, match=r"needs about 4 GiB of memory; 2 GiB is available$"):
        check_memory(4 * 2**30, "x")
