"""``integrate``: the public face of the trajectory kernels.

A grain leaves the flat bed (z = 0, at the origin) with kinetic energy e1 and
direction (theta1, phi1) and flies under Eq. (2.1) (Clift-Gauvin drag in a
log-law wind, gravity) until it reaches the bed again.  :func:`integrate`
returns its impact state as an :class:`xarray.Dataset`; the trajectory
database and the lookup use the same variable names.
"""

from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass
from typing import Any, Protocol, runtime_checkable

import numba
import numpy as np
import xarray as xr

from trajdb.integrators import adaptive as _ad
from trajdb.integrators import newmark as _nm
from trajdb.integrators.newmark import THESIS_RULE, TimeStepRule
from trajdb.kinematics import ejection_velocity, impact_state
from trajdb.checks import check_array
from trajdb.impact.kernels import rng_pointers
from trajdb.integrators.newmark_turb import newmark_batch_turb, newmark_batch_turb_streams
from trajdb.params import Params, check_plausible, choice, integer, number, part, plausible_range
from trajdb.physics import DEFAULT_PHYSICS, Physics, drag_prefactor, particle_mass
from trajdb.turbulence import check_turbulence
from trajdb.wind import LOG_LAW, LogLawWind, TabulatedWind

__all__ = [
    "integrate",
    "integrate_state",
    "Integrator",
    "METHODS",
    "STATUS_LANDED",
    "STATUS_NOT_LANDED",
    "STATUS_STEP_FAILURE",
    "VARIABLE_ATTRS",
    "check_inputs",
    "TrajectoryModel",
    "DirectTrajectories",
]

log = logging.getLogger(__name__)

METHODS = ("newmark", "adaptive")

STATUS_LANDED = 0
STATUS_NOT_LANDED = 1
STATUS_STEP_FAILURE = 2
#: A flight that ended but is not physically one: a non-finite result, or (Newmark) fewer than
#: :data:`MIN_STEPS_PER_FLIGHT` steps from ejection to impact.  (3 is the lookup's "outside the grid".)
STATUS_INVALID = 4
STATUS_ATTRS = {
    "long_name": "integration status",
    "units": "1",
    "flag_values": np.array([0, 1, 2, 4], dtype=np.int8),
    "flag_meanings": "landed not_landed_within_t_max step_size_failure_or_step_cap invalid_result",
    "comment": "impact variables are NaN where status != 0; invalid_result: a non-finite result, or a Newmark "
               "flight of fewer than 10 steps (time step too coarse for the flight)",
}
#: Fastest ejection allowed [m s-1]: the drag law of Eq. (2.1) is for incompressible flow (Mach < ~0.9);
#: saltating and ejected grains leave the bed at a few m/s.
MAX_EJECTION_SPEED = 300.0
#: Fewest Newmark steps a landed flight may take; a fixed dt coarser than a tenth of the drag-free flight
#: time is refused before integrating.
MIN_STEPS_PER_FLIGHT = 10

#: CF attributes of every output variable (shared with the database and the lookup).
VARIABLE_ATTRS: dict[str, dict[str, Any]] = {
    "e1": {"units": "J", "long_name": "ejection kinetic energy"},
    "theta1": {"units": "degree", "long_name": "ejection angle from the vertical"},
    "phi1": {"units": "degree", "long_name": "ejection angle from the wind direction"},
    "d": {"units": "m", "long_name": "grain equivalent diameter"},
    "ustar": {"units": "m s-1", "long_name": "shear velocity"},
    "z0": {"units": "m", "long_name": "aerodynamic roughness length"},
    "e0": {"units": "J", "long_name": "impact kinetic energy"},
    "theta0": {"units": "degree", "long_name": "impact angle from the vertical"},
    "phi0": {"units": "degree", "long_name": "impact angle from the wind direction"},
    "t_impact": {"units": "s", "long_name": "flight time from ejection to impact"},
    "x_impact": {"units": "m", "long_name": "downwind displacement at impact"},
    "y_impact": {"units": "m", "long_name": "crosswind displacement at impact"},
    "z_max": {"units": "m", "long_name": "maximum height of the trajectory"},
    "status": STATUS_ATTRS,
}
OUTPUT_VARIABLES = ("e0", "theta0", "phi0", "t_impact", "x_impact", "y_impact", "z_max", "status")

# Allowed ranges of the inputs: (low, high, low_open, high_open, units).  The grain and the flow are
# kept to plausible windblown sand (trajdb.params.PLAUSIBLE: a grain of 1 um to 1 cm, u* up to 10 m s-1,
# z0 up to 10 cm), and a value above them is checked with its likely unit slip named.
INPUT_RANGES = {
    "e1": (0.0, math.inf, True, True, "J"),
    "theta1": (0.0, 90.0, True, True, "degree"),
    "phi1": (-math.inf, math.inf, True, True, "degree"),
    "d": plausible_range("diameter"),
    "ustar": plausible_range("ustar"),
    "z0": plausible_range("roughness"),
}
#: The inputs whose range is a quantity of trajdb.params.PLAUSIBLE (checked with its unit-slip hint).
INPUT_QUANTITIES = {"d": "diameter", "ustar": "ustar", "z0": "roughness"}


def check_inputs(**values) -> None:
    """Raise ``ValueError`` naming the argument, the bad value and the allowed range (:data:`INPUT_RANGES`)."""
    for name, value in values.items():
        if name in INPUT_QUANTITIES:
            check_plausible(name, value, INPUT_QUANTITIES[name])
            continue
        lo, hi, lo_open, hi_open, units = INPUT_RANGES[name]
        check_array(name, value, lo, hi, lo_open=lo_open, hi_open=hi_open, units=units)


@dataclass(frozen=True)
class Integrator(Params):
    """An integration method and all its parameters.

    Attributes
    ----------
    method : {"newmark", "adaptive"}
        ``"newmark"``: the thesis's explicit Newmark scheme with the Table 2.2
        time-step rule (or a fixed ``dt``).  ``"adaptive"``: Dormand-Prince
        5(4) with error control.
    t_max : float [s]
        A grain still airborne after t_max gets status 1 (not landed).
    dt : float or None [s]
        Newmark only: a fixed time step instead of the rule.
    rule : TimeStepRule
        Newmark only: the bilinear rule of Table 2.2 (``e_axis`` "linear" or "log10").
    rtol, atol : float
        Adaptive only: relative and absolute (m, m/s) error tolerance per step.
    max_steps : int
        Steps allowed per trajectory (accepted steps for adaptive); a grain
        still airborne after them gets status 2.
    """

    method: str = choice("newmark", METHODS, doc="integration method")
    t_max: float = number(20.0, units="s", lo=0.0, lo_open=True, doc="longest flight integrated")
    dt: float | None = number(None, units="s", lo=0.0, lo_open=True, hi="t_max", optional=True,
                              doc="Newmark only: a fixed time step instead of the rule")
    rule: TimeStepRule = part(THESIS_RULE, doc="Newmark only: the time-step rule of Table 2.2 (or its e_axis name)")
    rtol: float = number(_ad.DEFAULT_RTOL, units="1", lo=0.0, hi=1.0, lo_open=True, hi_open=True,
                         doc="adaptive only: relative error tolerance per step")
    atol: float = number(_ad.DEFAULT_ATOL, units="m, m s-1", lo=0.0, lo_open=True,
                         doc="adaptive only: absolute error tolerance per step")
    max_steps: int = integer(1_000_000, lo=1, doc="steps allowed per trajectory")

    def check(self) -> None:
        if isinstance(self.rule, str):
            object.__setattr__(self, "rule", TimeStepRule(e_axis=self.rule))

    def attrs(self) -> dict[str, Any]:
        """Flat NetCDF-ready description of the method and its parameters."""
        a: dict[str, Any] = {"method": self.method, "t_max_s": self.t_max}
        if self.method == "newmark":
            a["newmark_scheme"] = "explicit Newmark beta=0 gamma=1/2, predictor v*=v+dt*a"
            a["newmark_max_steps"] = int(self.max_steps)
            if self.dt is not None:
                a["newmark_dt_s"] = self.dt
            else:
                for k, v in asdict(self.rule).items():
                    a[f"timestep_rule_{k}"] = v
        else:
            a["adaptive_scheme"] = "Dormand-Prince 5(4), dense-output + Newton event location"
            a["adaptive_rtol"] = self.rtol
            a["adaptive_atol"] = self.atol
            a["adaptive_max_steps"] = int(self.max_steps)
        return a

    def time_steps(self, d, e1):
        """Newmark time step of each trajectory [s]."""
        if self.dt is not None:
            return np.full(np.shape(d), float(self.dt))
        return self.rule(d, e1)


def integrate_state(state, d, ustar, z0, *, integrator: Integrator, physics: Physics,
                    e1=None, parallel: bool = True, wind=None, turbulence=None, rng=None, dt=None) -> np.ndarray:
    """Run the kernel on start states (n, 6) = (x, y, z, vx, vy, vz).

    Low-level: no validation, 1-D arrays of length n for d, ustar, z0.
    ``e1`` [J] picks the Newmark time step (the rule's e-axis); ``wind`` is a
    wind profile (:mod:`trajdb.wind`; None: the log law); ``turbulence`` a
    :class:`~trajdb.turbulence.Turbulence` with its Generator ``rng`` (see
    :func:`trajdb.turbulence.check_turbulence`), or with turbulence a list
    of k Generators: flight i draws from ``rng[i // (n // k)]``, each block of
    n / k flights as it would alone (the flights of many Generators in one
    call); ``dt`` (n,) [s]: then the Newmark steps, instead of the
    integrator's rule.  Returns the kernel's (n, 9) table: t_impact, x, y, vx, vy, vz at
    impact, z_max, status, steps.
    """
    state = np.ascontiguousarray(state, dtype=float)
    d = np.ascontiguousarray(d, dtype=float)
    ustar = np.ascontiguousarray(ustar, dtype=float)
    z0 = np.ascontiguousarray(z0, dtype=float)
    kdrag = drag_prefactor(d, physics)
    p = (physics.nu_air, physics.kappa, physics.g, float(integrator.t_max))
    w = LOG_LAW if wind is None else wind.kernel_array()
    rngs = rng if isinstance(rng, (list, tuple)) else None
    tp = check_turbulence(turbulence, rngs[0] if rngs else rng, integrator.method)
    if tp is not None:  # serial: the grains draw from the Generator one after another
        if dt is None:
            dt = _newmark_steps(state, d, e1, integrator, physics)
        dt = np.ascontiguousarray(dt, dtype=float)
        if rngs is None:
            out = newmark_batch_turb(state, d, ustar, z0, w, dt, kdrag, *p, int(integrator.max_steps), tp,
                                     *rng_pointers(rng))
        else:
            pointers = [rng_pointers(r) for r in rngs]
            streams = np.repeat(np.array([q[1] for q in pointers], np.int64), state.shape[0] // len(rngs))
            out = newmark_batch_turb_streams(state, d, ustar, z0, w, dt, kdrag, *p, int(integrator.max_steps), tp,
                                             pointers[0][0], streams)
        return flag_invalid(out, integrator)
    with numba.parallel_chunksize(PARALLEL_CHUNK):
        out = _run_kernel(state, d, ustar, z0, w, kdrag, p, integrator, physics, e1, parallel)
    return flag_invalid(out, integrator)


def flag_invalid(out: np.ndarray, integrator: Integrator) -> np.ndarray:
    """Mark rows of a kernel table (n, 9) that say "landed" but are not a flight with :data:`STATUS_INVALID`.

    Non-finite impact values, a flight time <= 0, or (Newmark) fewer than
    :data:`MIN_STEPS_PER_FLIGHT` steps.  Their impact values become NaN.
    """
    landed = out[:, 7] == STATUS_LANDED
    bad = landed & ~(np.all(np.isfinite(out[:, :7]), axis=1) & (out[:, 0] > 0))
    if integrator.method == "newmark":
        bad |= landed & (out[:, 8] < MIN_STEPS_PER_FLIGHT)
    if bad.any():
        out[bad, :6] = np.nan
        out[bad, 7] = STATUS_INVALID
    return out


def check_physical(e1, theta1, d, m, integrator: Integrator, g: float) -> None:
    """``ValueError`` for an ejection outside the physical range of Eq. (2.1), or a fixed Newmark ``dt`` that
    cannot resolve the flight (see :data:`MAX_EJECTION_SPEED`, :data:`MIN_STEPS_PER_FLIGHT`)."""
    e1, theta1, d, m = (np.asarray(v, dtype=float) for v in np.broadcast_arrays(e1, theta1, d, m))
    v1 = np.sqrt(2.0 * e1 / m)
    fast = v1 > MAX_EJECTION_SPEED
    if np.any(fast):
        i = np.flatnonzero(fast.ravel())[0]
        raise ValueError(f"e1 = {e1.flat[i]:g} J is an ejection speed of {v1.flat[i]:.3g} m s-1 for d = "
                         f"{d.flat[i]:g} m; allowed: speeds up to {MAX_EJECTION_SPEED:g} m s-1 (the drag law of "
                         f"Eq. 2.1 is for incompressible flow), i.e. e1 <= {0.5 * m.flat[i] * MAX_EJECTION_SPEED**2:.3g} J")
    if integrator.method == "newmark" and integrator.dt is not None and e1.size:
        t_vac = 2.0 * v1 * np.cos(np.radians(theta1)) / g  # drag-free flight time
        i = int(np.argmin(t_vac))
        if integrator.dt > t_vac.flat[i] / MIN_STEPS_PER_FLIGHT:
            raise ValueError(f"dt = {integrator.dt:g} s cannot resolve the flight: without drag it lasts "
                             f"{t_vac.flat[i]:.3g} s (2 v1 cos(theta1) / g); use dt <= "
                             f"{t_vac.flat[i] / MIN_STEPS_PER_FLIGHT:.2g} s (>= {MIN_STEPS_PER_FLIGHT} steps), "
                             "or the Table 2.2 rule (no dt)")


#: Trajectories per work item handed to a core: costs differ by orders of
#: magnitude across a grid, so small items balance the cores.
PARALLEL_CHUNK = 16


def _newmark_steps(state, d, e1, integrator, physics):
    if e1 is None:
        e1 = 0.5 * particle_mass(d, physics) * np.sum(state[:, 3:] ** 2, axis=1)
    return integrator.time_steps(d, e1)


def _run_kernel(state, d, ustar, z0, wind, kdrag, p, integrator, physics, e1, parallel):
    if integrator.method == "newmark":
        dt = np.ascontiguousarray(_newmark_steps(state, d, e1, integrator, physics), dtype=float)
        kern = _nm.newmark_batch if parallel else _nm.newmark_batch_serial
        return kern(state, d, ustar, z0, wind, dt, kdrag, *p, int(integrator.max_steps))
    kern = _ad.adaptive_batch if parallel else _ad.adaptive_batch_serial
    return kern(state, d, ustar, z0, wind, kdrag, *p, float(integrator.rtol), float(integrator.atol),
                int(integrator.max_steps))


def _make_integrator(method, kwargs) -> Integrator:
    if isinstance(method, Integrator):
        if kwargs:
            raise TypeError("pass method parameters inside the Integrator, not as keywords")
        return method
    return Integrator(method=method, **kwargs)


def result_dims(shape) -> tuple[str, ...]:
    """Dimension names of a result of this shape: (), ("trajectory",) or ("dim_0", "dim_1", ...)."""
    if len(shape) == 0:
        return ()
    if len(shape) == 1:
        return ("trajectory",)
    return tuple(f"dim_{i}" for i in range(len(shape)))


def integrate(e1, theta1, phi1, d, ustar, z0, *, method: str | Integrator = "newmark",
              physics: Physics | None = None, parallel: bool = True, wind=None, turbulence=None,
              rng=None, **method_params) -> xr.Dataset:
    """Integrate Eq. (2.1) from ejection to impact for many grains at once.

    Parameters
    ----------
    e1 : float or array [J]
        Ejection kinetic energy, > 0.
    theta1 : float or array [degree]
        Ejection angle from the vertical, in (0, 90).
    phi1 : float or array [degree]
        Ejection angle from the wind direction (any finite value).
    d : float or array [m]
        Grain diameter, in [1e-6, 1e-2].
    ustar : float or array [m s-1]
        Shear velocity, in [0, 10].
    z0 : float or array [m]
        Roughness length, in (0, 0.1].
    method : {"newmark", "adaptive"} or Integrator
        Integration method (see :class:`Integrator`).
    physics : Physics, optional
        Air and sand properties (thesis defaults).
    parallel : bool
        Run the kernel on all cores (numba ``prange``).
    wind : LogLawWind or TabulatedWind, optional
        The mean wind (:mod:`trajdb.wind`); default: the log law of
        Eq. (1.13) with ``ustar`` and ``z0``.  A tabulated profile sets the
        wind alone (every ``z0`` must be its z0; ``ustar`` only labels the run).
    turbulence : Turbulence, optional
        Turbulent fluctuations of the fluid velocity seen (:mod:`trajdb.turbulence`); default none.
        The Langevin model needs ``method="newmark"`` and ``rng``; the grains then fly serially.
    rng : numpy.random.Generator, optional
        The draws of the Langevin model, grain after grain in input order.
    **method_params
        ``t_max``, ``dt``, ``rule``, ``rtol``, ``atol``, ``max_steps`` of
        :class:`Integrator`.

    Returns
    -------
    xarray.Dataset
        ``e0`` [J], ``theta0`` [degree], ``phi0`` [degree], ``t_impact`` [s],
        ``x_impact`` [m], ``y_impact`` [m], ``z_max`` [m], ``status``, with the
        inputs as coordinates.  Inputs broadcast like numpy; a 1-D result has
        the dimension ``trajectory``.  Where ``status != 0`` the impact
        variables are NaN (z_max is the height reached).
    """
    physics = physics or DEFAULT_PHYSICS
    integrator = _make_integrator(method, method_params)
    out, m, arrays, wind = _integrate(e1, theta1, phi1, d, ustar, z0, integrator, physics, parallel, wind,
                                      turbulence, rng)
    ds = _to_dataset(out, m, arrays[0].shape, arrays, integrator, physics, wind)
    if turbulence is not None and turbulence.active:
        ds.attrs.update(turbulence.attrs())
    return ds


def _integrate(e1, theta1, phi1, d, ustar, z0, integrator, physics, parallel, wind, turbulence=None, rng=None):
    check_inputs(e1=e1, theta1=theta1, phi1=phi1, d=d, ustar=ustar, z0=z0)
    arrays = [np.array(a) for a in np.broadcast_arrays(*(np.asarray(v, dtype=float)
                                                         for v in (e1, theta1, phi1, d, ustar, z0)))]
    e1f, th1f, ph1f, df, uf, z0f = (a.ravel() for a in arrays)
    wind = check_wind(wind, z0f)
    m = particle_mass(df, physics)
    check_physical(e1f, th1f, df, m, integrator, physics.g)
    state = np.zeros((e1f.size, 6))
    state[:, 3], state[:, 4], state[:, 5] = ejection_velocity(e1f, th1f, ph1f, m)
    out = integrate_state(state, df, uf, z0f, integrator=integrator, physics=physics, e1=e1f,
                          parallel=parallel, wind=wind, turbulence=turbulence, rng=rng)
    return out, m, arrays, wind


def _output_arrays(out, m) -> dict[str, np.ndarray]:
    e0, theta0, phi0 = impact_state(out[:, 3], out[:, 4], out[:, 5], m)
    return {"e0": e0, "theta0": theta0, "phi0": phi0, "t_impact": out[:, 0], "x_impact": out[:, 1],
            "y_impact": out[:, 2], "z_max": out[:, 6], "status": out[:, 7].astype(np.int8)}


def check_wind(wind, z0):
    """``wind`` (None, or a profile whose z0 equals every ``z0`` [m]) or ``ValueError``."""
    if wind is None or isinstance(wind, LogLawWind):
        if wind is not None and not np.all(np.asarray(z0) == wind.z0):
            raise ValueError(f"z0 = {float(np.ravel(z0)[0])!r} m differs from the wind profile's z0 = {wind.z0!r} m")
        return None  # the kernels evaluate the log law from their own u*, z0
    if not isinstance(wind, TabulatedWind):
        raise TypeError(f"wind must be a trajdb.wind.LogLawWind or TabulatedWind, got {type(wind).__name__}")
    bad = np.asarray(z0) != wind.z0
    if np.any(bad):
        raise ValueError(f"z0 = {float(np.asarray(z0)[bad].flat[0])!r} m differs from the tabulated wind "
                         f"profile's z0 = {wind.z0!r} m")
    return wind


def wind_attrs(wind) -> dict[str, Any]:
    """Provenance of the wind (the log law unless a tabulated profile is given)."""
    return wind.attrs() if wind is not None else {"wind_profile": "log law, Eq. (1.13)"}


def _to_dataset(out, m, shape, inputs, integrator, physics, wind=None):
    data = _output_arrays(out, m)
    dims = result_dims(shape)
    ds = xr.Dataset(
        {k: (dims, v.reshape(shape), VARIABLE_ATTRS[k]) for k, v in data.items()},
        coords={k: (dims, a, VARIABLE_ATTRS[k]) for k, a in
                zip(("e1", "theta1", "phi1", "d", "ustar", "z0"), inputs)},
    )
    ds.attrs.update(integrator.attrs())
    ds.attrs["total_steps"] = int(out[:, 8].sum())
    ds.attrs.update(physics.to_attrs())
    ds.attrs.update(wind_attrs(wind))
    n_bad = int((out[:, 7] != 0).sum())
    if n_bad:
        log.warning("%d of %d grains did not land (status != 0)", n_bad, out.shape[0])
    return ds


@runtime_checkable
class TrajectoryModel(Protocol):
    """What the simulators need of a trajectory model: everything they call, declared here.

    Implemented by :class:`DirectTrajectories` (integration) and
    :class:`trajdb.surrogate.TrajectoryLookup` (interpolation in a database),
    so the two are swapped by configuration (:func:`trajdb.setup.trajectory_model`):
    that swap is the validation path.  The simulators call only these four
    methods, never a model's other attributes.
    """

    def impact(self, e1, theta1, phi1, d, ustar, z0) -> xr.Dataset:  # pragma: no cover - protocol
        """Impact state of ejections as a Dataset (the variables of :data:`OUTPUT_VARIABLES`)."""
        ...

    def impact_arrays(self, e1, theta1, phi1, d, ustar, z0, fields=None) -> dict[str, np.ndarray]:  # pragma: no cover
        """The same for 1-D arrays, as a dict (fast path); ``fields``: outputs used (None: all; status always)."""
        ...

    def ranges(self) -> dict[str, tuple[float, float]]:  # pragma: no cover - protocol
        """The input ranges the model answers, per axis (e1, theta1, phi1, d, ustar, z0);
        an axis left out is unbounded.  Direct integration: ``{}``."""
        ...

    def describe(self) -> dict[str, str]:  # pragma: no cover - protocol
        """Provenance of the model (kind, parameters, database) as flat string attributes."""
        ...


class DirectTrajectories:
    """A :class:`TrajectoryModel` that integrates Eq. (2.1) for every query.

    Parameters
    ----------
    method : str or Integrator
        ``"adaptive"`` (default) or ``"newmark"``; keyword parameters of
        :class:`Integrator` may follow.
    physics : Physics, optional
    parallel : bool
        Use all cores for each batch of queries.
    turbulence : Turbulence, optional
        With the Langevin model every query draws from ``rng`` (``method="newmark"``).
    """

    def __init__(self, method: str | Integrator = "adaptive", physics: Physics | None = None,
                 parallel: bool = True, wind=None, turbulence=None, rng=None, **method_params):
        self.integrator = _make_integrator(method, method_params)
        self.physics = physics or DEFAULT_PHYSICS
        self.parallel = parallel
        self.wind = wind
        self.turbulence = turbulence
        self.rng = rng
        check_turbulence(turbulence, rng, self.integrator.method)

    def impact(self, e1, theta1, phi1, d, ustar, z0) -> xr.Dataset:
        """Impact state of ejections, as :func:`integrate`."""
        ds = integrate(e1, theta1, phi1, d, ustar, z0, method=self.integrator, physics=self.physics,
                       parallel=self.parallel, wind=self.wind, turbulence=self.turbulence, rng=self.rng)
        ds.attrs["trajectory_model"] = "DirectTrajectories"
        return ds

    def impact_arrays(self, e1, theta1, phi1, d, ustar, z0, fields=None) -> dict[str, np.ndarray]:
        """Like :meth:`impact`, as a dict of 1-D arrays (no Dataset built: the fast path); all, whatever ``fields``."""
        out, m, _, _ = _integrate(e1, theta1, phi1, d, ustar, z0, self.integrator, self.physics, self.parallel,
                                  self.wind, self.turbulence, self.rng)
        n_bad = int((out[:, 7] != 0).sum())
        if n_bad:
            log.warning("%d of %d grains did not land (status != 0)", n_bad, out.shape[0])
        return _output_arrays(out, m)

    def ranges(self) -> dict[str, tuple[float, float]]:
        """Direct integration answers every valid ejection: no limits (``{}``)."""
        return {}

    def describe(self) -> dict[str, str]:
        """Kind, repr and the integrator's parameters (``integrator_*``)."""
        desc = {"trajectory_model": type(self).__name__, "trajectory_model_repr": repr(self)}
        desc.update({f"integrator_{k}": str(v) for k, v in self.integrator.attrs().items()})
        desc.update({k: str(v) for k, v in wind_attrs(self.wind).items()})
        if self.turbulence is not None and self.turbulence.active:
            desc.update({k: str(v) for k, v in self.turbulence.attrs().items()})
        return desc

    def __repr__(self):
        return f"DirectTrajectories(method={self.integrator.method!r})"

