"""Algorithm 1 of the reference thesis: the Lagrangian saltation simulation in a periodic box (§3.1).

A box Lx x Ly x Lz, periodic in x and y (Eq. 3.1), over a flat bed
f_bed = 0 (Eqs. 3.2-3.3), holds the airborne grains.  N0 grains start from
rest at random positions.  Every step of length dt:

1. **Input step** (Eqs. 3.4-3.5): when an input time (every dt_input) falls
   within the step, the concentration phi_ground within ``z_ground`` (1 cm)
   of the bed sets the number of grains the wind lifts; they start on the bed
   with the ejection state of Eq. (3.6).
2. **Predictor step**: one explicit Newmark step of Eq. (2.1) for every
   airborne grain (:func:`trajdb.integrators.newmark.newmark_step`, in one
   numba loop).
3. **Impact step**: a grain whose step ends at z <= f_bed = 0 impacts; its
   impact velocity is taken at the crossing of z = 0 inside the step
   (:func:`~trajdb.integrators.newmark.impact_in_step`), its impact state by
   Eq. (2.4), and the impact model (Chapter 4) gives the rebound and the
   ejecta, placed at the impactor's position before the step (the thesis's
   choice, ``ejecta_position = "before_step"``) or at the crossing point
   (``"impact_point"``, integrated only over the rest of the step).
4. **Corrector step**: the new grains are integrated over the step (a new
   grain that lands again within it impacts at once, and so on); the
   impactors are removed.

Grains above the lid z > Lz leave the box (counted as escaped).  Per step the
run records the airborne count, kinetic and potential energy, the grains
entrained by wind and by impacts, and the totals in and out (Fig. 5.1); from
``sampling.t_start`` (1 s) it takes ``n_samples`` (100) samples of the grains
below ``z_max`` (20 cm) in ``n_slices`` (20) slices (§5 intro) and forms the
profiles of concentration, velocity, diameter and horizontal mass flux
q(z) = rho_s phi(z) mean(vx)(z) (Figs. 5.2-5.4, 5.15-5.17), with the total
Q = int q dz and the saltation height (below which half of Q flows).

The setup is data (``pipelines/table51.toml``), loaded by
:func:`load_saltation_config`; :func:`run_saltation` runs it, with
checkpoint/restart and a particle cap.  Every ejection -> impact pair can be
recorded (``[records] flights = true``) for the validation path
(:mod:`trajdb.simulate.saltation_validation`).
"""

from __future__ import annotations

import copy
import logging
import math
import os
import pickle
import time as _time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import xarray as xr

from trajdb._jit import jit
from trajdb.entrainment import FluidEjection, FluidOnset, FluxEntrainment
from trajdb.impact.model import (
    DiracDiameter,
    HistogramDiameter,
    ImpactModel,
    TruncatedNormalDiameter,
    check_interval,
    check_rng,
    check_scalar,
    impact_model_from_mapping,
)
from trajdb.integrators.newmark import impact_in_step, newmark_step
from trajdb.kinematics import ejection_velocity, impact_state
from trajdb.physics import Physics, acceleration_kernel, particle_mass, wind_speed
from trajdb.simulate.config import _check_keys

__all__ = [
    "BoxConfig",
    "TimeConfig",
    "InitialConfig",
    "FluxEntrainmentConfig",
    "SamplingConfig",
    "RunParams",
    "ValidationConfig",
    "SaltationConfig",
    "load_saltation_config",
    "SaltationSimulation",
    "run_saltation",
    "saltation_height",
    "check_lookup_coverage",
    "SaltationSweep",
    "load_saltation_sweep",
    "run_saltation_sweep",
    "CHECKPOINT_VERSION",
]

logger = logging.getLogger(__name__)

CHECKPOINT_VERSION = 1
_PLACEMENTS = ("before_step", "impact_point")
_VALIDATION_MODELS = ("none", "lookup", "direct")
_SECTIONS = {"setup", "box", "time", "flow", "physics", "initial", "impact", "entrainment", "sampling",
             "run", "validation"}


# --------------------------------------------------------------------------
# Configuration as data
# --------------------------------------------------------------------------

def _pos(name, v, units):
    return check_scalar(name, v, 0.0, math.inf, lo_open=True, units=units)


def _int(name: str, value: Any, lo: int, hi: float = math.inf) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer, float)) or int(value) != value:
        raise ValueError(f"{name} = {value!r} must be an integer in [{lo}, {hi:g}]")
    value = int(value)
    if not lo <= value <= hi:
        raise ValueError(f"{name} = {value!r} is outside the allowed range [{lo}, {hi:g}]")
    return value


@dataclass(frozen=True)
class BoxConfig:
    """The computational box, §3.1.3 (Fig. 3.4).

    Attributes
    ----------
    lx, ly : float [m]
        Periodic horizontal sizes, > 0 (Table 5.1: 0.05).
    lz : float [m]
        Height, > 0 (Table 5.1: 1); a grain above it leaves the box.
    """

    lx: float = 0.05
    ly: float = 0.05
    lz: float = 1.0

    def __post_init__(self) -> None:
        for k in ("lx", "ly", "lz"):
            object.__setattr__(self, k, _pos(f"box.{k}", getattr(self, k), "m"))


@dataclass(frozen=True)
class TimeConfig:
    """Time stepping of Algorithm 1 (§5.1).

    Attributes
    ----------
    t_final : float [s]
        T_final, > 0 (3).
    dt : float [s]
        Newmark time step, > 0 (1e-3).
    dt_input : float [s]
        Fluid-input interval of Eq. (3.5), >= dt (5e-3).
    """

    t_final: float = 3.0
    dt: float = 1.0e-3
    dt_input: float = 5.0e-3

    def __post_init__(self) -> None:
        dt = _pos("time.dt", self.dt, "s")
        t_final = check_scalar("time.t_final", self.t_final, dt, math.inf, units="s")
        dti = check_scalar("time.dt_input", self.dt_input, dt, math.inf, units="s")
        object.__setattr__(self, "dt", dt)
        object.__setattr__(self, "t_final", t_final)
        object.__setattr__(self, "dt_input", dti)

    @property
    def n_steps(self) -> int:
        """Number of steps, round(t_final / dt)."""
        return max(1, int(round(self.t_final / self.dt)))


@dataclass(frozen=True)
class InitialConfig:
    """The N0 grains released from rest (Algorithm 1, line 5).

    Attributes
    ----------
    n0 : int [1]
        Number of initial grains, >= 0 (Table 5.1: 100).
    z_max : float or None [m]
        They start at heights uniform in (0, z_max]; None: the box height.
    """

    n0: int = 100
    z_max: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "n0", _int("initial.n0", self.n0, 0, 1e9))
        if self.z_max is not None:
            object.__setattr__(self, "z_max", _pos("initial.z_max", self.z_max, "m"))


@dataclass(frozen=True)
class FluxEntrainmentConfig:
    """Fluid entrainment of Algorithm 1, Eqs. (3.4)-(3.6).

    Attributes
    ----------
    P : float [m-2 s-1]
        Flux from an empty bed, >= 0 (Table 5.1: 1e6).
    phi0 : float [1]
        Concentration scale, > 0 (Table 5.1: 1e-3).
    z_ground : float [m]
        phi_ground is measured within this height of the bed, > 0 (§5.1: 0.01).
    e1 : (float, float) [J]
        Eq. (3.6): (5e-8, 5e-7).
    theta, phi : (float, float) [degree]
        Eq. (3.6): (30, 80) and (-80, 80).
    onset : {"none", "shao_lu", "bagnold"}
        Fluid-threshold check; "none" (the thesis's runs) entrains at any u*.
    """

    P: float = 1.0e6
    phi0: float = 1.0e-3
    z_ground: float = 0.01
    e1: tuple[float, float] = (5.0e-8, 5.0e-7)
    theta: tuple[float, float] = (30.0, 80.0)
    phi: tuple[float, float] = (-80.0, 80.0)
    onset: str = "none"

    def __post_init__(self) -> None:
        object.__setattr__(self, "P", check_scalar("entrainment.P", self.P, 0.0, math.inf, units="m-2 s-1"))
        object.__setattr__(self, "phi0", _pos("entrainment.phi0", self.phi0, "1"))
        object.__setattr__(self, "z_ground", _pos("entrainment.z_ground", self.z_ground, "m"))
        from trajdb.simulate.config import check_fluid_ejection

        check_fluid_ejection(self)


@dataclass(frozen=True)
class SamplingConfig:
    """Post-processing samples (§5 intro).

    Attributes
    ----------
    t_start : float [s]
        First sample time, in [0, t_final] (1).
    n_samples : int [1]
        Number of samples, evenly spaced over [t_start, t_final] (100).
    n_slices : int [1]
        Height slices (20).
    z_max : float [m]
        Top of the sampled layer, > 0 and <= box.lz (0.2).
    n_dbins : int [1]
        Diameter intervals of the per-diameter concentration (polydisperse, Fig. 5.16-b: 9).
    steady_tolerance : float [1]
        The run is steady when the mean airborne count of the two halves of
        the sampling window differs by at most this fraction (0.15).
    """

    t_start: float = 1.0
    n_samples: int = 100
    n_slices: int = 20
    z_max: float = 0.2
    n_dbins: int = 9
    steady_tolerance: float = 0.15

    def __post_init__(self) -> None:
        object.__setattr__(self, "t_start", check_scalar("sampling.t_start", self.t_start, 0.0, math.inf,
                                                         units="s"))
        object.__setattr__(self, "n_samples", _int("sampling.n_samples", self.n_samples, 1, 1e7))
        object.__setattr__(self, "n_slices", _int("sampling.n_slices", self.n_slices, 1, 1e5))
        object.__setattr__(self, "z_max", _pos("sampling.z_max", self.z_max, "m"))
        object.__setattr__(self, "n_dbins", _int("sampling.n_dbins", self.n_dbins, 1, 1000))
        object.__setattr__(self, "steady_tolerance", _pos("sampling.steady_tolerance", self.steady_tolerance,
                                                          "1"))


@dataclass(frozen=True)
class RunParams:
    """How the run is carried out.

    Attributes
    ----------
    max_particles : int [1]
        Particle cap: the run stops (``stop_reason = "particle_cap"``) when
        more grains than this are airborne.
    ejecta_position : {"before_step", "impact_point"}
        Where the rebound and ejecta start: the impactor's position before the
        step (the thesis, §3.1 impact step) or the crossing of the bed, then
        integrated over the rest of the step only.
    flights : bool
        Record every ejection -> impact pair (for the validation path).
    max_corrector_passes : int [1]
        Re-impacts allowed within one corrector step before the grains left
        are dropped (with a warning).
    """

    max_particles: int = 1_000_000
    ejecta_position: str = "before_step"
    flights: bool = True
    max_corrector_passes: int = 50

    def __post_init__(self) -> None:
        object.__setattr__(self, "max_particles", _int("run.max_particles", self.max_particles, 1, 1e10))
        if self.ejecta_position not in _PLACEMENTS:
            raise ValueError(f"run.ejecta_position = {self.ejecta_position!r} is not known; allowed: "
                             f"{list(_PLACEMENTS)}")
        if not isinstance(self.flights, bool):
            raise ValueError(f"run.flights = {self.flights!r} must be true or false")
        object.__setattr__(self, "max_corrector_passes",
                           _int("run.max_corrector_passes", self.max_corrector_passes, 1, 10_000))


@dataclass(frozen=True)
class ValidationConfig:
    """The trajectory model that the validation path compares with (issue 7, item 4).

    Attributes
    ----------
    model : {"none", "lookup", "direct"}
        "lookup": the surrogate database (its d range must cover the bed);
        "direct": trajdb.trajectory.DirectTrajectories.
    database : str [path]
        The lookup's database (relative paths from the repository root).
    method : str
        Integrator of "direct" and the reference of Algorithm 1's own
        integration error ("adaptive").
    """

    model: str = "none"
    database: str = "data/surrogate.nc"
    method: str = "adaptive"

    def __post_init__(self) -> None:
        if self.model not in _VALIDATION_MODELS:
            raise ValueError(f"validation.model = {self.model!r} is not known; allowed: {list(_VALIDATION_MODELS)}")
        if self.method not in ("adaptive", "newmark"):
            raise ValueError(f"validation.method = {self.method!r} is not known; allowed: ['adaptive', 'newmark']")


@dataclass(frozen=True)
class SaltationConfig:
    """A full Algorithm 1 setup (Table 5.1 and its variations), validated on construction.

    Attributes
    ----------
    name, description : str
    box : BoxConfig
    time : TimeConfig
    ustar : float [m s-1]
        Shear velocity, > 0 (Table 5.1: 0.5).
    z0 : float [m]
        Roughness length, > 0 (Table 5.1: 1e-3).
    physics : Physics
        rho_air, rho_sand, g, kappa, nu_air.
    initial : InitialConfig
    impact : ImpactModel
        Its ``diameters`` is the bed's distribution (also used by the wind).
    entrainment : FluxEntrainmentConfig
    sampling : SamplingConfig
    run : RunParams
    validation : ValidationConfig
    toml : str
        The effective setup as TOML text (provenance).
    source : str
    """

    name: str
    description: str
    box: BoxConfig
    time: TimeConfig
    ustar: float
    z0: float
    physics: Physics
    initial: InitialConfig
    impact: ImpactModel
    entrainment: FluxEntrainmentConfig
    sampling: SamplingConfig
    run: RunParams
    validation: ValidationConfig
    toml: str = ""
    source: str = "<mapping>"
    doc: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.sampling.z_max > self.box.lz:
            raise ValueError(f"sampling.z_max = {self.sampling.z_max!r} m is outside the allowed range "
                             f"(0, box.lz = {self.box.lz!r}] m")
        if self.sampling.t_start > self.time.t_final:
            raise ValueError(f"sampling.t_start = {self.sampling.t_start!r} s is outside the allowed range "
                             f"[0, time.t_final = {self.time.t_final!r}] s")
        if self.initial.z_max is not None and self.initial.z_max > self.box.lz:
            raise ValueError(f"initial.z_max = {self.initial.z_max!r} m is outside the allowed range "
                             f"(0, box.lz = {self.box.lz!r}] m")

    @property
    def bed(self):
        """The bed's diameter distribution."""
        return self.impact.diameters

    def flux_entrainment(self) -> FluxEntrainment:
        """The :class:`~trajdb.entrainment.FluxEntrainment` of this setup."""
        e = self.entrainment
        onset = None if e.onset == "none" else FluidOnset(relation=e.onset, physics=self.physics)
        return FluxEntrainment(P=e.P, phi0=e.phi0, dt_input=self.time.dt_input,
                               ejection=FluidEjection(e1=e.e1, theta=e.theta, phi=e.phi),
                               diameters=self.bed, onset=onset)

    def diameter_range(self) -> tuple[float, float]:
        """Smallest and largest diameter the bed can give [m]."""
        b = self.bed
        if isinstance(b, DiracDiameter):
            return b.d, b.d
        if isinstance(b, TruncatedNormalDiameter):
            return b.low, b.high
        if isinstance(b, HistogramDiameter):
            return float(b.edges[0]), float(b.edges[-1])
        raise ValueError(f"cannot tell the diameter range of {type(b).__name__}")  # pragma: no cover

    def diameters_used(self) -> list[tuple[str, float]]:
        """(field name, diameter) pairs bounding the bed, for coverage messages."""
        b = self.bed
        if isinstance(b, DiracDiameter):
            return [("impact.diameters.d", b.d)]
        if isinstance(b, TruncatedNormalDiameter):
            return [("impact.diameters.low", b.low), ("impact.diameters.high", b.high)]
        return [("impact.diameters.edges[0]", float(b.edges[0])), ("impact.diameters.edges[-1]", float(b.edges[-1]))]

    def replace(self, overrides: Mapping[str, Any]) -> "SaltationConfig":
        """A new setup with dotted-key overrides applied (validated again)."""
        return load_saltation_config(self.doc, overrides)


def _tuples(table, names):
    return {k: (tuple(v) if k in names and isinstance(v, list) else v) for k, v in table.items()}


def _from_mapping(doc: Mapping[str, Any], source: str) -> SaltationConfig:
    from trajdb.simulate.config import to_toml

    doc = copy.deepcopy(dict(doc))
    unknown = sorted(set(doc) - _SECTIONS)
    if unknown:
        raise ValueError(f"unknown section(s) {unknown} in a saltation setup; allowed: {sorted(_SECTIONS)}")
    setup = doc.get("setup", {})
    _check_keys("setup", setup, {"name", "algorithm", "description"})
    alg = setup.get("algorithm", "saltation")
    if alg != "saltation":
        raise ValueError(f"{source}: setup.algorithm = {alg!r}, but a 'saltation' setup is needed")
    name = str(setup.get("name", Path(source).stem if source != "<mapping>" else "saltation"))
    box_t = doc.get("box", {})
    _check_keys("box", box_t, {"lx", "ly", "lz"})
    time_t = doc.get("time", {})
    _check_keys("time", time_t, {"t_final", "dt", "dt_input"})
    flow_t = doc.get("flow", {})
    _check_keys("flow", flow_t, {"ustar", "z0"}, required=("ustar", "z0"))
    init_t = doc.get("initial", {})
    _check_keys("initial", init_t, {"n0", "z_max"})
    ent_t = doc.get("entrainment", {})
    _check_keys("entrainment", ent_t, {"P", "phi0", "z_ground", "e1", "theta", "phi", "onset"})
    samp_t = doc.get("sampling", {})
    _check_keys("sampling", samp_t, {"t_start", "n_samples", "n_slices", "z_max", "n_dbins", "steady_tolerance"})
    run_t = doc.get("run", {})
    _check_keys("run", run_t, {"max_particles", "ejecta_position", "flights", "max_corrector_passes"})
    val_t = doc.get("validation", {})
    _check_keys("validation", val_t, {"model", "database", "method"})
    if "impact" not in doc:
        raise ValueError("[impact] is required (dissipation and ejection models)")
    try:
        impact = impact_model_from_mapping(doc["impact"])
    except TypeError as exc:
        raise ValueError(f"impact: {exc}") from None
    cfg = SaltationConfig(
        name=name, description=str(setup.get("description", "")),
        box=BoxConfig(**box_t), time=TimeConfig(**time_t),
        ustar=_pos("flow.ustar", flow_t["ustar"], "m s-1"), z0=_pos("flow.z0", flow_t["z0"], "m"),
        physics=Physics.from_mapping(doc.get("physics", {})),
        initial=InitialConfig(**init_t), impact=impact,
        entrainment=FluxEntrainmentConfig(**_tuples(ent_t, ("e1", "theta", "phi"))),
        sampling=SamplingConfig(**samp_t), run=RunParams(**run_t), validation=ValidationConfig(**val_t),
        toml=to_toml(doc), source=source, doc=doc)
    return cfg


def load_saltation_config(config, overrides: Mapping[str, Any] | None = None) -> SaltationConfig:
    """Load and validate an Algorithm 1 setup.

    Parameters
    ----------
    config : str, Path, Mapping or SaltationConfig
        A TOML file (``pipelines/table51.toml``), a TOML-like mapping, or a loaded setup.
    overrides : mapping, optional
        Dotted keys set before validation, e.g. ``{"flow.ustar": 0.6}``.

    Returns
    -------
    SaltationConfig

    Raises
    ------
    ValueError
        On an unknown section, key or model name, or a value out of range
        (box sizes <= 0, dt <= 0, dt_input < dt, ...), naming the field, the
        value and the allowed range.
    """
    from trajdb.simulate.config import apply_overrides

    if isinstance(config, SaltationConfig):
        return config.replace(overrides) if overrides else config
    if isinstance(config, (str, Path)):
        path = Path(config)
        if not path.is_file():
            raise FileNotFoundError(f"setup file {str(path)!r} does not exist")
        try:
            doc = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{path}: {exc}") from None
        source = str(config)
    elif isinstance(config, Mapping):
        doc, source = dict(config), "<mapping>"
    else:
        raise TypeError(f"config must be a path, a mapping or a SaltationConfig, got {type(config).__name__}")
    if overrides:
        doc = apply_overrides(doc, overrides)
    return _from_mapping(doc, source)


def check_lookup_coverage(cfg: SaltationConfig, trajectory_model) -> None:
    """Raise ``ValueError`` when a database lookup cannot answer this setup's flights.

    Checked (only for models with ``ranges()``): u*, z0 and the bed's
    diameter range against the database's axes.
    """
    ranges_fn = getattr(trajectory_model, "ranges", None)
    if not callable(ranges_fn):
        return
    r = ranges_fn()
    where = repr(getattr(trajectory_model, "path", "") or type(trajectory_model).__name__)

    def check(name, value, units, axis):
        if axis not in r:
            return
        lo, hi = r[axis]
        span = 1e-9 * max(abs(lo), abs(hi), 1e-300)
        if value < lo - span or value > hi + span:
            rng_txt = f"= {lo!r}" if lo == hi else f"range [{lo!r}, {hi!r}]"
            raise ValueError(f"{name} = {value!r} {units} is outside the trajectory database {where} "
                             f"({axis} {rng_txt}); use a database that covers it or validation.model = 'direct'")

    check("flow.ustar", cfg.ustar, "m s-1", "ustar")
    check("flow.z0", cfg.z0, "m", "z0")
    for name, d in cfg.diameters_used():
        check(name, d, "m", "d")


# --------------------------------------------------------------------------
# Kernels (numba)
# --------------------------------------------------------------------------

# Columns of the particle table.
X, Y, Z, VX, VY, VZ, AX, AY, AZ, D, KD, FRAC, EID, TEJ = range(14)
NCOL = 14
# Columns of the impact buffer.
(I_X0, I_Y0, I_Z0, I_XI, I_YI, I_VX, I_VY, I_VZ, I_T, I_D, I_EID, I_TEJ, I_FRAC) = range(13)
NIMP = 13


@jit
def _init_acceleration(S, start, stop, ustar, z0, nu, kappa, g):
    """Set the acceleration columns of rows start..stop-1 from their state (Eq. 2.1)."""
    for i in range(start, stop):
        ax, ay, az = acceleration_kernel(S[i, Z], S[i, VX], S[i, VY], S[i, VZ], ustar, z0, S[i, KD],
                                         S[i, D], nu, kappa, g)
        S[i, AX] = ax
        S[i, AY] = ay
        S[i, AZ] = az


@jit
def _advance(S, n, dt, t0, ustar, z0, nu, kappa, g, lx, ly, lz, imp):
    """Predictor + impact detection for rows 0..n-1 of S, compacted in place.

    Each row is stepped by ``FRAC * dt`` (it starts at t0 + (1 - FRAC) dt).
    Rows that reach z <= 0 are written to ``imp`` (crossing state, position
    before the step, impact time) and removed; rows above ``lz`` are removed.
    Returns (n_alive, n_impacts, n_escaped_top).
    """
    j = 0
    nimp = 0
    ntop = 0
    for i in range(n):
        x = S[i, X]
        y = S[i, Y]
        z = S[i, Z]
        vx = S[i, VX]
        vy = S[i, VY]
        vz = S[i, VZ]
        ax = S[i, AX]
        ay = S[i, AY]
        az = S[i, AZ]
        d = S[i, D]
        kd = S[i, KD]
        frac = S[i, FRAC]
        h = frac * dt
        x1, y1, z1, vx1, vy1, vz1, ax1, ay1, az1 = newmark_step(
            x, y, z, vx, vy, vz, ax, ay, az, h, d, ustar, z0, kd, nu, kappa, g)
        if z1 <= 0.0:
            s, xi, yi, vxi, vyi, vzi = impact_in_step(
                x, y, z, vx, vy, vz, ax, ay, az, x1, y1, vx1, vy1, z1, vz1, h,
                d, ustar, z0, kd, nu, kappa, g)
            imp[nimp, I_X0] = x
            imp[nimp, I_Y0] = y
            imp[nimp, I_Z0] = z
            imp[nimp, I_XI] = xi % lx
            imp[nimp, I_YI] = yi % ly
            imp[nimp, I_VX] = vxi
            imp[nimp, I_VY] = vyi
            imp[nimp, I_VZ] = vzi
            imp[nimp, I_T] = t0 + (1.0 - frac) * dt + s * h
            imp[nimp, I_D] = d
            imp[nimp, I_EID] = S[i, EID]
            imp[nimp, I_TEJ] = S[i, TEJ]
            imp[nimp, I_FRAC] = frac
            nimp += 1
        elif z1 > lz:
            ntop += 1
        else:
            S[j, X] = x1 % lx
            S[j, Y] = y1 % ly
            S[j, Z] = z1
            S[j, VX] = vx1
            S[j, VY] = vy1
            S[j, VZ] = vz1
            S[j, AX] = ax1
            S[j, AY] = ay1
            S[j, AZ] = az1
            S[j, D] = d
            S[j, KD] = kd
            S[j, FRAC] = 1.0
            S[j, EID] = S[i, EID]
            S[j, TEJ] = S[i, TEJ]
            j += 1
    return j, nimp, ntop


@jit
def _totals(S, n, rho_s, g, z_ground):
    """Kinetic and potential energy [J] of rows 0..n-1 and grain volume below z_ground [m3]."""
    ke = 0.0
    pe = 0.0
    vol = 0.0
    c = rho_s * math.pi / 6.0
    for i in range(n):
        d = S[i, D]
        v3 = d * d * d
        m = c * v3
        ke += 0.5 * m * (S[i, VX] ** 2 + S[i, VY] ** 2 + S[i, VZ] ** 2)
        pe += m * g * S[i, Z]
        if S[i, Z] < z_ground:
            vol += math.pi / 6.0 * v3
    return ke, pe, vol


@jit
def _ground_volume(S, n, z_ground):
    vol = 0.0
    for i in range(n):
        if S[i, Z] < z_ground:
            d = S[i, D]
            vol += math.pi / 6.0 * d * d * d
    return vol


# accumulator columns
_A_N, _A_VOL, _A_VX, _A_VX2, _A_VY, _A_VY2, _A_VZ, _A_VZ2, _A_SP, _A_SP2, _A_D, _A_D2 = range(12)
_NACC = 12


@jit
def _sample(S, n, z_max, n_slices, acc, d_lo, d_hi, accd):
    """Add the grains below z_max to the slice accumulators (one sample)."""
    dz = z_max / n_slices
    nb = accd.shape[1]
    for i in range(n):
        z = S[i, Z]
        if z >= z_max or z < 0.0:
            continue
        k = int(z / dz)
        if k >= n_slices:
            k = n_slices - 1
        d = S[i, D]
        vx = S[i, VX]
        vy = S[i, VY]
        vz = S[i, VZ]
        sp = math.sqrt(vx * vx + vy * vy + vz * vz)
        vol = math.pi / 6.0 * d * d * d
        acc[k, _A_N] += 1.0
        acc[k, _A_VOL] += vol
        acc[k, _A_VX] += vx
        acc[k, _A_VX2] += vx * vx
        acc[k, _A_VY] += vy
        acc[k, _A_VY2] += vy * vy
        acc[k, _A_VZ] += vz
        acc[k, _A_VZ2] += vz * vz
        acc[k, _A_SP] += sp
        acc[k, _A_SP2] += sp * sp
        acc[k, _A_D] += d
        acc[k, _A_D2] += d * d
        if d_hi > d_lo:
            b = int((d - d_lo) / (d_hi - d_lo) * nb)
            if b < 0:
                b = 0
            if b >= nb:
                b = nb - 1
        else:
            b = 0
        accd[k, b] += vol


# --------------------------------------------------------------------------
# The simulation
# --------------------------------------------------------------------------

_RECORDS = {
    "n_airborne": ("1", "number of airborne grains", np.int64),
    "kinetic_energy": ("J", "kinetic energy of the airborne grains", np.float64),
    "potential_energy": ("J", "potential energy of the airborne grains (m g z)", np.float64),
    "n_wind": ("1", "grains entrained by the wind in the step (Eq. 3.5)", np.int64),
    "n_ejected": ("1", "grains entrained by impacts in the step (ejecta, rebounds excluded)", np.int64),
    "n_impacts": ("1", "grain-bed impacts in the step", np.int64),
    "n_rebounds": ("1", "impacts whose impactor rebounds", np.int64),
    "n_escaped_top": ("1", "grains leaving through the lid z = Lz in the step", np.int64),
    "n_in": ("1", "grains entering the flow in the step (wind + ejecta)", np.int64),
    "n_out": ("1", "grains leaving the flow in the step (stopped on the bed + escaped)", np.int64),
    "phi_ground": ("1", "volume concentration within z_ground of the bed", np.float64),
}

_FLIGHT_FIELDS = ("e1", "theta1", "phi1", "d", "z1", "t1", "kind", "e0", "theta0", "phi0", "t_flight")
_KINDS = {"wind": 0, "rebound": 1, "ejecta": 2}


class ParticleCapExceeded(RuntimeError):
    """Raised internally when the airborne count passes ``run.max_particles``."""


class SaltationSimulation:
    """The state of one Algorithm 1 run; step it with :meth:`step`, or use :func:`run_saltation`.

    Parameters
    ----------
    cfg : SaltationConfig
    rng : numpy.random.Generator
        The only source of randomness.
    max_particles : int, optional
        Overrides ``cfg.run.max_particles``.
    """

    def __init__(self, cfg: SaltationConfig, rng: np.random.Generator, max_particles: int | None = None):
        self.cfg = cfg
        self.rng = check_rng(rng)
        self.max_particles = int(max_particles if max_particles is not None else cfg.run.max_particles)
        ph = cfg.physics
        self._p = (float(cfg.ustar), float(cfg.z0), ph.nu_air, ph.kappa, ph.g)
        self.entrainment = cfg.flux_entrainment()
        self.n_steps = cfg.time.n_steps
        self.dt = cfg.time.dt
        s = cfg.sampling
        t_s = np.linspace(s.t_start, cfg.time.t_final, s.n_samples)
        self.sample_steps = np.unique(np.clip(np.round(t_s / self.dt).astype(np.int64), 0, self.n_steps))
        self.d_lo, self.d_hi = cfg.diameter_range()
        self.n_dbins = s.n_dbins if self.d_hi > self.d_lo else 1
        self.step_index = 0
        self.k_input = 0
        self.n = 0
        self.S = np.zeros((1024, NCOL))
        self.records = {k: np.zeros(self.n_steps + 1, dtype=v[2]) for k, v in _RECORDS.items()}
        self.acc = np.zeros((s.n_slices, _NACC))
        self.accd = np.zeros((s.n_slices, self.n_dbins))
        self.n_sampled = 0
        self.flights: dict[str, list] = {k: [] for k in _FLIGHT_FIELDS}
        self.ejections: dict[str, list] = {k: [] for k in ("e1", "theta1", "phi1", "d", "z1", "t1", "kind")}
        self.n_ejections = 0
        self.stop_reason = "completed"
        self.dropped = 0
        self._init_grains()
        self._record(0, {})

    # -- state ---------------------------------------------------------------
    def _grow(self, need):
        if need > self.S.shape[0]:
            new = np.zeros((max(need, 2 * self.S.shape[0]), NCOL))
            new[: self.n] = self.S[: self.n]
            self.S = new

    def _rows(self, x, y, z, vx, vy, vz, d, frac, eid, tej):
        k = np.size(x)
        R = np.empty((k, NCOL))
        R[:, X], R[:, Y], R[:, Z] = x, y, z
        R[:, VX], R[:, VY], R[:, VZ] = vx, vy, vz
        R[:, D] = d
        R[:, KD] = 3.0 * self.cfg.physics.rho_air / (4.0 * self.cfg.physics.rho_sand * np.asarray(d))
        R[:, FRAC] = frac
        R[:, EID] = eid
        R[:, TEJ] = tej
        _init_acceleration(R, 0, k, *self._p)
        return R

    def _append(self, R):
        k = R.shape[0]
        self._grow(self.n + k)
        self.S[self.n: self.n + k] = R
        self.n += k

    def _new_ejections(self, e1, theta1, phi1, d, z1, t1, kind):
        k = np.size(e1)
        if not self.cfg.run.flights or k == 0:
            return np.full(k, -1.0)
        eid = np.arange(self.n_ejections, self.n_ejections + k, dtype=float)
        for name, v in (("e1", e1), ("theta1", theta1), ("phi1", phi1), ("d", d), ("z1", z1), ("t1", t1),
                        ("kind", kind)):
            self.ejections[name].append(np.broadcast_to(np.asarray(v, dtype=float), (k,)).copy())
        self.n_ejections += k
        return eid

    def _init_grains(self):
        cfg = self.cfg
        n0 = cfg.initial.n0
        zmax = cfg.initial.z_max if cfg.initial.z_max is not None else cfg.box.lz
        x = self.rng.uniform(0.0, cfg.box.lx, n0)
        y = self.rng.uniform(0.0, cfg.box.ly, n0)
        z = zmax * (1.0 - self.rng.random(n0))  # in (0, zmax]
        d = np.asarray(cfg.bed.sample(n0, self.rng), float)
        zero = np.zeros(n0)
        self._append(self._rows(x, y, z, zero, zero, zero, d, 1.0, -1.0, 0.0))

    # -- one step ------------------------------------------------------------
    def step(self) -> None:
        """Advance by one time step: input, predictor, impact, corrector (Algorithm 1, lines 8-31)."""
        cfg = self.cfg
        dt = self.dt
        k = self.step_index
        t0 = k * dt
        lx, ly, lz = cfg.box.lx, cfg.box.ly, cfg.box.lz
        rec = {"n_wind": 0, "n_ejected": 0, "n_impacts": 0, "n_rebounds": 0, "n_escaped_top": 0}
        # input step (lines 9-15): an input time falls within [t0, t0 + dt)
        zg = cfg.entrainment.z_ground
        phi_ground = _ground_volume(self.S, self.n, zg) / (lx * ly * zg)
        while self.k_input * cfg.time.dt_input < t0 + dt * (1.0 - 1e-9):
            self.k_input += 1
            ej = self.entrainment.entrain(phi_ground, lx, ly, self.rng, ustar=cfg.ustar)
            m = len(ej)
            if m:
                vx, vy, vz = ejection_velocity(ej.e1, ej.theta1, ej.phi1, particle_mass(ej.d, cfg.physics))
                eid = self._new_ejections(ej.e1, ej.theta1, ej.phi1, ej.d, 0.0, t0, _KINDS["wind"])
                self._append(self._rows(ej.x, ej.y, np.zeros(m), vx, vy, vz, ej.d, 1.0, eid, t0))
                rec["n_wind"] += m
        # predictor + impact detection (lines 16-26)
        imp = np.empty((self.n, NIMP))
        self.n, nimp, ntop = _advance(self.S, self.n, dt, t0, *self._p, lx, ly, lz, imp)
        rec["n_escaped_top"] += ntop
        imp = imp[:nimp]
        # impact + corrector (lines 18-29), repeated for grains that land again within the step
        passes = 0
        while imp.shape[0]:
            passes += 1
            new = self._impacts(imp, t0, rec)
            if new is None or new.shape[0] == 0:
                break
            if passes > cfg.run.max_corrector_passes:
                self.dropped += new.shape[0]
                logger.warning("step %d: %d grains still landing after %d corrector passes; dropped",
                               k, new.shape[0], passes)
                rec["n_escaped_top"] += new.shape[0]
                break
            buf = np.empty((new.shape[0], NIMP))
            nalive, nimp, ntop = _advance(new, new.shape[0], dt, t0, *self._p, lx, ly, lz, buf)
            rec["n_escaped_top"] += ntop
            self._append(new[:nalive])
            imp = buf[:nimp]
        self.step_index = k + 1
        rec["phi_ground"] = np.nan
        self._record(k + 1, rec)
        if self.step_index in self._sample_set:
            self._take_sample()
        if self.n > self.max_particles:
            raise ParticleCapExceeded(
                f"{self.n} airborne grains at t = {self.step_index * dt:.4g} s exceed the particle cap "
                f"max_particles = {self.max_particles}: the setup grows without reaching a steady state "
                f"(raise run.max_particles, or shorten time.t_final, to go on)")

    @property
    def _sample_set(self):
        s = getattr(self, "_sset", None)
        if s is None:
            s = self._sset = set(int(v) for v in self.sample_steps)
        return s

    def _impacts(self, imp, t0, rec):
        cfg = self.cfg
        d0 = imp[:, I_D]
        m0 = particle_mass(d0, cfg.physics)
        e0, th0, ph0 = impact_state(imp[:, I_VX], imp[:, I_VY], imp[:, I_VZ], m0)
        th0 = np.minimum(th0, 90.0)
        rec["n_impacts"] += imp.shape[0]
        if cfg.run.flights:
            eid = imp[:, I_EID].astype(np.int64)
            ok = eid >= 0
            if ok.any():
                self.flights["e0"].append(e0[ok])
                self.flights["theta0"].append(th0[ok])
                self.flights["phi0"].append(ph0[ok])
                self.flights["t_flight"].append(imp[ok, I_T] - imp[ok, I_TEJ])
                self.flights["e1"].append(eid[ok])  # replaced by the ejection's fields on output
        res = cfg.impact.impact(e0, th0, ph0, self.rng, d0=d0)
        m = len(res)
        if m == 0:
            return None
        p = res.parent
        nreb = int(res.is_rebound.sum())
        rec["n_rebounds"] += nreb
        rec["n_ejected"] += m - nreb
        vx, vy, vz = ejection_velocity(res.e1, res.theta1, res.phi1, particle_mass(res.d, cfg.physics))
        if cfg.run.ejecta_position == "before_step":
            x, y, z = imp[p, I_X0], imp[p, I_Y0], imp[p, I_Z0]
            # a grain from a corrector pass with FRAC < 1 started at t0 + (1 - FRAC) dt
            t1 = t0 + (1.0 - imp[p, I_FRAC]) * self.dt
            frac = imp[p, I_FRAC]
        else:
            x, y, z = imp[p, I_XI], imp[p, I_YI], np.zeros(m)
            t1 = imp[p, I_T]
            frac = np.maximum((t0 + self.dt - t1) / self.dt, 1e-9)
        kind = np.where(res.is_rebound, _KINDS["rebound"], _KINDS["ejecta"])
        eid = self._new_ejections(res.e1, res.theta1, res.phi1, res.d, z, t1, kind)
        return self._rows(x, y, z, vx, vy, vz, res.d, frac, eid, t1)

    def _record(self, k, rec):
        cfg = self.cfg
        zg = cfg.entrainment.z_ground
        ke, pe, vol = _totals(self.S, self.n, cfg.physics.rho_sand, cfg.physics.g, zg)
        r = self.records
        r["n_airborne"][k] = self.n
        r["kinetic_energy"][k] = ke
        r["potential_energy"][k] = pe
        r["phi_ground"][k] = vol / (cfg.box.lx * cfg.box.ly * zg)
        for name in ("n_wind", "n_ejected", "n_impacts", "n_rebounds", "n_escaped_top"):
            r[name][k] = rec.get(name, 0)
        r["n_in"][k] = rec.get("n_wind", 0) + rec.get("n_ejected", 0)
        r["n_out"][k] = rec.get("n_impacts", 0) - rec.get("n_rebounds", 0) + rec.get("n_escaped_top", 0)

    def _take_sample(self):
        s = self.cfg.sampling
        _sample(self.S, self.n, s.z_max, s.n_slices, self.acc, self.d_lo, self.d_hi, self.accd)
        self.n_sampled += 1

    # -- checkpoints ---------------------------------------------------------
    def state_dict(self) -> dict:
        """Everything needed to go on exactly where this run is."""
        return {
            "version": CHECKPOINT_VERSION, "toml": self.cfg.toml, "step_index": self.step_index,
            "k_input": self.k_input, "S": self.S[: self.n].copy(), "records": self.records,
            "acc": self.acc, "accd": self.accd, "n_sampled": self.n_sampled,
            "flights": {k: list(v) for k, v in self.flights.items()},
            "ejections": {k: list(v) for k, v in self.ejections.items()},
            "n_ejections": self.n_ejections, "rng_state": self.rng.bit_generator.state,
            "dropped": self.dropped, "max_particles": self.max_particles,
        }

    def load_state(self, st: dict) -> None:
        """Restore a :meth:`state_dict` (same setup only)."""
        if st.get("version") != CHECKPOINT_VERSION:
            raise ValueError(f"checkpoint version {st.get('version')!r}; this trajdb reads {CHECKPOINT_VERSION}")
        if st["toml"] != self.cfg.toml:
            raise ValueError("the checkpoint was written by a different setup; use the setup it was made with")
        self.step_index = int(st["step_index"])
        self.k_input = int(st["k_input"])
        self.n = st["S"].shape[0]
        self.S = np.zeros((max(1024, 2 * self.n), NCOL))
        self.S[: self.n] = st["S"]
        self.records = st["records"]
        self.acc = st["acc"]
        self.accd = st["accd"]
        self.n_sampled = int(st["n_sampled"])
        self.flights = {k: list(v) for k, v in st["flights"].items()}
        self.ejections = {k: list(v) for k, v in st["ejections"].items()}
        self.n_ejections = int(st["n_ejections"])
        self.rng.bit_generator.state = st["rng_state"]
        self.dropped = int(st["dropped"])

    def save_checkpoint(self, path, seed) -> Path:
        """Write the state to ``path`` atomically (temporary name + ``os.replace``)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        st = self.state_dict()
        st["seed"] = seed
        tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
        try:
            with open(tmp, "wb") as fh:
                pickle.dump(st, fh, protocol=pickle.HIGHEST_PROTOCOL)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, path)
        finally:
            if tmp.exists():
                tmp.unlink()
        logger.info("checkpoint at t = %.4g s written to %s", self.step_index * self.dt, path)
        return path

    # -- output --------------------------------------------------------------
    def flights_table(self) -> dict[str, np.ndarray]:
        """Every recorded ejection -> impact pair (the validation path's input)."""
        if not self.flights["e0"]:
            return {k: np.empty(0) for k in _FLIGHT_FIELDS}
        eid = np.concatenate(self.flights["e1"]).astype(np.int64)
        ej = {k: np.concatenate(v) for k, v in self.ejections.items()}
        out = {k: ej[k][eid] for k in ("e1", "theta1", "phi1", "d", "z1", "t1", "kind")}
        for k in ("e0", "theta0", "phi0", "t_flight"):
            out[k] = np.concatenate(self.flights[k])
        return out

    def dataset(self) -> xr.Dataset:
        """Records, profiles, flights and the summary numbers as an ``xarray.Dataset``."""
        cfg = self.cfg
        s = cfg.sampling
        nt = self.step_index + 1
        time = np.arange(nt) * self.dt
        data = {}
        for k, (u, ln, _) in _RECORDS.items():
            data[k] = ("time", self.records[k][:nt], {"units": u, "long_name": ln})
        dz = s.z_max / s.n_slices
        z = (np.arange(s.n_slices) + 0.5) * dz
        a = self.acc
        ns = max(self.n_sampled, 1)
        cnt = a[:, _A_N]
        with np.errstate(invalid="ignore", divide="ignore"):
            def mean_std(c1, c2):
                m = a[:, c1] / cnt
                v = np.maximum(a[:, c2] / cnt - m * m, 0.0)
                return m, np.sqrt(v)

            conc = a[:, _A_VOL] / (ns * cfg.box.lx * cfg.box.ly * dz)
            prof = {}
            for name, c1, c2, u, ln in (("vx", _A_VX, _A_VX2, "m s-1", "grain velocity along the wind"),
                                        ("vy", _A_VY, _A_VY2, "m s-1", "grain velocity across the wind"),
                                        ("vz", _A_VZ, _A_VZ2, "m s-1", "vertical grain velocity"),
                                        ("speed", _A_SP, _A_SP2, "m s-1", "grain speed |v|"),
                                        ("d", _A_D, _A_D2, "m", "grain diameter")):
                m, sd = mean_std(c1, c2)
                prof[f"{name}_mean"] = (m, u, f"mean {ln}")
                prof[f"{name}_std"] = (sd, u, f"standard deviation of {ln}")
        if self.n_sampled == 0:
            conc = np.full(s.n_slices, np.nan)
        q = cfg.physics.rho_sand * conc * np.nan_to_num(prof["vx_mean"][0])
        data["concentration"] = ("z", conc, {"units": "1", "long_name": "grain volume concentration phi(z)"})
        data["mass_flux"] = ("z", q, {"units": "kg m-2 s-1",
                                      "long_name": "horizontal mass flux q(z) = rho_s phi(z) mean(vx)(z)"})
        for k, (v, u, ln) in prof.items():
            data[k] = ("z", v, {"units": u, "long_name": ln})
        data["n_grains_sampled"] = ("z", cnt.astype(np.int64), {"units": "1",
                                                                "long_name": "grains counted over all samples"})
        data["wind_speed"] = ("z", wind_speed(z, cfg.ustar, cfg.z0, cfg.physics),
                              {"units": "m s-1", "long_name": "log-law wind speed U(z), Eq. (1.13)"})
        db_edges = np.linspace(self.d_lo, self.d_hi, self.n_dbins + 1)
        conc_d = self.accd / (ns * cfg.box.lx * cfg.box.ly * dz)
        data["concentration_by_d"] = (("z", "d_bin"), conc_d,
                                      {"units": "1", "long_name": "volume concentration per diameter interval"})
        coords = {
            "time": ("time", time, {"units": "s", "long_name": "simulated time"}),
            "z": ("z", z, {"units": "m", "long_name": "height of the slice centre above the bed",
                           "positive": "up"}),
            "z_bounds": (("z", "nv"), np.stack([z - dz / 2, z + dz / 2], axis=1), {"units": "m"}),
            "d_bin": ("d_bin", 0.5 * (db_edges[1:] + db_edges[:-1]), {"units": "m",
                                                                      "long_name": "diameter interval centre"}),
        }
        if cfg.run.flights:
            fl = self.flights_table()
            fmeta = {"e1": ("J", "ejection energy"), "theta1": ("degree", "ejection angle from the vertical"),
                     "phi1": ("degree", "ejection angle from the wind"), "d": ("m", "grain diameter"),
                     "z1": ("m", "ejection height"), "t1": ("s", "ejection time"),
                     "kind": ("1", "0 wind-entrained, 1 rebound, 2 ejected by an impact"),
                     "e0": ("J", "impact energy, Eq. (2.4)"), "theta0": ("degree", "impact angle from the vertical"),
                     "phi0": ("degree", "impact angle from the wind"), "t_flight": ("s", "flight time")}
            for k in _FLIGHT_FIELDS:
                v = fl[k].astype(np.int8) if k == "kind" else fl[k]
                data[f"flight_{k}"] = ("flight", v, {"units": fmeta[k][0], "long_name": fmeta[k][1]})
        ds = xr.Dataset(data, coords=coords)
        Q = float(np.nansum(q) * dz) if self.n_sampled else float("nan")
        h = saltation_height(q, dz) if self.n_sampled else float("nan")
        ds.attrs.update({
            "Q": Q, "Q_units": "kg m-1 s-1",
            "saltation_height": h, "saltation_height_units": "m",
            "steady_state": int(self.is_steady()),
            "stop_reason": self.stop_reason,
            "n_samples_taken": self.n_sampled,
            "grains_dropped": self.dropped,
            "algorithm": "Algorithm 1 (saltation in a periodic box), reference thesis §3.1",
            "integrator": "explicit Newmark beta=0 gamma=1/2, fixed dt; impact at the Hermite crossing of z=0",
            "dt_s": self.dt, "ejecta_position": cfg.run.ejecta_position,
            "setup_name": cfg.name, "setup_toml": cfg.toml,
        })
        for k, v in cfg.physics.as_dict().items():
            ds.attrs[f"physics_{k}"] = v
        return ds

    def is_steady(self) -> bool:
        """Mean airborne count of the two halves of the sampling window within ``steady_tolerance``."""
        s = self.cfg.sampling
        if self.stop_reason != "completed":
            return False
        k0 = int(round(s.t_start / self.dt))
        n = self.records["n_airborne"][k0: self.step_index + 1].astype(float)
        if n.size < 4:
            return False
        a, b = np.array_split(n, 2)
        ref = max(0.5 * (a.mean() + b.mean()), 1.0)
        return bool(abs(a.mean() - b.mean()) / ref <= s.steady_tolerance and b.mean() > 0)


def saltation_height(q, dz: float) -> float:
    """Height below which half of the flux flows [m], q piecewise constant over slices of width dz.

    Parameters
    ----------
    q : array [kg m-2 s-1]
        Mass flux of each slice, from the bed up.
    dz : float [m]
        Slice width.
    """
    q = np.nan_to_num(np.asarray(q, float))
    cum = np.concatenate([[0.0], np.cumsum(q) * dz])
    total = cum[-1]
    if not total > 0:
        return float("nan")
    half = 0.5 * total
    k = int(np.searchsorted(cum, half))
    k = min(max(k, 1), len(cum) - 1)
    frac = (half - cum[k - 1]) / (cum[k] - cum[k - 1]) if cum[k] > cum[k - 1] else 0.0
    return float((k - 1 + frac) * dz)


# --------------------------------------------------------------------------
# The public runner
# --------------------------------------------------------------------------

def _load_checkpoint(path, seed):
    with open(path, "rb") as fh:
        st = pickle.load(fh)
    if st.get("seed") != seed:
        raise ValueError(f"checkpoint {str(path)!r} was written with seed {st.get('seed')!r}, not {seed!r}")
    return st


def run_saltation(config, seed: int = 0, out=None, checkpoint=None, checkpoint_every: float | None = None,
                  progress: bool = True, max_particles: int | None = None, overrides=None,
                  stop_after_steps: int | None = None) -> xr.Dataset | None:
    """Run Algorithm 1 for a setup and return (and optionally write) its Dataset.

    Parameters
    ----------
    config : str, Path, Mapping or SaltationConfig
        The setup (``pipelines/table51.toml``).
    seed : int
        Root seed of ``numpy.random.default_rng``; kept in the output attrs.
    out : str or Path, optional
        NetCDF file to write (atomically, with provenance).
    checkpoint : str or Path, optional
        Checkpoint file.  If it exists the run restarts from it (same setup
        and seed required) and ends where an unbroken run ends.
    checkpoint_every : float, optional [s of wall-clock time]
        Write the checkpoint this often (and at the end).  Needs ``checkpoint``.
    progress : bool
        Show a tqdm progress bar in simulated time.
    max_particles : int, optional
        Particle cap (default ``run.max_particles`` of the setup): the run
        stops with ``stop_reason = "particle_cap"``, a logged warning and
        ``steady_state = 0``.
    overrides : mapping, optional
        Dotted-key overrides of the setup.
    stop_after_steps : int, optional
        Stop after this many steps in total (as a killed run would), writing
        the checkpoint, and return None: for chunked jobs and restart tests.

    Returns
    -------
    xarray.Dataset or None
        Per-step records over ``time``, profiles over ``z`` (``concentration``
        [1], ``mass_flux`` [kg m-2 s-1], velocity and diameter statistics,
        ``wind_speed``), flights over ``flight``; attrs ``Q`` [kg m-1 s-1],
        ``saltation_height`` [m], ``steady_state`` (1/0), ``seed``,
        ``setup_toml``.  None when stopped by ``stop_after_steps``.
    """
    from tqdm.auto import tqdm

    cfg = load_saltation_config(config, overrides)
    if checkpoint_every is not None:
        if checkpoint is None:
            raise ValueError("checkpoint_every needs a checkpoint file")
        checkpoint_every = check_scalar("checkpoint_every", checkpoint_every, 0.0, math.inf, units="s")
    if max_particles is not None:
        max_particles = _int("max_particles", max_particles, 1, 1e10)
    seed = int(seed)
    if cfg.validation.model == "lookup":  # fail before anything runs
        from trajdb.simulate.saltation_validation import build_trajectory_model

        check_lookup_coverage(cfg, build_trajectory_model(cfg.validation))
    sim = SaltationSimulation(cfg, np.random.default_rng(seed), max_particles=max_particles)
    if checkpoint is not None and Path(checkpoint).exists():
        sim.load_state(_load_checkpoint(checkpoint, seed))
        if max_particles is not None:
            sim.max_particles = max_particles
        logger.info("restarting %s from %s at t = %.4g s", cfg.name, checkpoint, sim.step_index * sim.dt)
    t_wall0 = _time.perf_counter()
    last_ckpt = t_wall0
    particle_steps = 0
    logger.info("Algorithm 1 run %s: %d steps of %g s, seed %d", cfg.name, sim.n_steps, sim.dt, seed)
    bar = tqdm(total=cfg.time.t_final, initial=sim.step_index * sim.dt, unit="s", desc=f"saltation {cfg.name}",
               disable=not progress, bar_format="{l_bar}{bar}| {n:.3f}/{total:.3f} s [{elapsed}<{remaining}]")
    pending = 0
    try:
        while sim.step_index < sim.n_steps:
            particle_steps += sim.n
            try:
                sim.step()
            except ParticleCapExceeded as exc:
                sim.stop_reason = "particle_cap"
                logger.warning("%s", exc)
                break
            pending += 1
            if pending >= 25:
                bar.update(pending * sim.dt)
                bar.set_postfix(N=sim.n, refresh=False)
                pending = 0
            if stop_after_steps is not None and sim.step_index >= stop_after_steps:
                if checkpoint is not None:
                    sim.save_checkpoint(checkpoint, seed)
                return None
            if checkpoint_every is not None and _time.perf_counter() - last_ckpt >= checkpoint_every:
                sim.save_checkpoint(checkpoint, seed)
                last_ckpt = _time.perf_counter()
    finally:
        bar.update(pending * sim.dt)
        bar.close()
    wall = _time.perf_counter() - t_wall0
    if checkpoint is not None:
        sim.save_checkpoint(checkpoint, seed)
    ds = sim.dataset()
    ds.attrs["seed"] = seed
    ds.attrs["wall_time_s"] = wall
    ds.attrs["particle_steps"] = particle_steps
    if sim.stop_reason != "completed":
        logger.warning("%s stopped early (%s) at t = %.4g s", cfg.name, sim.stop_reason, sim.step_index * sim.dt)
    logger.info("%s done: Q = %.4g kg/m/s, saltation height = %.4g m, steady = %d, %.3g s wall",
                cfg.name, ds.attrs["Q"], ds.attrs["saltation_height"], ds.attrs["steady_state"], wall)
    if out is not None:
        from trajdb.io import write_netcdf

        keep = {k: ds.attrs[k] for k in ("Q", "saltation_height", "steady_state", "seed", "setup_toml")}
        write_netcdf(ds, out, title=f"trajdb Algorithm 1 saltation run: {cfg.name}",
                     extra_attrs={**keep, "setup_source": cfg.source})
    return ds


# --------------------------------------------------------------------------
# Sweeps: cases that change one thing of a base setup (Figs. 5.5-5.17)
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class SaltationSweep:
    """A sweep file (``pipelines/sweeps_saltation/*.toml``): labelled overrides of a base setup.

    Attributes
    ----------
    name, figure, description : str
    base : SaltationConfig
    cases : tuple of (label, overrides, SaltationConfig)
        Every case validated on loading.
    source : str
    """

    name: str
    figure: str
    description: str
    base: SaltationConfig
    cases: tuple
    source: str


def load_saltation_sweep(path, overrides: Mapping[str, Any] | None = None) -> SaltationSweep:
    """Read and validate a sweep file.

    Layout::

        [sweep]
        name = "fig5_06"
        figure = "5.6"
        base = "../table51.toml"      # relative to this file
        description = "..."
        [[case]]
        label = "alpha in [0.0, 0.5]"
        set = { "impact.dissipation.alpha_inf" = 0.0, "impact.dissipation.alpha_sup" = 0.5 }

    ``overrides`` apply to every case (``{"time.t_final": 1.5}`` for a quick run).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"sweep file {str(path)!r} does not exist")
    doc = tomllib.loads(path.read_text())
    _check_keys("sweep file", doc, {"sweep", "case"}, required=("sweep", "case"))
    sw = doc["sweep"]
    _check_keys("sweep", sw, {"name", "figure", "base", "description"}, required=("base",))
    base_path = (path.parent / sw["base"]).resolve()
    base = load_saltation_config(base_path, overrides)
    cases = []
    for i, c in enumerate(doc["case"]):
        _check_keys(f"case[{i}]", c, {"label", "set"}, required=("label",))
        over = dict(c.get("set", {}))
        cfg = load_saltation_config(base_path, {**over, **dict(overrides or {})}) if over else base
        cases.append((str(c["label"]), over, cfg))
    return SaltationSweep(name=str(sw.get("name", path.stem)), figure=str(sw.get("figure", "")),
                          description=str(sw.get("description", "")), base=base, cases=tuple(cases),
                          source=str(path))


def run_saltation_sweep(sweep, seed: int = 0, outdir=None, progress: bool = True,
                        overrides: Mapping[str, Any] | None = None, **kwargs) -> list[tuple[str, xr.Dataset]]:
    """Run every case of a sweep (same seed for each); returns (label, Dataset) pairs.

    With ``outdir`` each case is written to ``outdir/<sweep name>_<i>.nc``.
    """
    sw = sweep if isinstance(sweep, SaltationSweep) else load_saltation_sweep(sweep, overrides)
    out = []
    for i, (label, _, cfg) in enumerate(sw.cases):
        target = None if outdir is None else Path(outdir) / f"{sw.name}_{i}.nc"
        ds = run_saltation(cfg, seed=seed, out=target, progress=progress, **kwargs)
        ds.attrs["case_label"] = label
        out.append((label, ds))
    return out
