"""The setup layer: one loader, fields that declare their units and ranges, overrides, TOML out, sweeps."""

import dataclasses
import tomllib
from pathlib import Path

import pytest

from trajdb.setup import (SETUPS, DESConfig, GenealogyConfig, SaltationConfig, Section, apply_overrides, load_setup,
                          load_sweep, parse_assignments, to_toml)
from trajdb.setup.schema import describe_fields

ROOT = Path(__file__).resolve().parents[1]
PRESETS = {"genealogy": "table52.toml", "des": "table53.toml", "saltation": "table51.toml"}


@pytest.mark.parametrize("algorithm", sorted(PRESETS))
def test_presets_load_and_round_trip_through_toml(algorithm):
    s = load_setup(ROOT / "pipelines" / PRESETS[algorithm])
    assert type(s) is SETUPS[algorithm] and s.algorithm == algorithm
    again = load_setup(tomllib.loads(s.toml))
    assert again.source == "<mapping>"
    # the TOML written back is the same setup, exactly
    assert dataclasses.replace(again, source=s.source) == s and again.toml == s.toml
    assert load_setup(tomllib.loads(s.toml), algorithm=algorithm).replace({}) is not None


def _sections(cls):
    for f in dataclasses.fields(cls):
        sec = f.metadata.get("section")
        if sec is not None:
            yield f.name, sec


@pytest.mark.parametrize("cls", [GenealogyConfig, DESConfig, SaltationConfig])
def test_every_field_declares_its_kind_units_and_doc(cls):
    for name, sec in _sections(cls):
        rows = describe_fields(sec)
        assert {r["name"] for r in rows} == {f.name for f in dataclasses.fields(sec)}, name
        for r in rows:
            assert r["doc"], (name, r["name"])
            if r["kind"] in ("float", "interval"):
                assert r["units"], (name, r["name"])


def test_unknown_key_names_it_and_the_allowed_ones():
    with pytest.raises(ValueError) as err:
        load_setup(ROOT / "pipelines" / "table51.toml", {"box.width": 1.0})
    msg = str(err.value)
    assert "['width']" in msg and "[box]" in msg and "'lx'" in msg and "\n" not in msg


def test_a_bound_that_is_another_field():
    with pytest.raises(ValueError, match=r"time.dt_input = 0.0001 is outside the allowed range "
                                         r"\[time.dt = 0.001, inf\) s"):
        load_setup(ROOT / "pipelines" / "table51.toml", {"time.dt_input": 1e-4})
    with pytest.raises(ValueError, match=r"des.t_transient = 4.0 .*des.t_final = 3.0\) s"):
        load_setup(ROOT / "pipelines" / "table53.toml", {"des.t_transient": 4.0})


def test_kinds_are_checked():
    base = ROOT / "pipelines" / "table51.toml"
    with pytest.raises(ValueError, match="run.flights = 'yes' must be true or false"):
        load_setup(base, {"run.flights": "yes"})
    with pytest.raises(ValueError, match=r"initial.n0 must be an integer in \[0, 1e\+09\], got 2.5"):
        load_setup(base, {"initial.n0": 2.5})
    with pytest.raises(ValueError, match=r"sampling.z_max must be a number"):
        load_setup(base, {"sampling.z_max": "high"})
    with pytest.raises(ValueError, match=r"entrainment.e1 = \(0.0, 1e-07\) must satisfy 0 < low"):
        load_setup(base, {"entrainment.e1": [0.0, 1e-7]})
    with pytest.raises(ValueError, match=r"\[flow\] is required"):
        load_setup({"setup": {"algorithm": "des"}, "impact": {}})
    with pytest.raises(ValueError, match=r"setup.algorithm = 'alg4' is not known"):
        load_setup({"setup": {"algorithm": "alg4"}})


def test_a_section_checks_its_own_fields():
    @dataclasses.dataclass(frozen=True)
    class Demo(Section):
        SECTION = "demo"
        from trajdb.setup.schema import number
        x: float = number(1.0, units="m", lo=0.0, lo_open=True, doc="a length")

    assert Demo.from_mapping({"x": 2}).x == 2.0
    with pytest.raises(ValueError, match=r"demo.x = 0 is outside the allowed range \(0, inf\) m"):
        Demo.from_mapping({"x": 0})


def test_overrides_and_assignments():
    doc = {"impact": {"ejection": {"model": "sequential", "e_min": 5e-9}}, "flow": {"ustar": 0.5}}
    out = apply_overrides(doc, {"flow.ustar": 0.6, "impact.ejection.model": "equipartition",
                                "impact.ejection.e_min": 1e-8})
    assert out == {"impact": {"ejection": {"model": "equipartition", "e_min": 1e-8}}, "flow": {"ustar": 0.6}}
    assert doc["flow"]["ustar"] == 0.5  # a copy
    assert parse_assignments(["flow.ustar=0.6", "trajectory.model=direct", "entrainment.e1=[1e-8, 2e-8]"]) == \
        {"flow.ustar": 0.6, "trajectory.model": "direct", "entrainment.e1": [1e-8, 2e-8]}
    with pytest.raises(ValueError, match="KEY=VALUE"):
        parse_assignments(["flow.ustar"])


def test_to_toml_round_trip_of_awkward_values():
    import numpy as np

    doc = {"a": {"x": np.float64(1e-9), "n": np.int64(3), "t": (1.0, 2.5), "flag": True, "s": "x\"y"},
           "b": {"c": {"d": 0.1 + 0.2}}}
    back = tomllib.loads(to_toml(doc))
    assert back == {"a": {"x": 1e-9, "n": 3, "t": [1.0, 2.5], "flag": True, "s": "x\"y"}, "b": {"c": {"d": 0.1 + 0.2}}}


def test_sweeps_of_both_layouts():
    panels = load_sweep(ROOT / "pipelines" / "sweeps" / "fig5_22.toml")
    assert panels.base.algorithm == "des" and len(panels.panels) > 1
    assert all(isinstance(s, DESConfig) for _, _, s in panels.setups())
    cases = load_sweep(ROOT / "pipelines" / "sweeps_saltation" / "fig5_14.toml", {"time.t_final": 1.5})
    assert cases.base.algorithm == "saltation" and len(cases.panels) == 1
    (_, _, mono), (_, _, poly) = cases.cases
    assert mono.time.t_final == poly.time.t_final == 1.5
    assert poly.bed.bounds() == (2e-4, 1e-3) and mono.bed.bounds() == (5e-4, 5e-4)


def test_sweep_with_a_bad_case_fails_on_loading(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text(f'[sweep]\nbase = "{ROOT / "pipelines" / "table51.toml"}"\n'
                 '[[case]]\nlabel = "bad"\nset = {{ "box.lx" = -1.0 }}\n'.replace("{{", "{").replace("}}", "}"))
    with pytest.raises(ValueError, match="box.lx = -1.0"):
        load_sweep(p)
