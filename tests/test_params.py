"""One validation style: every parameter dataclass declares its fields (kind, units, range, doc)."""

import dataclasses
import importlib
import math
import pkgutil
from dataclasses import dataclass

import numpy as np
import pytest

import trajdb
from trajdb.params import Params, array, choice, describe_fields, interval, number, part, text
from trajdb.physics import Physics

#: Frozen dataclasses with their own ``__post_init__`` that are not parameter objects: a whole setup
#: (its sections are) and the containers of results.
NOT_PARAMETERS = {"Setup"}


def _all_dataclasses():
    for mod in pkgutil.walk_packages(trajdb.__path__, "trajdb."):
        if mod.name.endswith("__main__"):
            continue
        m = importlib.import_module(mod.name)
        for obj in vars(m).values():
            if isinstance(obj, type) and dataclasses.is_dataclass(obj) and obj.__module__ == m.__name__:
                yield obj


def test_every_frozen_parameter_dataclass_declares_all_its_fields():
    classes = list(_all_dataclasses())
    params = [c for c in classes if issubclass(c, Params)]
    assert len(params) >= 25  # the physics, beds, winds, impact and entrainment models, setup sections
    for cls in params:
        assert cls.__dataclass_params__.frozen, cls
        for f in dataclasses.fields(cls):
            if not f.init:
                continue
            p = f.metadata.get("param")
            assert p is not None, f"{cls.__name__}.{f.name} has no declared kind/units/range"
            assert p.doc, f"{cls.__name__}.{f.name} has no description"
            if p.kind in ("float", "array", "interval"):
                assert p.units, f"{cls.__name__}.{f.name} has no units"
    # a frozen dataclass that checks itself in __post_init__ must do it through the declared fields
    hand_written = [c.__name__ for c in classes if c.__dataclass_params__.frozen and "__post_init__" in vars(c)
                    and not issubclass(c, Params) and c.__name__ not in NOT_PARAMETERS]
    assert hand_written == []


def test_physics_describe_comes_from_the_declarations():
    d = Physics.describe()
    assert d["rho_sand"] == ("kg m-3", (1.0, 2.0e4), "density of the grains (rho_s)")
    assert list(d) == [f.name for f in dataclasses.fields(Physics)]
    rows = describe_fields(Physics)
    assert [r["default"] for r in rows] == [1.225, 2700.0, 9.81, 0.40, 1.5e-5]


@dataclass(frozen=True)
class _Demo(Params):
    PREFIX = "demo"

    lo: float = number(1.0, units="m", lo=0.0, lo_open=True, doc="low end")
    hi: float = number(2.0, units="m", lo="lo", doc="high end, >= lo")
    scale: float = number(1.0, units="J", lo=0.0, lo_open=True, units_by=("scale_units", {"mgd": "m g d"}),
                          doc="a scale")
    scale_units: str = choice("J", ("J", "mgd"), doc="units of scale")
    values: tuple = array((1.0,), units="s", lo=0.0, container="tuple", doc="some values")
    pair: tuple = interval((0.0, 1.0), units="1", lo=0.0, hi=1.0, doc="a pair")
    other: object = part(None, optional=True, isa=Physics, must="be a Physics or None", doc="a part")
    name: str = text("x", doc="a name")

    def check(self) -> None:
        if self.name == "bad":
            raise ValueError("demo.name: cross-field rule")


def test_the_one_validator_checks_and_normalises_every_kind():
    d = _Demo(lo=1, hi=3, values=2, pair=[0, 1])
    assert (type(d.lo), d.hi, d.values, d.pair) == (float, 3.0, (2.0,), (0.0, 1.0))
    with pytest.raises(ValueError, match=r"^demo.hi = 0.5 is outside the allowed range \[demo.lo = 1.0, inf\) m$"):
        _Demo(hi=0.5)
    with pytest.raises(ValueError, match=r"demo.scale = -1 is outside the allowed range \(0, inf\) m g d"):
        _Demo(scale=-1, scale_units="mgd")
    with pytest.raises(ValueError, match=r"demo.scale = -1 is outside the allowed range \(0, inf\) J$"):
        _Demo(scale=-1)
    with pytest.raises(ValueError, match=r"demo.scale_units = 'kJ' is not known; allowed: \['J', 'mgd'\]"):
        _Demo(scale_units="kJ")
    with pytest.raises(ValueError, match=r"demo.values = -1.0 is outside the allowed range \[0, inf\) s"):
        _Demo(values=(1.0, -1.0))
    with pytest.raises(ValueError, match=r"demo.values: every value must be a number"):
        _Demo(values=[[1.0, 2.0]])
    with pytest.raises(ValueError, match=r"demo.lo must be a number in \(0, inf\) m, got True"):
        _Demo(lo=True)
    with pytest.raises(TypeError, match=r"demo.other must be a Physics or None, got int"):
        _Demo(other=3)
    with pytest.raises(ValueError, match="cross-field rule"):
        _Demo(name="bad")
    with pytest.raises(ValueError, match=r"demo.name = 3 must be a string"):
        _Demo(name=3)
    assert _Demo(other=Physics()).other == Physics()
    a = _Demo(values=np.array([0.0, math.pi]))
    assert a.values == (0.0, math.pi) and isinstance(a.values, tuple)


def test_setup_schema_reexports_the_helpers():
    from trajdb.setup import schema
    from trajdb import params

    for name in ("number", "integer", "flag", "choice", "interval", "text", "Param", "REQUIRED", "describe_fields"):
        assert getattr(schema, name) is getattr(params, name)
    assert issubclass(schema.Section, Params)


def test_params_sits_at_the_ground():
    """trajdb.params imports nothing from trajdb but trajdb.checks, so every layer may build on it."""
    import ast
    from pathlib import Path

    import trajdb.params

    tree = ast.parse(Path(trajdb.params.__file__).read_text())
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module} | \
        {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert {m for m in imported if m.startswith("trajdb")} == {"trajdb.checks"}
