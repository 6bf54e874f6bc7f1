"""Setups as data: frozen dataclasses whose fields declare their own units, ranges and choices.

A *section* (one TOML table, ``[flow]``, ``[box]``, ...) is a frozen
dataclass deriving from :class:`Section`; each field is declared with one of
the helpers below, which record the field's kind, units and allowed range in
the field's metadata::

    @dataclass(frozen=True)
    class TimeConfig(Section):
        SECTION = "time"
        dt: float = number(1e-3, units="s", lo=0.0, lo_open=True, doc="Newmark time step")
        t_final: float = number(3.0, units="s", lo="dt", doc="T_final")   # a bound may name an earlier field

One generic validator (:func:`validate_section`, run by ``__post_init__``)
checks and normalises every field from its metadata, so a bad value always
reads ``time.t_final = 0.0001 is outside the allowed range [time.dt = 0.001,
inf) s``; rules that tie several fields together go in :meth:`Section.check`.
:meth:`Section.from_mapping` checks the table's keys against the dataclass
fields themselves (unknown key: a one-line error naming it and the allowed
ones) and builds nested parts.  A whole setup (a TOML file) is a
:class:`Setup`, whose section fields are declared with :func:`section` (a
:class:`Section` class) or :func:`built` (any builder, e.g. the impact model
registry); :func:`build_setup` makes one from a mapping.

Why not cattrs: it would structure the nested dataclasses, but the part that
matters here -- range and unit checks with messages naming the dotted field
-- would still be ours, and its errors (exception groups) would need
translating into one line each.  This module is that part, on plain
dataclasses, in about as many lines as the glue would take.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from typing import Any, Callable, ClassVar, Mapping

from trajdb.checks import check_int, check_interval, check_scalar

__all__ = [
    "REQUIRED",
    "Param",
    "number",
    "integer",
    "flag",
    "choice",
    "interval",
    "text",
    "section",
    "built",
    "Section",
    "Setup",
    "check_keys",
    "validate_section",
    "build_setup",
    "describe_fields",
]

REQUIRED = dataclasses.MISSING


@dataclass(frozen=True)
class Param:
    """What a field accepts: its kind, units, range (or choices) and a one-line description.

    ``lo``/``hi`` are numbers or the name of another (earlier) field of the
    same section whose value is the bound.
    """

    kind: str  # "float", "int", "bool", "str", "choice", "interval"
    units: str = ""
    lo: float | str = -math.inf
    hi: float | str = math.inf
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple = ()
    optional: bool = False
    doc: str = ""


def _field(default, param: Param, **extra):
    meta = {"param": param, **extra}
    if isinstance(default, (list, tuple)):
        value = tuple(default)
        return field(default_factory=lambda: value, metadata=meta)
    return field(default=default, metadata=meta)


def number(default=REQUIRED, *, units: str, lo: float | str = -math.inf, hi: float | str = math.inf,
           lo_open: bool = False, hi_open: bool = False, optional: bool = False, doc: str = ""):
    """A finite float in [lo, hi] (open ends as asked) [units]; ``optional``: None allowed."""
    return _field(default, Param("float", units, lo, hi, lo_open, hi_open, optional=optional, doc=doc))


def integer(default=REQUIRED, *, lo: int | str = 0, hi: float | str = math.inf, doc: str = ""):
    """An integer in [lo, hi] (an integral float such as 1e6 is accepted)."""
    return _field(default, Param("int", "1", lo, hi, doc=doc))


def flag(default=REQUIRED, *, doc: str = ""):
    """true or false."""
    return _field(default, Param("bool", doc=doc))


def choice(default=REQUIRED, choices: tuple = (), *, doc: str = ""):
    """One of ``choices``."""
    return _field(default, Param("choice", choices=tuple(choices), doc=doc))


def interval(default=REQUIRED, *, units: str, lo: float, hi: float, lo_open: bool = False, doc: str = ""):
    """A pair (low, high) with lo <= low <= high <= hi (lo < low if ``lo_open``); a TOML list of two."""
    return _field(default, Param("interval", units, lo, hi, lo_open, doc=doc))


def text(default=REQUIRED, *, doc: str = ""):
    """A string."""
    return _field(default, Param("str", doc=doc))


def section(cls, *, required: bool = False, doc: str = ""):
    """A nested :class:`Section` (one TOML table); default: the class's defaults."""
    meta = {"section": cls, "doc": doc}
    if required:
        return field(metadata=meta)
    return field(default_factory=cls, metadata=meta)


def built(builder: Callable[[Any], Any], *, default: Callable[[], Any] | None = None, doc: str = ""):
    """A part built from its TOML table by ``builder(table)`` (e.g. the impact-model registry);
    ``default()`` when the table is absent, required if None."""
    meta = {"build": builder, "doc": doc}
    if default is None:
        return field(metadata=meta)
    return field(default_factory=default, metadata=meta)


# --------------------------------------------------------------------------
# Checking
# --------------------------------------------------------------------------

def check_keys(where: str, table: Any, allowed, required=()) -> None:
    """``table`` must be a mapping holding only ``allowed`` keys and every ``required`` one."""
    if not isinstance(table, Mapping):
        raise ValueError(f"[{where}] must be a table, got {table!r}")
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise ValueError(f"unknown key(s) {unknown} in [{where}]; allowed: {sorted(allowed)}")
    missing = [k for k in required if k not in table]
    if missing:
        raise ValueError(f"[{where}] is missing required key(s) {missing}")


def _bound(obj, prefix, b):
    """(value, text or None) of a bound that is a number or the name of another field."""
    if isinstance(b, str):
        v = getattr(obj, b)
        return v, f"{prefix}.{b} = {v!r}"
    return b, None


def _check_value(obj, prefix: str, name: str, value, p: Param):
    full = f"{prefix}.{name}" if prefix else name
    if value is None and p.optional:
        return None
    if p.kind == "float":
        lo, lo_t = _bound(obj, prefix, p.lo)
        hi, hi_t = _bound(obj, prefix, p.hi)
        return check_scalar(full, value, lo, hi, lo_open=p.lo_open, hi_open=p.hi_open, units=p.units,
                            lo_text=lo_t, hi_text=hi_t)
    if p.kind == "int":
        lo, _ = _bound(obj, prefix, p.lo)
        hi, _ = _bound(obj, prefix, p.hi)
        return check_int(full, value, int(lo), hi)
    if p.kind == "bool":
        if not isinstance(value, bool):
            raise ValueError(f"{full} = {value!r} must be true or false")
        return value
    if p.kind == "choice":
        if value not in p.choices:
            raise ValueError(f"{full} = {value!r} is not known; allowed: {list(p.choices)}")
        return value
    if p.kind == "interval":
        return check_interval(full, value, p.lo, p.hi, units=p.units, lo_open=p.lo_open)
    if p.kind == "str":
        if not isinstance(value, str):
            raise ValueError(f"{full} = {value!r} must be a string")
        return value
    raise AssertionError(f"unknown parameter kind {p.kind!r}")  # pragma: no cover


def validate_section(obj, prefix: str) -> None:
    """Check and normalise (in place, on a frozen dataclass) every field that has a :class:`Param`."""
    for f in dataclasses.fields(obj):
        p = f.metadata.get("param")
        if p is not None:
            object.__setattr__(obj, f.name, _check_value(obj, prefix, f.name, getattr(obj, f.name), p))


def describe_fields(cls) -> list[dict[str, Any]]:
    """Name, kind, units, range or choices, default and description of every field of a section."""
    rows = []
    for f in dataclasses.fields(cls):
        p = f.metadata.get("param")
        if p is None:
            continue
        default = f.default if f.default is not REQUIRED else (
            f.default_factory() if f.default_factory is not REQUIRED else REQUIRED)
        rows.append({"name": f.name, "kind": p.kind, "units": p.units, "lo": p.lo, "hi": p.hi,
                     "choices": p.choices, "default": None if default is REQUIRED else default, "doc": p.doc})
    return rows


# --------------------------------------------------------------------------
# Sections and setups
# --------------------------------------------------------------------------

class Section:
    """Base of a setup section: validated on construction from its fields' metadata.

    Subclasses are ``@dataclass(frozen=True)`` with a class attribute
    ``SECTION`` (the TOML table's name, used in messages) and may add
    :meth:`check` for rules that tie fields together.
    """

    SECTION: ClassVar[str] = ""

    def __post_init__(self) -> None:
        validate_section(self, self.SECTION)
        self.check()

    def check(self) -> None:
        """Cross-field rules (raise ``ValueError`` naming the fields); none by default."""

    @classmethod
    def from_mapping(cls, table: Mapping[str, Any] | None, where: str | None = None):
        """Build from a TOML table; keys are checked against the dataclass fields."""
        where = where or cls.SECTION
        table = {} if table is None else table
        fields = [f for f in dataclasses.fields(cls) if f.init]
        required = [f.name for f in fields if f.default is REQUIRED and f.default_factory is REQUIRED]
        check_keys(where, table, {f.name for f in fields}, required)
        kw = {}
        for f in fields:
            if f.name not in table:
                continue
            v = table[f.name]
            if "section" in f.metadata:
                v = f.metadata["section"].from_mapping(v, f"{where}.{f.name}")
            elif "build" in f.metadata:
                v = f.metadata["build"](v)
            elif f.metadata.get("param") is not None and f.metadata["param"].kind == "interval" \
                    and isinstance(v, list):
                v = tuple(v)
            kw[f.name] = v
        return cls(**kw)


@dataclass(frozen=True, kw_only=True)
class Setup:
    """Base of a whole setup (one TOML file): ``[setup]`` plus the sections of the subclass.

    Subclasses set ``ALGORITHM`` and declare their sections with
    :func:`section` or :func:`built`; the effective setup is kept as TOML text
    (:attr:`toml`, overrides applied) for the provenance of every output file.
    """

    ALGORITHM: ClassVar[str] = ""

    name: str
    description: str = ""
    toml: str = field(default="", repr=False, compare=False)
    source: str = "<mapping>"

    @property
    def algorithm(self) -> str:
        return self.ALGORITHM

    @property
    def mapping(self) -> dict:
        """The effective setup as a plain mapping (parsed back from :attr:`toml`)."""
        return tomllib.loads(self.toml)

    def replace(self, overrides: Mapping[str, Any] | None):
        """A new setup with dotted-key overrides applied (and validated again)."""
        from trajdb.setup.overrides import apply_overrides

        if not overrides:
            return self
        return build_setup(type(self), apply_overrides(self.mapping, overrides), self.source)

    def check(self) -> None:
        """Rules that tie sections together (raise ``ValueError`` naming the fields)."""

    def __post_init__(self) -> None:
        self.check()

    @classmethod
    def parts(cls) -> dict[str, dataclasses.Field]:
        """The section fields: TOML table name -> dataclass field."""
        return {f.name: f for f in dataclasses.fields(cls) if "section" in f.metadata or "build" in f.metadata}


def build_setup(cls, doc: Mapping[str, Any], source: str = "<mapping>") -> Setup:
    """Validate a whole setup mapping into ``cls`` (a :class:`Setup` subclass).

    ``[setup]`` may hold ``name``, ``algorithm`` (must be ``cls.ALGORITHM`` if
    given) and ``description``; every other top-level table must be one of
    the class's sections; a required section that is missing is an error.
    """
    from pathlib import Path

    from trajdb.io import to_toml

    doc = copy.deepcopy(dict(doc))
    head = doc.get("setup", {})
    check_keys("setup", head, {"name", "algorithm", "description"})
    alg = head.get("algorithm", cls.ALGORITHM)
    if alg != cls.ALGORITHM:
        raise ValueError(f"{source}: setup.algorithm = {alg!r}, but a {cls.ALGORITHM!r} setup is needed")
    parts = cls.parts()
    unknown = sorted(set(doc) - set(parts) - {"setup"})
    if unknown:
        raise ValueError(f"unknown section(s) {unknown} in a {cls.ALGORITHM} setup; allowed: "
                         f"{sorted({'setup', *parts})}")
    kw: dict[str, Any] = {}
    for key, f in parts.items():
        has_default = f.default is not REQUIRED or f.default_factory is not REQUIRED
        if key not in doc:
            if not has_default:
                what = f" ({f.metadata['doc']})" if f.metadata.get("doc") else ""
                raise ValueError(f"[{key}] is required{what}")
            continue
        if "section" in f.metadata:
            kw[key] = f.metadata["section"].from_mapping(doc[key], key)
        else:
            try:
                kw[key] = f.metadata["build"](doc[key])
            except TypeError as exc:  # a builder's own signature error: name the section
                raise ValueError(f"{key}: {exc}") from None
    default_name = Path(source).stem if source != "<mapping>" else cls.ALGORITHM
    return cls(name=str(head.get("name", default_name)), description=str(head.get("description", "")),
               toml=to_toml(doc), source=source, **kw)
