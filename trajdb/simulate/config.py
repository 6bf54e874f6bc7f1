"""Setups of Algorithms 2 and 3 as data: frozen, validated dataclasses loaded from TOML.

A setup file names its algorithm and holds every parameter of the run, with
units; unknown keys are an error, never ignored, and every bad value is a
``ValueError`` naming the field, the value and the allowed range, raised when
the setup is loaded (before anything runs).  ``pipelines/table52.toml``
(Algorithm 2, the genealogy tree) and ``pipelines/table53.toml``
(Algorithm 3, the discrete-event simulation) are the thesis's standard setups.

Layout of a genealogy setup (Table 5.2)::

    [setup]
    name = "table52"
    algorithm = "genealogy"
    description = "..."

    [flow]
    ustar = 0.5            # shear velocity [m s-1]
    z0 = 1e-3              # roughness length [m]

    [ancestors]            # N(0) identical ancestors
    n = 1
    e1 = 1e-7              # [J]
    theta1 = 45.0          # from the vertical [degree]
    phi1 = 0.0             # from the wind direction [degree]
    d = 5e-4               # [m]

    [impact.dissipation]   # see trajdb.impact.impact_model_from_mapping
    model = "uniform"
    alpha_inf = 0.4
    alpha_sup = 0.6
    [impact.ejection]
    model = "sequential"
    e_min = 5e-9
    [impact.diameters]
    model = "dirac"
    d = 5e-4

    [genealogy]
    g_max = 15             # last generation G_max [1]
    max_grains = 2000000   # stop (capped) if a generation would exceed this [1]

    [trajectory]           # the trajectory model: the validation path swaps it
    model = "lookup"       # or "direct"
    database = "data/surrogate.nc"

A discrete-event setup (Table 5.3) has ``algorithm = "des"`` and, instead of
``[ancestors]`` and ``[genealogy]``, the sections ``[entrainment]``
(Eqs. 3.7-3.8: ``f0`` [Hz], ``n_inf``, ``e1`` [J], ``theta``, ``phi``
[degree], ``onset``) and ``[des]`` (``n0``, ``t_final`` [s],
``t_transient`` [s], ``record_dt`` [s], ``max_particles``, ``max_events``,
``steady_tolerance``, ``pool_roots``, ``pool_budget``); see
:class:`EntrainmentConfig` and :class:`DESParams`.

Overrides (``{"flow.ustar": 0.7, "impact.ejection.model": "equipartition"}``)
apply to the TOML mapping before validation; the sweeps in
``pipelines/sweeps/`` are lists of such overrides of a base setup
(:func:`load_sweep`).  The effective setup is kept as TOML text
(:attr:`GenealogyConfig.toml`) for the provenance of every output file.
"""

from __future__ import annotations

import copy
import json
import logging
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from trajdb.entrainment import FluidEjection, FluidOnset, FrequencyEntrainment
from trajdb.impact.model import (
    DiracDiameter,
    HistogramDiameter,
    ImpactModel,
    TruncatedNormalDiameter,
    check_interval,
    check_scalar,
    impact_model_from_mapping,
)

__all__ = [
    "DEFAULT_DATABASE",
    "TRAJECTORY_MODELS",
    "FlowConfig",
    "AncestorConfig",
    "GenealogyParams",
    "EntrainmentConfig",
    "DESParams",
    "TrajectoryConfig",
    "GenealogyConfig",
    "DESConfig",
    "Sweep",
    "SweepPanel",
    "SweepCase",
    "load_config",
    "load_genealogy_config",
    "load_des_config",
    "load_sweep",
    "apply_overrides",
    "to_toml",
    "check_coverage",
    "resolve_database",
]

logger = logging.getLogger(__name__)

#: The database the simulators use unless told otherwise (the dense surrogate grid of issue 4).
DEFAULT_DATABASE = "data/surrogate.nc"
#: Names of the trajectory models a setup may ask for.
TRAJECTORY_MODELS = ("lookup", "direct")
_ALGORITHMS = ("genealogy", "des")
_ONSETS = ("none", "shao_lu", "bagnold")


def check_fluid_ejection(section) -> None:
    """Validate (and normalise in place) the lifted-grain ranges of an ``[entrainment]`` section.

    Shared by Algorithm 3's and Algorithm 1's setups: ``e1`` [J] with a lower
    bound > 0, ``theta`` in [0, 90] and ``phi`` in [-180, 180] degrees, and a
    known fluid-threshold ``onset``.
    """
    e1 = check_interval("entrainment.e1", section.e1, 0.0, math.inf, units="J")
    if not e1[0] > 0:
        raise ValueError(f"entrainment.e1 = {section.e1!r}: the lower bound must be > 0 J")
    object.__setattr__(section, "e1", e1)
    object.__setattr__(section, "theta", check_interval("entrainment.theta", section.theta, 0.0, 90.0,
                                                        units="degree"))
    object.__setattr__(section, "phi", check_interval("entrainment.phi", section.phi, -180.0, 180.0,
                                                      units="degree"))
    if section.onset not in _ONSETS:
        raise ValueError(f"entrainment.onset = {section.onset!r} is not known; allowed: {list(_ONSETS)}")
_REPO_ROOT = Path(__file__).resolve().parents[2]


# --------------------------------------------------------------------------
# Small helpers
# --------------------------------------------------------------------------

def _check_keys(section: str, table: Mapping[str, Any], allowed, required=()) -> None:
    if not isinstance(table, Mapping):
        raise ValueError(f"[{section}] must be a table, got {table!r}")
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise ValueError(f"unknown key(s) {unknown} in [{section}]; allowed: {sorted(allowed)}")
    missing = [k for k in required if k not in table]
    if missing:
        raise ValueError(f"[{section}] is missing required key(s) {missing}")


def _check_int(name: str, value: Any, lo: int, hi: float = math.inf) -> int:
    ok = isinstance(value, (int, np.integer)) and not isinstance(value, bool)
    if not ok and isinstance(value, float) and value.is_integer():
        ok = True
    if not ok:
        raise ValueError(f"{name} must be an integer in [{lo}, {hi:g}], got {value!r}")
    v = int(value)
    if not (lo <= v <= hi):
        raise ValueError(f"{name} = {value!r} is outside the allowed range [{lo}, {hi:g}]")
    return v


def resolve_database(path) -> str:
    """A database path as given if it exists, else relative to the repository root.

    ``"data/surrogate.nc"`` thus works from any working directory of a source
    checkout.  A path that exists nowhere raises ``FileNotFoundError``.
    """
    p = Path(path)
    if p.exists():
        return str(p)
    if not p.is_absolute() and (_REPO_ROOT / p).exists():
        return str(_REPO_ROOT / p)
    raise FileNotFoundError(f"trajectory database {str(path)!r} does not exist "
                            f"(build it with `make surrogate`, or give trajectory.database)")


# --------------------------------------------------------------------------
# Sections
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class FlowConfig:
    """The mean wind, Eq. (1.13) of the reference thesis.

    Attributes
    ----------
    ustar : float [m s-1]
        Shear velocity u*, > 0 (Tables 5.2-5.3: 0.5).
    z0 : float [m]
        Aerodynamic roughness length, > 0 (Tables 5.2-5.3: 1e-3).
    """

    ustar: float
    z0: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "ustar", check_scalar("flow.ustar", self.ustar, 0.0, math.inf, lo_open=True,
                                                       units="m s-1"))
        object.__setattr__(self, "z0", check_scalar("flow.z0", self.z0, 0.0, math.inf, lo_open=True, units="m"))


@dataclass(frozen=True)
class AncestorConfig:
    """The N(0) ancestors of Algorithm 2 (line 3): identical ejections.

    Attributes
    ----------
    e1 : float [J]
        Ejection energy, > 0 (Table 5.2: 1e-7).
    theta1 : float [degree]
        Ejection angle from the vertical, in (0, 90) (Table 5.2: 45).
    phi1 : float [degree]
        Ejection angle from the wind direction, in [-180, 180] (Table 5.2: 0).
    d : float [m]
        Diameter, > 0 (Table 5.2: 5e-4).
    n : int [1]
        Number of ancestors N(0), >= 1 (§5.3: one).
    """

    e1: float
    theta1: float
    phi1: float
    d: float
    n: int = 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "e1", check_scalar("ancestors.e1", self.e1, 0.0, math.inf, lo_open=True,
                                                    units="J"))
        object.__setattr__(self, "theta1", check_scalar("ancestors.theta1", self.theta1, 0.0, 90.0,
                                                        lo_open=True, hi_open=True, units="degree"))
        object.__setattr__(self, "phi1", check_scalar("ancestors.phi1", self.phi1, -180.0, 180.0,
                                                      units="degree"))
        object.__setattr__(self, "d", check_scalar("ancestors.d", self.d, 0.0, math.inf, lo_open=True, units="m"))
        object.__setattr__(self, "n", _check_int("ancestors.n", self.n, 1, 1e9))


@dataclass(frozen=True)
class GenealogyParams:
    """Parameters of Algorithm 2 itself.

    Attributes
    ----------
    g_max : int [1]
        Maximum generation G_max, >= 0 (§5.3: 15).  Generations 0..G_max are
        simulated: each is flown, impacts, and gives the next.
    max_grains : int [1]
        Particle cap: if a generation would hold more grains the run stops
        there (``stop_reason = "grain_cap"``), and later generations are NaN.
    """

    g_max: int = 15
    max_grains: int = 2_000_000

    def __post_init__(self) -> None:
        object.__setattr__(self, "g_max", _check_int("genealogy.g_max", self.g_max, 0, 100_000))
        object.__setattr__(self, "max_grains", _check_int("genealogy.max_grains", self.max_grains, 1, 1e9))


@dataclass(frozen=True)
class EntrainmentConfig:
    """Fluid entrainment of Algorithm 3, Eqs. (3.7)-(3.8) of the reference thesis.

    Attributes
    ----------
    f0 : float [Hz]
        Fluid-entrainment frequency of the empty system, > 0 (Table 5.3: 1e3).
    n_inf : float [1]
        Decay scale N_inf of f_wind(N) = f0 exp(-N / N_inf), > 0 (Table 5.3: 100).
    e1 : (float, float) [J]
        Range of the lifted grain's energy, Eq. (3.8): (5e-8, 5e-7).
    theta : (float, float) [degree]
        Range of its angle from the vertical, Eq. (3.8): (30, 80).
    phi : (float, float) [degree]
        Range of its angle from the wind, Eq. (3.8): (-80, 80).
    onset : {"none", "shao_lu", "bagnold"}
        Fluid threshold check (:class:`trajdb.entrainment.FluidOnset`); "none"
        (default, as in the thesis's Chapter 5 runs) entrains at any u*.
    """

    f0: float = 1.0e3
    n_inf: float = 100.0
    e1: tuple[float, float] = (5.0e-8, 5.0e-7)
    theta: tuple[float, float] = (30.0, 80.0)
    phi: tuple[float, float] = (-80.0, 80.0)
    onset: str = "none"

    def __post_init__(self) -> None:
        object.__setattr__(self, "f0", check_scalar("entrainment.f0", self.f0, 0.0, math.inf, lo_open=True,
                                                    units="Hz"))
        object.__setattr__(self, "n_inf", check_scalar("entrainment.n_inf", self.n_inf, 0.0, math.inf,
                                                       lo_open=True, units="1"))
        check_fluid_ejection(self)

    def model(self, diameters) -> FrequencyEntrainment:
        """The :class:`~trajdb.entrainment.FrequencyEntrainment` of this section on a bed."""
        onset = None if self.onset == "none" else FluidOnset(relation=self.onset)
        return FrequencyEntrainment(f0=self.f0, n_inf=self.n_inf,
                                    ejection=FluidEjection(e1=self.e1, theta=self.theta, phi=self.phi),
                                    diameters=diameters, onset=onset)


@dataclass(frozen=True)
class DESParams:
    """Parameters of Algorithm 3 itself.

    Attributes
    ----------
    n0 : int [1]
        Grains at t = 0, drawn by the fluid-entrainment rule (3.8), >= 0
        (Table 5.3: 1).
    t_final : float [s]
        Final time T_final, > 0 (§5.4: 3).
    t_transient : float [s]
        Start of the window of the summary statistics, in [0, t_final)
        (Table 5.4: 1.5).
    record_dt : float [s]
        Spacing of the sampled N(t) written as the variable ``N``, > 0.
    max_particles : int [1]
        Particle cap: the run stops when N reaches it, with the verdict "no
        steady state" (runaway cases such as u* = 0.7).
    max_events : int [1]
        Event cap (bounds memory and time), same verdict.
    steady_tolerance : float [1]
        Steady state if the run reached t_final and the balance of Eq. (5.1)
        holds within this relative tolerance: |N_in f_in - f_out| <= tol f_out.
    pool_roots : int [1]
        Largest number of fluid-entrained grains whose descendants are drawn
        in one vectorised batch (a speed knob; part of the setup because the
        random stream depends on it).
    pool_budget : int [1]
        Largest number of grain flights in one growth of a batch (bounds
        memory); a growth that would need more stops there and resumes when
        the clock gets there.
    """

    n0: int = 1
    t_final: float = 3.0
    t_transient: float = 1.5
    record_dt: float = 1.0e-3
    max_particles: int = 100_000
    max_events: int = 20_000_000
    steady_tolerance: float = 0.05
    pool_roots: int = 512
    pool_budget: int = 4_000_000

    def __post_init__(self) -> None:
        object.__setattr__(self, "n0", _check_int("des.n0", self.n0, 0, 1e9))
        tf = check_scalar("des.t_final", self.t_final, 0.0, math.inf, lo_open=True, units="s")
        object.__setattr__(self, "t_final", tf)
        object.__setattr__(self, "t_transient", check_scalar("des.t_transient", self.t_transient, 0.0, tf,
                                                             hi_open=True, units="s"))
        object.__setattr__(self, "record_dt", check_scalar("des.record_dt", self.record_dt, 0.0, tf,
                                                           lo_open=True, units="s"))
        object.__setattr__(self, "max_particles", _check_int("des.max_particles", self.max_particles, 1, 1e9))
        object.__setattr__(self, "max_events", _check_int("des.max_events", self.max_events, 1, 1e10))
        object.__setattr__(self, "steady_tolerance", check_scalar("des.steady_tolerance", self.steady_tolerance,
                                                                  0.0, 1.0, lo_open=True, units="1"))
        object.__setattr__(self, "pool_roots", _check_int("des.pool_roots", self.pool_roots, 1, 1e7))
        object.__setattr__(self, "pool_budget", _check_int("des.pool_budget", self.pool_budget, 1, 1e10))
        if self.n0 + 1 > self.max_particles:
            raise ValueError(f"des.n0 = {self.n0} must be below des.max_particles = {self.max_particles}")


@dataclass(frozen=True)
class TrajectoryConfig:
    """Which trajectory model maps ejections to impacts (the validation path swaps it).

    Attributes
    ----------
    model : {"lookup", "direct"}
        ``"lookup"``: :class:`trajdb.surrogate.TrajectoryLookup` on ``database``;
        ``"direct"``: :class:`trajdb.trajectory.DirectTrajectories`.
    database : str
        Database of the lookup (default ``data/surrogate.nc``).
    outside : {"raise", "nan", "integrate"}
        Lookup policy beyond the grid; "integrate" (default) integrates the rare
        grains whose energy leaves the grid (above e1 = 1e-5 J, say).
    method : {"adaptive", "newmark"}
        Integrator of the direct model (and of the lookup's outside points).
    parallel : bool
        Direct model: use all cores for each batch (default False: one core,
        so that seeds can run in parallel processes).
    """

    model: str = "lookup"
    database: str = DEFAULT_DATABASE
    outside: str = "integrate"
    method: str = "adaptive"
    parallel: bool = False

    def __post_init__(self) -> None:
        if self.model not in TRAJECTORY_MODELS:
            raise ValueError(f"trajectory.model = {self.model!r} is not known; allowed: {list(TRAJECTORY_MODELS)}")
        if self.outside not in ("raise", "nan", "integrate"):
            raise ValueError(f"trajectory.outside = {self.outside!r} is not known; "
                             f"allowed: ['raise', 'nan', 'integrate']")
        if self.method not in ("adaptive", "newmark"):
            raise ValueError(f"trajectory.method = {self.method!r} is not known; allowed: ['adaptive', 'newmark']")
        if not isinstance(self.parallel, bool):
            raise ValueError(f"trajectory.parallel must be true or false, got {self.parallel!r}")
        object.__setattr__(self, "database", str(self.database))

    def build(self, database=None):
        """The trajectory model object (``database`` overrides :attr:`database`)."""
        from trajdb.trajectory import DirectTrajectories

        if self.model == "direct":
            return DirectTrajectories(method=self.method, parallel=self.parallel)
        from trajdb.surrogate import TrajectoryLookup

        path = resolve_database(database if database is not None else self.database)
        return TrajectoryLookup(path, outside=self.outside,
                                direct=DirectTrajectories(method=self.method, parallel=self.parallel))


# --------------------------------------------------------------------------
# Whole setups
# --------------------------------------------------------------------------

class _Setup:
    """What every setup offers: its effective mapping and validated overrides."""

    @property
    def mapping(self) -> dict:
        """The effective setup as a plain mapping (parsed back from :attr:`toml`)."""
        return tomllib.loads(self.toml)

    def replace(self, overrides: Mapping[str, Any]):
        """A new setup with dotted-key overrides applied (and validated)."""
        return _from_mapping(apply_overrides(self.mapping, overrides), self.source, self.algorithm)


@dataclass(frozen=True)
class GenealogyConfig(_Setup):
    """A setup of Algorithm 2 (genealogy tree), e.g. Table 5.2.

    Attributes
    ----------
    name, description : str
    flow : FlowConfig
    ancestors : AncestorConfig
    impact : ImpactModel
        Built by :func:`trajdb.impact.impact_model_from_mapping` from ``[impact]``.
    genealogy : GenealogyParams
    trajectory : TrajectoryConfig
    toml : str
        The effective setup (overrides applied) as TOML text, for provenance.
    source : str
        Where it came from (a path, or "<mapping>").
    """

    name: str
    description: str
    flow: FlowConfig
    ancestors: AncestorConfig
    impact: ImpactModel
    genealogy: GenealogyParams
    trajectory: TrajectoryConfig
    toml: str = field(repr=False, default="")
    source: str = "<mapping>"

    algorithm = "genealogy"

    def diameters_used(self) -> list[tuple[str, float]]:
        """Every diameter [m] a run may fly, with the setup field it comes from."""
        return [("ancestors.d", self.ancestors.d)] + _bed_diameters(self.impact.diameters)


@dataclass(frozen=True)
class DESConfig(_Setup):
    """A setup of Algorithm 3 (discrete events), e.g. Table 5.3.

    Attributes
    ----------
    name, description : str
    flow : FlowConfig
    impact : ImpactModel
    entrainment : EntrainmentConfig
    des : DESParams
    trajectory : TrajectoryConfig
    toml : str
    source : str
    """

    name: str
    description: str
    flow: FlowConfig
    impact: ImpactModel
    entrainment: EntrainmentConfig
    des: DESParams
    trajectory: TrajectoryConfig
    toml: str = field(repr=False, default="")
    source: str = "<mapping>"

    algorithm = "des"

    def entrainment_model(self) -> FrequencyEntrainment:
        """The fluid-entrainment model on the impact model's bed."""
        return self.entrainment.model(self.impact.diameters)

    def diameters_used(self) -> list[tuple[str, float]]:
        return _bed_diameters(self.impact.diameters)


def _bed_diameters(dist) -> list[tuple[str, float]]:
    if isinstance(dist, DiracDiameter):
        return [("impact.diameters.d", dist.d)]
    if isinstance(dist, TruncatedNormalDiameter):
        return [("impact.diameters.low", dist.low), ("impact.diameters.high", dist.high)]
    if isinstance(dist, HistogramDiameter):
        return [("impact.diameters.edges[0]", dist.edges[0]), ("impact.diameters.edges[-1]", dist.edges[-1])]
    return []  # pragma: no cover - the mapping only builds the three above


_SECTIONS = {
    "genealogy": {"setup", "flow", "ancestors", "impact", "genealogy", "trajectory"},
    "des": {"setup", "flow", "impact", "entrainment", "des", "trajectory"},
}


def _tuple_fields(table, names):
    return {k: (tuple(v) if k in names and isinstance(v, list) else v) for k, v in table.items()}


def _from_mapping(doc: Mapping[str, Any], source: str, expect: str | None) -> GenealogyConfig | DESConfig:
    doc = copy.deepcopy(dict(doc))
    setup = doc.get("setup", {})
    _check_keys("setup", setup, {"name", "algorithm", "description"}, required=("algorithm",))
    algorithm = setup["algorithm"]
    if algorithm not in _ALGORITHMS:
        raise ValueError(f"setup.algorithm = {algorithm!r} is not known; allowed: {list(_ALGORITHMS)}")
    if expect is not None and algorithm != expect:
        raise ValueError(f"{source}: setup.algorithm = {algorithm!r}, but a {expect!r} setup is needed")
    unknown = sorted(set(doc) - _SECTIONS[algorithm])
    if unknown:
        raise ValueError(f"unknown section(s) {unknown} in a {algorithm} setup; allowed: "
                         f"{sorted(_SECTIONS[algorithm])}")
    name = str(setup.get("name", Path(source).stem if source != "<mapping>" else algorithm))
    description = str(setup.get("description", ""))
    flow_t = doc.get("flow", {})
    _check_keys("flow", flow_t, {"ustar", "z0"}, required=("ustar", "z0"))
    flow = FlowConfig(**flow_t)
    if "impact" not in doc:
        raise ValueError("[impact] is required (dissipation and ejection models)")
    try:
        impact = impact_model_from_mapping(doc["impact"])
    except TypeError as exc:  # a missing or misspelt parameter of a named model
        raise ValueError(f"impact: {exc}") from None
    traj_t = doc.get("trajectory", {})
    _check_keys("trajectory", traj_t, {"model", "database", "outside", "method", "parallel"})
    trajectory = TrajectoryConfig(**traj_t)
    text = to_toml(doc)
    if algorithm == "genealogy":
        anc_t = doc.get("ancestors", {})
        _check_keys("ancestors", anc_t, {"n", "e1", "theta1", "phi1", "d"}, required=("e1", "theta1", "phi1", "d"))
        gen_t = doc.get("genealogy", {})
        _check_keys("genealogy", gen_t, {"g_max", "max_grains"})
        return GenealogyConfig(name=name, description=description, flow=flow, ancestors=AncestorConfig(**anc_t),
                               impact=impact, genealogy=GenealogyParams(**gen_t), trajectory=trajectory,
                               toml=text, source=source)
    ent_t = doc.get("entrainment", {})
    _check_keys("entrainment", ent_t, {"f0", "n_inf", "e1", "theta", "phi", "onset"})
    des_t = doc.get("des", {})
    _check_keys("des", des_t, {"n0", "t_final", "t_transient", "record_dt", "max_particles", "max_events",
                               "steady_tolerance", "pool_roots", "pool_budget"})
    return DESConfig(name=name, description=description, flow=flow, impact=impact,
                     entrainment=EntrainmentConfig(**_tuple_fields(ent_t, ("e1", "theta", "phi"))),
                     des=DESParams(**des_t), trajectory=trajectory, toml=text, source=source)


def _read_toml(path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"setup file {str(path)!r} does not exist")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: {exc}") from None


def load_config(config, overrides: Mapping[str, Any] | None = None, *, algorithm: str | None = None):
    """Load a setup of either algorithm.

    Parameters
    ----------
    config : str, Path, Mapping, GenealogyConfig or DESConfig
        A TOML file, a TOML-like mapping, or an already loaded setup.
    overrides : mapping, optional
        Dotted keys to set before validation, e.g. ``{"flow.ustar": 0.6}``.
    algorithm : {"genealogy", "des"}, optional
        Require this algorithm.

    Returns
    -------
    GenealogyConfig or DESConfig

    Raises
    ------
    ValueError
        On any unknown key, unknown model name or value out of range, naming
        the field, the value and the allowed range.
    """
    if isinstance(config, (GenealogyConfig, DESConfig)):
        if algorithm is not None and config.algorithm != algorithm:
            raise ValueError(f"a {algorithm!r} setup is needed, got a {config.algorithm!r} setup ({config.name})")
        return config.replace(overrides) if overrides else config
    if isinstance(config, (str, Path)):
        doc, source = _read_toml(config), str(config)
    elif isinstance(config, Mapping):
        doc, source = dict(config), "<mapping>"
    else:
        raise TypeError(f"config must be a path, a mapping or a loaded setup, got {type(config).__name__}")
    if overrides:
        doc = apply_overrides(doc, overrides)
    return _from_mapping(doc, source, algorithm)


def load_genealogy_config(config, overrides: Mapping[str, Any] | None = None) -> GenealogyConfig:
    """:func:`load_config` for an Algorithm 2 setup."""
    return load_config(config, overrides, algorithm="genealogy")


def load_des_config(config, overrides: Mapping[str, Any] | None = None) -> DESConfig:
    """:func:`load_config` for an Algorithm 3 setup."""
    return load_config(config, overrides, algorithm="des")


def apply_overrides(doc: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict:
    """A deep copy of ``doc`` with dotted keys set: ``{"impact.ejection.e_min": 1e-9}``.

    Setting ``impact.<part>.model`` replaces the whole ``[impact.<part>]``
    table when the model changes (the old model's parameters do not carry
    over); set its parameters in the same overrides.
    """
    out = copy.deepcopy(dict(doc))
    items = list((overrides or {}).items())
    # model switches first, so that parameters given alongside survive
    items.sort(key=lambda kv: 0 if kv[0].endswith(".model") else 1)
    for key, value in items:
        parts = key.split(".")
        if not all(parts):
            raise ValueError(f"override key {key!r} is not a dotted name such as 'flow.ustar'")
        node = out
        for p in parts[:-1]:
            nxt = node.setdefault(p, {})
            if not isinstance(nxt, dict):
                raise ValueError(f"override {key!r}: {p!r} is a value, not a table")
            node = nxt
        leaf = parts[-1]
        if leaf == "model" and len(parts) >= 3 and parts[0] == "impact" and node.get("model") != value:
            node.clear()
        node[leaf] = copy.deepcopy(value)
    return out


# --------------------------------------------------------------------------
# TOML out (for provenance)
# --------------------------------------------------------------------------

def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise ValueError(f"cannot write {v!r} ({type(v).__name__}) as a TOML value")


def to_toml(doc: Mapping[str, Any]) -> str:
    """A nested mapping of scalars and lists as TOML text (tables as ``[a.b]``); exact round trip."""
    lines: list[str] = []

    def emit(prefix, table):
        scalars = {k: v for k, v in table.items() if not isinstance(v, Mapping)}
        tables = {k: v for k, v in table.items() if isinstance(v, Mapping)}
        if prefix and (scalars or not tables):
            lines.append(f"[{prefix}]")
        for k, v in scalars.items():
            lines.append(f"{k} = {_toml_value(v)}")
        if prefix and (scalars or not tables):
            lines.append("")
        for k, v in tables.items():
            emit(f"{prefix}.{k}" if prefix else k, v)

    emit("", doc)
    return "\n".join(lines).rstrip() + "\n"


# --------------------------------------------------------------------------
# Coverage of the database
# --------------------------------------------------------------------------

def _outside(name, value, units, axis, lo, hi, where):
    what = f"= {lo!r}" if lo == hi else f"range [{lo!r}, {hi!r}]"
    return ValueError(f"{name} = {value!r} {units} is not covered by the trajectory database {where} "
                      f"({axis} {what}); use a database that covers it or trajectory.model = 'direct'")


def check_coverage(setup: GenealogyConfig | DESConfig, trajectory_model) -> None:
    """Raise ``ValueError`` if ``trajectory_model`` cannot answer the setup's flights.

    Only models with a ``ranges()`` method (a database lookup) are checked;
    direct integration covers everything.  Checked: u*, z0 and every diameter
    of the setup, the smallest energy a grain can be given (e_min and the
    ancestors' or the fluid-entrained grains' energies), and the ejection
    angles.  Energies above the grid (grains that gain energy in flight) are
    left to the lookup's ``outside`` policy.
    """
    ranges_fn = getattr(trajectory_model, "ranges", None)
    if not callable(ranges_fn):
        return
    r = ranges_fn()
    where = repr(getattr(trajectory_model, "path", "") or type(trajectory_model).__name__)
    tol = 1e-9

    def check(name, value, units, axis, lo_only=False):
        if axis not in r:
            return
        lo, hi = r[axis]
        span = tol * max(abs(lo), abs(hi), 1e-300)
        if value < lo - span or (not lo_only and value > hi + span):
            raise _outside(name, value, units, axis, lo, hi, where)

    check("flow.ustar", setup.flow.ustar, "m s-1", "ustar")
    check("flow.z0", setup.flow.z0, "m", "z0")
    for name, d in setup.diameters_used():
        check(name, d, "m", "d")
    ej = setup.impact.ejection
    if hasattr(ej, "e_min"):
        check("impact.ejection.e_min", ej.e_min, "J", "e1", lo_only=True)
    ang = setup.impact.angles
    for i, side in enumerate(("low", "high")):
        check(f"impact.angles.theta ({side})", ang.theta[i], "degree", "theta1")
        check(f"impact.angles.phi ({side})", ang.phi[i], "degree", "phi1")
    if isinstance(setup, GenealogyConfig):
        a = setup.ancestors
        check("ancestors.e1", a.e1, "J", "e1")
        check("ancestors.theta1", a.theta1, "degree", "theta1")
        check("ancestors.phi1", a.phi1, "degree", "phi1")
    else:
        ent = setup.entrainment
        for i, side in enumerate(("low", "high")):
            check(f"entrainment.e1 ({side})", ent.e1[i], "J", "e1")
            check(f"entrainment.theta ({side})", ent.theta[i], "degree", "theta1")
            check(f"entrainment.phi ({side})", ent.phi[i], "degree", "phi1")


# --------------------------------------------------------------------------
# Sweeps: lists of overrides of a base setup
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class SweepCase:
    """One run of a sweep: a label, its overrides and (optionally) the thesis's numbers.

    Attributes
    ----------
    label : str
    overrides : dict
        Dotted keys over the base setup (empty: the base itself).
    thesis : tuple or None
        The thesis's row for this case where one is printed (Table 5.4:
        N_in, f_in [Hz], N_in f_in [Hz], f_out [Hz], steady state).
    """

    label: str
    overrides: dict
    thesis: tuple | None = None


@dataclass(frozen=True)
class SweepPanel:
    """A panel of a figure (Fig. 5.22-(b), say): cases that change one thing."""

    id: str
    title: str
    cases: tuple[SweepCase, ...]
    table: bool = False


@dataclass(frozen=True)
class Sweep:
    """A sweep file: a figure's panels over a base setup (``pipelines/sweeps/*.toml``)."""

    name: str
    figure: str
    description: str
    base: GenealogyConfig | DESConfig
    panels: tuple[SweepPanel, ...]
    source: str

    def setups(self):
        """(panel, case, setup) for every case, each setup validated."""
        for p in self.panels:
            for c in p.cases:
                yield p, c, self.base.replace(c.overrides) if c.overrides else self.base


def load_sweep(path) -> Sweep:
    """Read a sweep TOML file; every case's setup is validated on loading.

    Layout::

        [sweep]
        name = "fig5_22"
        figure = "5.22"
        base = "../table53.toml"          # relative to this file
        description = "..."

        [[panel]]
        id = "b"
        title = "Dissipation Model 1: interval of alpha"
        table = true                      # the cases are rows of Table 5.4
        [[panel.case]]
        label = "alpha in [0.1, 0.5]"
        set = { "impact.dissipation.alpha_inf" = 0.1, "impact.dissipation.alpha_sup" = 0.5 }
        thesis = [1.569, 598.256, 938.663, 918.783, "yes"]
    """
    path = Path(path)
    doc = _read_toml(path)
    _check_keys("sweep file", doc, {"sweep", "panel"}, required=("sweep", "panel"))
    sw = doc["sweep"]
    _check_keys("sweep", sw, {"name", "figure", "base", "description"}, required=("base",))
    base = load_config(path.parent / sw["base"])
    panels = []
    for i, p in enumerate(doc["panel"]):
        _check_keys(f"panel {i}", p, {"id", "title", "table", "case"}, required=("id", "case"))
        cases = []
        for j, c in enumerate(p["case"]):
            _check_keys(f"panel {p['id']} case {j}", c, {"label", "set", "thesis"}, required=("label",))
            over = dict(c.get("set", {}))
            cases.append(SweepCase(str(c["label"]), over, tuple(c["thesis"]) if "thesis" in c else None))
        panels.append(SweepPanel(str(p["id"]), str(p.get("title", "")), tuple(cases), bool(p.get("table", False))))
    sweep = Sweep(str(sw.get("name", path.stem)), str(sw.get("figure", "")), str(sw.get("description", "")),
                  base, tuple(panels), str(path))
    list(sweep.setups())  # validate every case now, before anything runs
    return sweep
