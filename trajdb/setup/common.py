"""Sections every simulator's setup shares: the wind, lifted grains, the trajectory model and its coverage.

* :class:`FlowConfig` (``[flow]``): u* and z0 of the log-law wind, Eq. (1.13);
* :class:`LiftedGrains`: the ejection state of grains the wind lifts,
  Eqs. (3.6)/(3.8), the base of both algorithms' ``[entrainment]`` sections;
* :class:`TrajectoryConfig` (``[trajectory]``) and :class:`ValidationConfig`
  (Algorithm 1's ``[validation]``): which trajectory model answers flights;
  :func:`trajectory_model` is the one factory that builds it;
* :func:`physics_section` (``[physics]``, every setup), :func:`sync_impact_physics` (the impact model
  takes the setup's physics) and :func:`check_physics` (refuse a trajectory model, a database, built
  with another physics: the one comparison and its message);
* :func:`check_coverage`: refuse, before anything runs, a setup whose
  flights the model (a database lookup) cannot answer, or whose physics differs from its;
* turbulence in the samplers: :func:`check_trajectory_turbulence` (the setup's
  ``[trajectory]`` against its ``[turbulence]``), :func:`check_turbulence_model`
  (a model against the setup's turbulence) and :func:`bind_run_rng` (a stochastic
  model draws from the run's Generator).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, fields
from typing import Iterable

from trajdb.entrainment import ONSET_RELATIONS
from trajdb.paths import DEFAULT_DATABASE, resolve_database
from trajdb.scaling import Z0_RULES
from trajdb.setup.schema import Section, built, choice, flag, interval, number, text
from trajdb.turbulence import Turbulence

__all__ = [
    "FlowConfig",
    "LiftedGrains",
    "TrajectoryConfig",
    "ValidationConfig",
    "TRAJECTORY_MODELS",
    "FEEDBACK_MODELS",
    "trajectory_model",
    "check_coverage",
    "physics_section",
    "sync_impact_physics",
    "check_physics",
    "PHYSICS_RTOL",
    "turbulence_section",
    "DEFAULT_STOCHASTIC_DATABASE",
    "is_stochastic",
    "bind_run_rng",
    "check_trajectory_turbulence",
    "check_turbulence_model",
]

#: Wind-feedback models of ``flow.feedback``.
FEEDBACK_MODELS = ("none", "kok2009")
#: Names of the trajectory models a setup may ask for ("family": a wind family of trajdb.family; "stochastic":
#: a stochastic database of trajdb.stochastic_db, turbulent flights drawn by trajdb.stochastic_lookup).
TRAJECTORY_MODELS = ("lookup", "direct", "family", "stochastic")
#: The database of ``trajectory.model = "stochastic"`` when ``trajectory.database`` is left at its default.
DEFAULT_STOCHASTIC_DATABASE = "data/stochastic.nc"
_METHODS = ("adaptive", "newmark")
_OUTSIDE = ("raise", "nan", "integrate")


@dataclass(frozen=True)
class FlowConfig(Section):
    """The mean wind, Eq. (1.13) of the reference thesis (``[flow]``)."""

    SECTION = "flow"
    ustar: float = number(plausible="ustar", lo_open=True, doc="shear velocity u* (Tables 5.1-5.3: 0.5)")
    z0: float | None = number(None, plausible="roughness", optional=True,
                              doc="aerodynamic roughness length (Tables 5.1-5.3: 1e-3); or z0_rule")
    z0_rule: str | None = choice(None, tuple(Z0_RULES), optional=True,
                                 doc="z0 from the bed's diameter D by a named rule (trajdb.scaling): 'd/30' "
                                     "(Eq. 1.15, k_s = D); exclusive with z0")
    feedback: str = choice("none", FEEDBACK_MODELS,
                           doc="'none': the log law whatever the grains do (the thesis); 'kok2009': the grains "
                               "take momentum from the wind (Kok & Renno 2009), see [feedback]")

    def check(self) -> None:
        if self.z0 is None and self.z0_rule is None:
            raise ValueError(f"[flow] needs flow.z0 [m] or flow.z0_rule (allowed: {list(Z0_RULES)}); "
                             "neither is given")


@dataclass(frozen=True)
class LiftedGrains(Section):
    """Ejection state of a grain lifted by the wind, Eqs. (3.6) and (3.8): uniform in each range.

    The base of both algorithms' ``[entrainment]`` sections.
    """

    SECTION = "entrainment"
    e1: tuple[float, float] = interval((5.0e-8, 5.0e-7), plausible="energy",
                                       doc="range of the lifted grain's energy")
    e1_grain: tuple[float, float] | None = interval(None, units="m g D", lo=0.0, hi=math.inf, lo_open=True,
                                                    optional=True, doc="e1 in units of m g D of the bed "
                                                    "(trajdb.scaling); exclusive with e1")
    theta: tuple[float, float] = interval((30.0, 80.0), units="degree", lo=0.0, hi=90.0,
                                          doc="range of its angle from the vertical")
    phi: tuple[float, float] = interval((-80.0, 80.0), units="degree", lo=-180.0, hi=180.0,
                                        doc="range of its angle from the wind direction")
    onset: str = choice("none", ("none", *ONSET_RELATIONS),
                        doc="fluid-threshold check (Eq. 1.3 'shao_lu' or 1.2 'bagnold'); 'none' entrains at any u*")

    def fluid_ejection(self):
        """The :class:`~trajdb.entrainment.FluidEjection` of these ranges."""
        from trajdb.entrainment import FluidEjection

        return FluidEjection(e1=self.e1, theta=self.theta, phi=self.phi)

    def fluid_onset(self, physics=None):
        """The :class:`~trajdb.entrainment.FluidOnset` of ``onset`` (None for "none")."""
        from trajdb.entrainment import FluidOnset

        if self.onset == "none":
            return None
        return FluidOnset(relation=self.onset) if physics is None else FluidOnset(relation=self.onset,
                                                                                 physics=physics)


@dataclass(frozen=True)
class TrajectoryConfig(Section):
    """Which trajectory model maps ejections to impacts (``[trajectory]``; the validation path swaps it)."""

    SECTION = "trajectory"
    model: str = choice("lookup", TRAJECTORY_MODELS,
                        doc="'lookup': interpolation in `database`; 'direct': integration of Eq. (2.1); "
                            "'family': a wind family folder (trajdb.family) in `database`, for wind feedback; "
                            "'stochastic': turbulent impacts drawn from a stochastic database in `database`")
    database: str = text(DEFAULT_DATABASE, doc="database of the lookup (relative: working directory or checkout; "
                                               f"'stochastic' at the default: {DEFAULT_STOCHASTIC_DATABASE})")
    outside: str = choice("integrate", _OUTSIDE,
                          doc="lookup beyond the grid: 'integrate' the rare grains that leave it, 'nan' or 'raise'")
    method: str = choice("adaptive", _METHODS, doc="integrator of 'direct' and of the lookup's outside points")
    parallel: bool = flag(False, doc="direct: all cores per batch (False: one core, seeds run in processes)")


@dataclass(frozen=True)
class ValidationConfig(TrajectoryConfig):
    """The trajectory model Algorithm 1's validation path compares with (``[validation]``)."""

    SECTION = "validation"
    model: str = choice("none", ("none", "lookup", "direct"),
                        doc="'lookup', 'direct', or 'none' (no comparison model)")
    outside: str = choice("raise", _OUTSIDE, doc="lookup beyond the grid")
    method: str = choice("adaptive", _METHODS,
                         doc="integrator of 'direct' and the reference of Algorithm 1's own integration error")
    parallel: bool = flag(True, doc="direct: all cores per batch")


def physics_section():
    """The ``[physics]`` field of a setup (:class:`~trajdb.physics.Physics`; default: the thesis's)."""
    from trajdb.physics import Physics

    return built(Physics.from_mapping, default=Physics, doc="rho_air, rho_sand, g, kappa, nu_air")


def sync_impact_physics(setup) -> None:
    """Give the setup's impact model the setup's ``[physics]`` (an empirical splash function converts energies
    to speeds with the run's own grain density): the one rule, called by every setup's ``check``."""
    import dataclasses

    impact, physics = setup.impact, setup.physics
    if getattr(impact, "physics", physics) != physics:
        object.__setattr__(setup, "impact", dataclasses.replace(impact, physics=physics))


#: Relative tolerance of :func:`check_physics`: two values of one physics field agree when
#: |a - b| <= PHYSICS_RTOL max(|a|, |b|) (float noise of TOML and NetCDF round trips passes; any real change,
#: e.g. 2650 against 2700 kg m-3, is refused).
PHYSICS_RTOL = 1e-9


def check_physics(physics, model, section: str = "trajectory") -> None:
    """``ValueError`` in one line if ``model`` (a database lookup, a wind family, direct integration) was built
    with a physics other than ``physics`` (the setup's ``[physics]``).

    The model says its physics as ``model.physics`` (a lookup: the ``physics_*`` attributes of its
    database); a model without one is not checked.  Fields are compared with :data:`PHYSICS_RTOL`.
    ``section`` names the setup's model section in the message.
    """
    theirs = getattr(model, "physics", None)
    if physics is None or theirs is None:
        return
    from dataclasses import fields as _fields

    from trajdb.physics import Physics

    units = {k: v[0] for k, v in Physics.describe().items()}
    for f in _fields(physics):
        a, b = float(getattr(physics, f.name)), float(getattr(theirs, f.name))
        if abs(a - b) <= PHYSICS_RTOL * max(abs(a), abs(b)):
            continue
        u = units.get(f.name, "")
        u = f" {u}" if u and u != "1" else ""
        desc = model.describe()
        where = desc.get("database")
        if where is None:
            raise ValueError(f"physics.{f.name} = {a!r}{u} of the setup differs from the trajectory model's "
                             f"{b!r}{u} ({desc.get('trajectory_model', type(model).__name__)}); build it with the "
                             "setup's physics")
        raise ValueError(f"physics.{f.name} = {a!r}{u} of the setup differs from {where}'s {b!r}{u}: a database "
                         "holds one physics; build one with [physics] in the grid TOML (trajdb build --grid ...), "
                         f"or {section}.model = 'direct'")


def turbulence_section():
    """The ``[turbulence]`` field of a setup (:class:`~trajdb.turbulence.Turbulence`; default model "none")."""
    return built(Turbulence.from_mapping, default=Turbulence,
                 doc="turbulent fluctuations of the fluid velocity seen: model = 'none' | 'langevin'")


def is_stochastic(model) -> bool:
    """True for a trajectory model whose answers are random draws: a stochastic database lookup, or direct
    integration with an active :class:`~trajdb.turbulence.Turbulence`."""
    turb = getattr(model, "turbulence", None)
    return bool(getattr(model, "stochastic", False)) or (turb is not None and turb.active)


def bind_run_rng(model, rng):
    """The trajectory model one run flies: ``model`` itself if deterministic, else a copy whose ``rng`` is the
    run's Generator.

    The one rule of the samplers' draw order: a stochastic model draws from the run's own Generator, at the
    moment the simulator asks it for a batch of flights, in query order (its own per-query rule: one block
    of uniforms per query for :class:`~trajdb.stochastic_lookup.StochasticLookup`, the grains one after
    another for turbulent direct integration), interleaved with the impact model's draws in the order the
    simulator calls the two (Algorithm 2: each generation's flights, then its impacts; Algorithm 3: each
    growth step's flights, then their impacts).  So the same seed gives the same run, whatever process runs
    it.  A deterministic model draws nothing: its runs are unchanged to the bit.
    """
    if not is_stochastic(model):
        return model
    from trajdb.checks import check_rng

    bound = copy.copy(model)
    bound.rng = check_rng(rng)
    return bound


def check_trajectory_turbulence(setup) -> None:
    """``ValueError`` in one line if the setup's ``[trajectory]`` cannot honour its ``[turbulence]``.

    Turbulence on needs ``trajectory.model = "stochastic"`` (a stochastic database) or ``"direct"`` with
    ``method = "newmark"``; a stochastic database needs turbulence on (and ``outside`` 'raise' or 'nan').
    """
    t, tr = setup.turbulence, setup.trajectory
    if tr.model == "stochastic":
        if not t.active:
            raise ValueError("turbulence.model = 'none' with trajectory.model = 'stochastic': a stochastic database "
                             "draws turbulent flights; allowed: turbulence.model = 'langevin' with the database's "
                             "settings, or a deterministic trajectory model")
        if tr.outside not in ("raise", "nan"):
            raise ValueError(f"trajectory.outside = {tr.outside!r} is not available with trajectory.model = "
                             "'stochastic'; allowed: 'raise', 'nan'")
    elif t.active and tr.model == "family":  # a stochastic wind family (the factory checks the folder)
        if tr.outside not in ("raise", "nan"):
            raise ValueError(f"trajectory.outside = {tr.outside!r} is not available with a stochastic wind family "
                             "(turbulence.model = 'langevin' with trajectory.model = 'family'); allowed: 'raise', "
                             "'nan'")
    elif t.active and tr.model != "direct":
        raise ValueError(f"turbulence.model = {t.model!r} with trajectory.model = {tr.model!r}: a deterministic "
                         "database holds one mean-wind flight per ejection; allowed: trajectory.model = "
                         "'stochastic' (a stochastic database) or 'direct' (turbulent Newmark flights)")
    elif t.active and tr.method != "newmark":
        raise ValueError(f"trajectory.method = {tr.method!r} with turbulence.model = {t.model!r}: the Langevin "
                         "model needs a fixed step; allowed: 'newmark'")


def check_turbulence_model(setup, model) -> None:
    """``ValueError`` in one line unless ``model`` flies in the setup's ``[turbulence]``: a deterministic model
    with turbulence off; a stochastic one (:func:`is_stochastic`) with turbulence on, every setting equal to
    the model's (a stochastic database: the settings recorded when it was built)."""
    t = setup.turbulence
    if not is_stochastic(model):
        if t.active:
            raise ValueError(f"turbulence.model = {t.model!r} but the trajectory model {_model_name(model)} answers "
                             "one deterministic flight per ejection; allowed: a stochastic database "
                             "(trajectory.model = 'stochastic') or turbulent direct flights")
        return
    mt = getattr(model, "turbulence", None)
    if not t.active:
        raise ValueError(f"turbulence.model = 'none' but the trajectory model {_model_name(model)} draws turbulent "
                         "flights; allowed: turbulence.model = 'langevin' with the settings it was built with")
    if mt is None:
        raise ValueError(f"the trajectory model {_model_name(model)} records no turbulence settings "
                         "(attribute stochastic_settings_toml); rebuild the stochastic database")
    for f in fields(t):
        a, b = getattr(t, f.name), getattr(mt, f.name)
        if a != b:
            raise ValueError(f"turbulence.{f.name} = {a!r} differs from the trajectory model {_model_name(model)} "
                             f"(built with turbulence.{f.name} = {b!r}); allowed: {b!r}")


def _model_name(model) -> str:
    return repr(model.describe().get("database", type(model).__name__))


def trajectory_model(cfg: TrajectoryConfig, *, database=None, physics=None, model: str | None = None,
                     turbulence=None, integrator=None):
    """The trajectory model a ``[trajectory]`` (or ``[validation]``) section names: the one factory.

    Parameters
    ----------
    cfg : TrajectoryConfig or ValidationConfig
    database : path, optional
        Instead of ``cfg.database``.
    physics : Physics, optional
        Of direct integration (default: the thesis's); a lookup takes its
        database's (and so do, without ``physics``, the direct flights of its
        ``outside = "integrate"``); a setup's must be the model's
        (:func:`check_coverage`).
    model : {"lookup", "direct", "family", "stochastic"}, optional
        Instead of ``cfg.model``.
    turbulence : Turbulence, optional
        Of direct integration (an active one: turbulent flights, unbound until a run hands them its Generator,
        :func:`bind_run_rng`; a query before that is refused).
    integrator : Integrator, optional
        Of direct integration, instead of ``cfg.method`` (e.g. a stochastic database's own).

    Returns
    -------
    TrajectoryLookup, DirectTrajectories, FamilyLookup or StochasticLookup
    """
    from trajdb.surrogate import TrajectoryLookup
    from trajdb.trajectory import DirectTrajectories

    kind = cfg.model if model is None else model
    if kind not in TRAJECTORY_MODELS:
        raise ValueError(f"{cfg.SECTION}.model = {kind!r} names no trajectory model; allowed: "
                         f"{list(TRAJECTORY_MODELS)}")
    kw = {} if physics is None else {"physics": physics}
    direct = DirectTrajectories(method=cfg.method if integrator is None else integrator, parallel=cfg.parallel, **kw)
    if kind == "direct":
        if turbulence is not None and turbulence.active:
            if direct.integrator.method != "newmark":
                raise ValueError(f"{cfg.SECTION}.method = {direct.integrator.method!r} with turbulence.model = "
                                 f"{turbulence.model!r}: the Langevin model needs a fixed step; allowed: 'newmark'")
            direct.turbulence = turbulence  # its rng: the run's (bind_run_rng)
        return direct
    if kind == "stochastic":
        from trajdb.stochastic_lookup import StochasticLookup

        db = database if database is not None else cfg.database
        db = DEFAULT_STOCHASTIC_DATABASE if db == DEFAULT_DATABASE else db
        if cfg.outside not in ("raise", "nan"):
            raise ValueError(f"{cfg.SECTION}.outside = {cfg.outside!r} is not available with {cfg.SECTION}.model = "
                             "'stochastic'; allowed: 'raise', 'nan'")
        return StochasticLookup(resolve_database(db, f"{cfg.SECTION}.database"), outside=cfg.outside)
    if kind == "family":
        from trajdb.family import FamilyLookup
        from trajdb.stochastic_family import StochasticFamilyLookup, is_stochastic_family

        folder = database if database is not None else cfg.database
        if is_stochastic_family(folder):  # turbulent flights: its rng is the run's (bind_run_rng)
            if cfg.outside not in ("raise", "nan"):
                raise ValueError(f"{cfg.SECTION}.outside = {cfg.outside!r} is not available with the stochastic "
                                 f"wind family {str(folder)!r}; allowed: 'raise', 'nan'")
            return StochasticFamilyLookup(folder, outside=cfg.outside)
        return FamilyLookup(folder, outside=cfg.outside)
    path = resolve_database(database if database is not None else cfg.database, f"{cfg.SECTION}.database")
    from trajdb.stochastic_db import is_stochastic_database

    if is_stochastic_database(path):
        raise ValueError(f"{cfg.SECTION}.database = {path!r} is a stochastic database; allowed with it: "
                         f"{cfg.SECTION}.model = 'stochastic' (and turbulence.model = 'langevin')")
    lookup = TrajectoryLookup(path, outside=cfg.outside, direct=direct if cfg.outside == "integrate" else None)
    if physics is None and cfg.outside == "integrate" and lookup.physics != direct.physics:
        # no physics given: the grains that leave the grid fly in the database's, as its own flights did
        direct.physics = lookup.physics
    return lookup


def check_coverage(setup, model) -> None:
    """Raise ``ValueError`` if ``model`` cannot answer the setup's flights.

    The setup lists what to check (:meth:`coverage_items`: u*, z0, every
    diameter of the bed, energies and angles of the grains it launches); the
    model says what it covers (``ranges()``; direct integration: everything).
    Energies above the grid (grains that gain energy in flight) are left to
    the lookup's ``outside`` policy.  First of all the setup's ``[physics]``
    must be the model's (:func:`check_physics`).
    """
    section = getattr(setup, "MODEL_SECTION", "trajectory")
    check_physics(getattr(setup, "physics", None), model, section)
    check_model = getattr(setup, "check_model", None)  # what else the setup asks of its model
    if check_model is not None:
        check_model(model)
    r = model.ranges()
    if not r:
        return
    for name, value, units, axis, lo_only in setup.coverage_items():
        if axis not in r:
            continue
        lo, hi = r[axis]
        span = 1e-9 * max(abs(lo), abs(hi), 1e-300)
        held = getattr(model, "held_values", lambda _: None)(axis)  # an axis not interpolated (the lookup's z0)
        if value < lo - span or (not lo_only and value > hi + span) or (
                held is not None and not any(abs(value - v) <= 1e-9 * abs(v) for v in held)):
            what = (f"= {lo!r}" if lo == hi else f"range [{lo!r}, {hi!r}]") if held is None or len(held) == 1 \
                else "in {" + ", ".join(map(repr, held)) + "}, not interpolated"
            where = repr(model.describe().get("database", type(model).__name__))  # only on error: describe() is slow
            raise ValueError(f"{name} = {value!r} {units} is not covered by the trajectory database {where} "
                             f"({axis} {what}); use a database that covers it or {section}.model = 'direct'")


def flow_items(flow: FlowConfig) -> Iterable[tuple]:
    """Coverage items of ``[flow]``."""
    yield "flow.ustar", flow.ustar, "m s-1", "ustar", False
    yield "flow.z0", flow.z0, "m", "z0", False


def bed_items(bed) -> Iterable[tuple]:
    """Coverage items of a bed's diameter range."""
    from trajdb.beds import bed_bound_items

    for name, d in bed_bound_items(bed):
        yield name, d, "m", "d", False
