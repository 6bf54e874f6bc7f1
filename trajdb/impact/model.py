"""The impact model of Chapter 4: dissipation, then ejection, then angles and diameters.

An :class:`ImpactModel` joins the two halves of the thesis's impact model
(Fig. 4.1): a *dissipation model* (§4.1, :mod:`trajdb.impact.dissipation`)
turns the impact energy ``e0`` into the energy left after friction,
``e0_post = alpha e0``; an *ejection model* (§4.2,
:mod:`trajdb.impact.ejection`) shares ``e0_post`` among the grains that
leave the bed, the rebounding impactor first.  The ejection angles
(Eq. 4.7) and the diameters of the new grains (drawn from the bed's
distribution, §4.2 "Particle Diameters", Figs. 3.2-3.3) complete each grain.

Everything is vectorised over many impacts: :meth:`ImpactModel.impact`
returns an :class:`ImpactResult`, a structure of flat arrays, one entry per
grain that leaves the bed, with the index of the impact it came from.

Angles at this public boundary are in degrees, theta from the vertical and
phi from the wind direction, as in :mod:`trajdb.kinematics`.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Protocol, runtime_checkable

import numpy as np
from scipy import special

__all__ = [
    "ImpactModel",
    "ImpactResult",
    "EjectionAngles",
    "DiameterDistribution",
    "DiracDiameter",
    "TruncatedNormalDiameter",
    "HistogramDiameter",
    "impact_model_from_mapping",
]

logger = logging.getLogger(__name__)


# --------------------------------------------------------------------------
# Validation helpers (shared by the impact and entrainment modules)
# --------------------------------------------------------------------------

def _range_text(lo, hi, lo_open, hi_open, units):
    u = f" {units}" if units else ""
    lo_open = lo_open or math.isinf(lo)
    hi_open = hi_open or math.isinf(hi)
    return f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}{u}"


def check_scalar(name: str, value: Any, lo: float = -math.inf, hi: float = math.inf, *,
                 lo_open: bool = False, hi_open: bool = False, units: str = "") -> float:
    """Return ``value`` as a float, or raise ``ValueError`` naming it, its value and the range."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number in {_range_text(lo, hi, lo_open, hi_open, units)}, "
                         f"got {value!r}") from None
    ok = math.isfinite(v) and ((v > lo) if lo_open else (v >= lo)) and ((v < hi) if hi_open else (v <= hi))
    if not ok:
        raise ValueError(f"{name} = {value!r} is outside the allowed range "
                         f"{_range_text(lo, hi, lo_open, hi_open, units)}")
    return v


def check_array(name: str, value: Any, lo: float = -math.inf, hi: float = math.inf, *,
                lo_open: bool = False, hi_open: bool = False, units: str = "") -> np.ndarray:
    """Return ``value`` as a float array, or raise ``ValueError`` on the first bad entry."""
    a = np.asarray(value, dtype=float)
    ok = np.isfinite(a)
    ok &= (a > lo) if lo_open else (a >= lo)
    ok &= (a < hi) if hi_open else (a <= hi)
    if not ok.all():
        bad = a[~ok].flat[0] if a.ndim else a.item()
        raise ValueError(f"{name} = {float(bad)!r} is outside the allowed range "
                         f"{_range_text(lo, hi, lo_open, hi_open, units)} (finite values only)")
    return a


def check_interval(name: str, value: Any, lo: float, hi: float, *, units: str = "",
                   strict: bool = False) -> tuple[float, float]:
    """A pair ``(a, b)`` with ``lo <= a <= b <= hi`` (``a < b`` if ``strict``)."""
    try:
        a, b = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a pair (low, high) within [{lo:g}, {hi:g}] {units}, "
                         f"got {value!r}") from None
    rel = "<" if strict else "<="
    if not (math.isfinite(a) and math.isfinite(b) and lo <= a and b <= hi and (a < b if strict else a <= b)):
        raise ValueError(f"{name} = {value!r} must satisfy {lo:g} <= low {rel} high <= {hi:g} [{units}]")
    return a, b


def check_rng(rng: Any) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator (e.g. numpy.random.default_rng(seed)), "
                        f"got {type(rng).__name__}")
    return rng


def check_size(n: Any) -> int:
    try:
        k = int(n)
    except (TypeError, ValueError):
        raise ValueError(f"n must be a non-negative integer, got {n!r}") from None
    if k != n or k < 0:
        raise ValueError(f"n = {n!r} must be a non-negative integer")
    return k


# --------------------------------------------------------------------------
# Ejection angles, Eq. (4.7)
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class EjectionAngles:
    """Uniform ejection angles of the rebound and the ejecta, Eq. (4.7) of the reference thesis.

    theta1 ~ U(theta[0], theta[1]) and phi1 ~ U(phi[0], phi[1]), independent of each
    other and of the ejection energy (§4.2, "Ejection Angles").

    Attributes
    ----------
    theta : (float, float) [degree]
        Range of theta1, from the vertical; within [0, 90].  Default (10, 80).
    phi : (float, float) [degree]
        Range of phi1, from the wind direction; within [-90, 90] (no backward
        motion, §4.2).  Default (-30, 30).
    """

    theta: tuple[float, float] = (10.0, 80.0)
    phi: tuple[float, float] = (-30.0, 30.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "theta", check_interval("EjectionAngles.theta", self.theta, 0.0, 90.0,
                                                         units="degree"))
        object.__setattr__(self, "phi", check_interval("EjectionAngles.phi", self.phi, -90.0, 90.0,
                                                       units="degree"))

    def sample(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Draw ``n`` pairs (theta1 [degree], phi1 [degree]) of Eq. (4.7)."""
        n = check_size(n)
        check_rng(rng)
        theta = rng.uniform(self.theta[0], self.theta[1], n)
        phi = rng.uniform(self.phi[0], self.phi[1], n)
        return theta, phi


# --------------------------------------------------------------------------
# Diameter distributions of the bed (Figs. 3.2, 3.3, 5.14)
# --------------------------------------------------------------------------

@runtime_checkable
class DiameterDistribution(Protocol):
    """What an impact or entrainment model needs from a bed's diameter distribution."""

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:  # pragma: no cover - protocol
        ...


@dataclass(frozen=True)
class DiracDiameter:
    """A single grain diameter (the *monodisperse* case, Fig. 3.2-a).

    Attributes
    ----------
    d : float [m]
        The diameter, > 0.  Default 5e-4 m (Tables 5.1-5.3).
    """

    d: float = 5.0e-4

    def __post_init__(self) -> None:
        object.__setattr__(self, "d", check_scalar("DiracDiameter.d", self.d, 0.0, math.inf,
                                                   lo_open=True, units="m"))

    @property
    def mean(self) -> float:
        """Mean diameter [m]."""
        return self.d

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` diameters [m] (draws nothing from ``rng``)."""
        check_rng(rng)
        return np.full(check_size(n), self.d)


@dataclass(frozen=True)
class TruncatedNormalDiameter:
    """A normal distribution truncated to [low, high] (the *polydisperse* case, Figs. 3.2-b, 5.14).

    Sampled by inversion of the normal CDF restricted to the bounds, so every
    draw lies in [low, high] and no draw is rejected.

    Attributes
    ----------
    mean : float [m]
        Location of the parent (untruncated) normal; Fig. 5.14 uses 5e-4 m.
        The mean of the truncated distribution is :attr:`truncated_mean`.
    std : float [m]
        Scale of the parent normal, > 0.
    low, high : float [m]
        Bounds, 0 < low < high; Fig. 5.14 uses [2e-4, 1e-3] m.
    """

    mean: float
    std: float
    low: float
    high: float

    def __post_init__(self) -> None:
        c = "TruncatedNormalDiameter"
        object.__setattr__(self, "mean", check_scalar(f"{c}.mean", self.mean, 0.0, math.inf,
                                                      lo_open=True, units="m"))
        object.__setattr__(self, "std", check_scalar(f"{c}.std", self.std, 0.0, math.inf,
                                                     lo_open=True, units="m"))
        object.__setattr__(self, "low", check_scalar(f"{c}.low", self.low, 0.0, math.inf,
                                                     lo_open=True, units="m"))
        object.__setattr__(self, "high", check_scalar(f"{c}.high", self.high, self.low, math.inf,
                                                      lo_open=True, units="m"))
        if not (self._cdf_high - self._cdf_low > 0.0):
            raise ValueError(f"{c}: the bounds [{self.low:g}, {self.high:g}] m hold no probability for "
                             f"mean = {self.mean:g} m, std = {self.std:g} m")

    @property
    def _cdf_low(self) -> float:
        return float(special.ndtr((self.low - self.mean) / self.std))

    @property
    def _cdf_high(self) -> float:
        return float(special.ndtr((self.high - self.mean) / self.std))

    @property
    def truncated_mean(self) -> float:
        """Mean of the truncated distribution [m]."""
        a = (self.low - self.mean) / self.std
        b = (self.high - self.mean) / self.std
        z = self._cdf_high - self._cdf_low
        pdf = lambda x: math.exp(-0.5 * x * x) / math.sqrt(2.0 * math.pi)  # noqa: E731
        return self.mean + self.std * (pdf(a) - pdf(b)) / z

    def pdf(self, d) -> np.ndarray:
        """Probability density [m-1]."""
        d = np.asarray(d, float)
        z = self._cdf_high - self._cdf_low
        x = (d - self.mean) / self.std
        out = np.exp(-0.5 * x * x) / (math.sqrt(2.0 * math.pi) * self.std * z)
        return np.where((d >= self.low) & (d <= self.high), out, 0.0)

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` diameters [m] in [low, high]."""
        n = check_size(n)
        check_rng(rng)
        u = rng.uniform(self._cdf_low, self._cdf_high, n)
        d = self.mean + self.std * special.ndtri(u)
        return np.clip(d, self.low, self.high)  # guards the last ulp of ndtri only


@dataclass(frozen=True)
class HistogramDiameter:
    """An empirical diameter distribution: a histogram, uniform within each bin.

    For a sieving curve (cumulative fraction finer than each sieve size, as in
    Fig. 3.3) use :meth:`from_sieving`.

    Attributes
    ----------
    edges : tuple of float [m]
        Bin edges, strictly increasing, > 0, at least two.
    weights : tuple of float [1]
        Non-negative weight (mass or count fraction) of each bin, one fewer than
        the edges, not all zero; normalised on construction.
    """

    edges: tuple[float, ...]
    weights: tuple[float, ...]
    _cdf: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        c = "HistogramDiameter"
        edges = np.asarray(self.edges, dtype=float).ravel()
        weights = np.asarray(self.weights, dtype=float).ravel()
        if edges.size < 2:
            raise ValueError(f"{c}.edges must hold at least two bin edges [m], got {edges.size}")
        check_array(f"{c}.edges", edges, 0.0, math.inf, lo_open=True, units="m")
        if np.any(np.diff(edges) <= 0):
            i = int(np.argmax(np.diff(edges) <= 0))
            raise ValueError(f"{c}.edges must be strictly increasing; edges[{i}] = {edges[i]!r} >= "
                             f"edges[{i + 1}] = {edges[i + 1]!r}")
        if weights.size != edges.size - 1:
            raise ValueError(f"{c}.weights must hold one value per bin ({edges.size - 1}), got {weights.size}")
        check_array(f"{c}.weights", weights, 0.0, math.inf, units="1")
        total = weights.sum()
        if not total > 0:
            raise ValueError(f"{c}.weights: the distribution is empty (all weights are zero)")
        weights = weights / total
        object.__setattr__(self, "edges", tuple(edges.tolist()))
        object.__setattr__(self, "weights", tuple(weights.tolist()))
        cdf = np.concatenate([[0.0], np.cumsum(weights)])
        cdf[-1] = 1.0
        object.__setattr__(self, "_cdf", cdf)

    @classmethod
    def from_sieving(cls, sizes, passing) -> "HistogramDiameter":
        """Build from a sieving curve.

        Parameters
        ----------
        sizes : array [m]
            Sieve openings, strictly increasing, > 0.
        passing : array [1] or [%]
            Cumulative fraction (or percentage) of the sample finer than each
            sieve, non-decreasing, >= 0; the first value is taken as the fraction
            finer than ``sizes[0]`` and is discarded (no lower bound is known).
        """
        sizes = np.asarray(sizes, float).ravel()
        passing = np.asarray(passing, float).ravel()
        if sizes.size != passing.size:
            raise ValueError(f"HistogramDiameter.from_sieving: sizes ({sizes.size}) and passing "
                             f"({passing.size}) differ in length")
        check_array("HistogramDiameter.from_sieving passing", passing, 0.0, math.inf)
        w = np.diff(passing)
        if np.any(w < 0):
            i = int(np.argmax(w < 0))
            raise ValueError(f"HistogramDiameter.from_sieving: passing must be non-decreasing; "
                             f"passing[{i}] = {passing[i]!r} > passing[{i + 1}] = {passing[i + 1]!r}")
        return cls(edges=tuple(sizes), weights=tuple(w))

    @property
    def mean(self) -> float:
        """Mean diameter [m]."""
        e = np.asarray(self.edges)
        return float(np.sum(np.asarray(self.weights) * 0.5 * (e[1:] + e[:-1])))

    def pdf(self, d) -> np.ndarray:
        """Probability density [m-1] (piecewise constant)."""
        e = np.asarray(self.edges)
        dens = np.asarray(self.weights) / np.diff(e)
        d = np.asarray(d, float)
        i = np.searchsorted(e, d, side="right") - 1
        inside = (i >= 0) & (i < dens.size)
        return np.where(inside, dens[np.clip(i, 0, dens.size - 1)], 0.0)

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` diameters [m]: a bin by its weight, then uniform within it."""
        n = check_size(n)
        check_rng(rng)
        e = np.asarray(self.edges)
        u = rng.random(n)
        i = np.clip(np.searchsorted(self._cdf, u, side="right") - 1, 0, e.size - 2)
        lo = e[i]
        return lo + (e[i + 1] - lo) * rng.random(n)


# --------------------------------------------------------------------------
# The result of many impacts
# --------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class ImpactResult:
    """Grains leaving the bed after ``n_impacts`` impacts, as flat arrays.

    Grains of one impact are contiguous and ordered by impact; within an impact
    the rebounding impactor, when there is one, comes first.

    Attributes
    ----------
    e1 : array (M,) [J]
        Ejection (or rebound) kinetic energy.
    theta1 : array (M,) [degree]
        Ejection angle from the vertical.
    phi1 : array (M,) [degree]
        Ejection angle from the wind direction.
    d : array (M,) [m]
        Grain diameter.
    parent : array (M,) of int64
        Index of the impact (into the flattened inputs) each grain comes from.
    is_rebound : array (M,) of bool
        True for the rebounding impactor.
    n_impacts : int
        Number of impacts.
    e_post : array (n_impacts,) [J]
        Energy left after dissipation, ``alpha e0`` (NaN for empirical splash
        functions, which have no dissipation stage).
    """

    e1: np.ndarray
    theta1: np.ndarray
    phi1: np.ndarray
    d: np.ndarray
    parent: np.ndarray
    is_rebound: np.ndarray
    n_impacts: int
    e_post: np.ndarray

    def __len__(self) -> int:
        return int(self.e1.size)

    @property
    def n_ejected(self) -> np.ndarray:
        """N_ej of each impact, the rebound included (as in the thesis) [1]."""
        return np.bincount(self.parent, minlength=self.n_impacts)

    @property
    def rebounded(self) -> np.ndarray:
        """True for impacts whose impactor rebounds."""
        out = np.zeros(self.n_impacts, dtype=bool)
        out[self.parent[self.is_rebound]] = True
        return out

    def energy_per_impact(self) -> np.ndarray:
        """Total energy of the grains leaving each impact [J]."""
        return np.bincount(self.parent, weights=self.e1, minlength=self.n_impacts)

    def to_dataset(self):
        """The grains as an ``xarray.Dataset`` with CF units and long names."""
        import xarray as xr

        meta = {
            "e1": ("J", "ejection kinetic energy"),
            "theta1": ("degree", "ejection angle from the vertical"),
            "phi1": ("degree", "ejection angle from the wind direction"),
            "d": ("m", "grain equivalent diameter"),
            "parent": ("1", "index of the parent impact"),
            "is_rebound": ("1", "1 for the rebounding impactor"),
        }
        data = {k: ("grain", getattr(self, k), {"units": u, "long_name": ln}) for k, (u, ln) in meta.items()}
        data["e_post"] = ("impact", self.e_post, {"units": "J", "long_name": "energy left after dissipation"})
        return xr.Dataset(data)


def _empty_result(n_impacts: int, e_post: np.ndarray) -> ImpactResult:
    z = np.empty(0)
    return ImpactResult(z, z.copy(), z.copy(), z.copy(), np.empty(0, np.int64), np.empty(0, bool),
                        n_impacts, e_post)


def check_impacts(e0, theta0, phi0, d0=None):
    """Validate and broadcast impact inputs to flat arrays (e0 [J], theta0, phi0 [degree], d0 [m])."""
    e0 = check_array("e0", e0, 0.0, math.inf, units="J")
    theta0 = check_array("theta0", theta0, 0.0, 90.0, units="degree")
    phi0 = check_array("phi0", phi0, units="degree")
    arrays = [e0, theta0, phi0]
    if d0 is not None:
        arrays.append(check_array("d0", d0, 0.0, math.inf, lo_open=True, units="m"))
    try:
        arrays = np.broadcast_arrays(*arrays)
    except ValueError:
        raise ValueError("e0, theta0, phi0 (and d0) must have broadcastable shapes, got "
                         + ", ".join(str(np.shape(a)) for a in arrays)) from None
    flat = [np.ascontiguousarray(a, dtype=float).ravel() for a in arrays]
    if d0 is None:
        flat.append(None)
    return tuple(flat)


# --------------------------------------------------------------------------
# The impact model
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class ImpactModel:
    """Dissipation then ejection, Fig. 4.1 of the reference thesis (Chapter 4).

    Attributes
    ----------
    dissipation : DissipationUniform or DissipationEnergyAngle
        Gives ``e0_post = alpha e0`` (§4.1); any object with
        ``dissipate(e0, theta0, rng) -> e0_post``.
    ejection : EjectionEquipartition or EjectionSequential
        Shares ``e0_post`` among the leaving grains (§4.2); any object with
        ``eject_many(e_post, rng) -> (energies, parent)``, rebound first in
        each impact.
    angles : EjectionAngles
        Angles of the rebound and of the ejecta, Eq. (4.7).
    diameters : DiracDiameter, TruncatedNormalDiameter or HistogramDiameter
        The bed's diameter distribution, from which ejected grains are drawn.
    """

    dissipation: Any
    ejection: Any
    angles: EjectionAngles = field(default_factory=EjectionAngles)
    diameters: Any = field(default_factory=DiracDiameter)

    def __post_init__(self) -> None:
        if not callable(getattr(self.dissipation, "dissipate", None)):
            raise TypeError(f"ImpactModel.dissipation must have a dissipate(e0, theta0, rng) method, "
                            f"got {type(self.dissipation).__name__}")
        if not callable(getattr(self.ejection, "eject_many", None)):
            raise TypeError(f"ImpactModel.ejection must have an eject_many(e_post, rng) method, "
                            f"got {type(self.ejection).__name__}")
        if not isinstance(self.angles, EjectionAngles):
            raise TypeError(f"ImpactModel.angles must be an EjectionAngles, got {type(self.angles).__name__}")
        if not isinstance(self.diameters, DiameterDistribution):
            raise TypeError(f"ImpactModel.diameters must have a sample(n, rng) method, "
                            f"got {type(self.diameters).__name__}")

    def impact(self, e0, theta0, phi0, rng: np.random.Generator, d0=None) -> ImpactResult:
        """Rebound and ejecta of many impacts at once.

        Parameters
        ----------
        e0 : float or array [J]
            Impact energy, >= 0.
        theta0 : float or array [degree]
            Impact angle from the vertical, in [0, 90].
        phi0 : float or array [degree]
            Impact angle from the wind direction (unused by the thesis's
            models, whose ejection angles follow Eq. 4.7 whatever the impact).
        rng : numpy.random.Generator
            The only source of randomness; the same seed gives the same result.
        d0 : float or array [m], optional
            Diameter of each impactor: the rebounding grain keeps it.  Without
            it the rebound's diameter is drawn from the bed like the ejecta's
            (exact for a :class:`DiracDiameter` bed).

        Returns
        -------
        ImpactResult
            Inputs are broadcast together and flattened; ``parent`` indexes the
            flattened impacts.

        Notes
        -----
        Random draws, in this order: the dissipation, the ejection energies,
        theta1 and phi1 of all grains, then the diameters.
        """
        check_rng(rng)
        e0, theta0, phi0, d0 = check_impacts(e0, theta0, phi0, d0)
        n = e0.size
        e_post = np.asarray(self.dissipation.dissipate(e0, theta0, rng), dtype=float)
        energies, parent = self.ejection.eject_many(e_post, rng)
        m = energies.size
        if m == 0:
            return _empty_result(n, e_post)
        is_rebound = np.empty(m, dtype=bool)
        is_rebound[0] = True
        np.not_equal(parent[1:], parent[:-1], out=is_rebound[1:])
        theta1, phi1 = self.angles.sample(m, rng)
        if d0 is None:
            d = self.diameters.sample(m, rng)
        else:
            d = np.empty(m)
            d[is_rebound] = d0[parent[is_rebound]]
            d[~is_rebound] = self.diameters.sample(int(m - is_rebound.sum()), rng)
        return ImpactResult(energies, theta1, phi1, d, parent, is_rebound, n, e_post)


# --------------------------------------------------------------------------
# Configuration as data
# --------------------------------------------------------------------------

def _build(kind_name: str, table: Mapping[str, Any], registry: Mapping[str, type]):
    table = dict(table)
    model = table.pop("model", None)
    if model not in registry:
        raise ValueError(f"{kind_name}.model = {model!r}; allowed: {sorted(registry)}")
    cls = registry[model]
    import dataclasses

    known = {f.name for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(table) - known)
    if unknown:
        raise ValueError(f"unknown {kind_name} parameter(s) {unknown} for model {model!r}; "
                         f"allowed: {sorted(known)}")
    return cls(**table)


def impact_model_from_mapping(config: Mapping[str, Any]) -> ImpactModel:
    """Build an :class:`ImpactModel` from a mapping such as a TOML table.

    Example (TOML)::

        [impact.dissipation]
        model = "uniform"          # or "energy_angle"
        alpha_inf = 0.4
        alpha_sup = 0.6
        [impact.ejection]
        model = "sequential"       # or "equipartition"
        e_min = 5e-9
        [impact.angles]
        theta = [10, 80]
        phi = [-30, 30]
        [impact.diameters]
        model = "dirac"            # or "truncated_normal", "histogram"
        d = 5e-4

    Unknown keys are an error, never ignored.
    """
    from trajdb.impact.dissipation import DissipationEnergyAngle, DissipationUniform
    from trajdb.impact.ejection import EjectionEquipartition, EjectionSequential

    config = dict(config)
    allowed = {"dissipation", "ejection", "angles", "diameters"}
    unknown = sorted(set(config) - allowed)
    if unknown:
        raise ValueError(f"unknown impact section(s) {unknown}; allowed: {sorted(allowed)}")
    for key in ("dissipation", "ejection"):
        if key not in config:
            raise ValueError(f"impact.{key} is required")
    diss = _build("impact.dissipation", config["dissipation"],
                  {"uniform": DissipationUniform, "energy_angle": DissipationEnergyAngle})
    ej = _build("impact.ejection", config["ejection"],
                {"equipartition": EjectionEquipartition, "sequential": EjectionSequential})
    ang = dict(config.get("angles", {}))
    unknown = sorted(set(ang) - {"theta", "phi"})
    if unknown:
        raise ValueError(f"unknown impact.angles parameter(s) {unknown}; allowed: ['phi', 'theta']")
    angles = EjectionAngles(**{k: tuple(v) for k, v in ang.items()})
    diam_cfg = dict(config.get("diameters", {"model": "dirac"}))
    if diam_cfg.get("model") == "histogram":
        diam_cfg = {**diam_cfg, **{k: tuple(diam_cfg[k]) for k in ("edges", "weights") if k in diam_cfg}}
    diameters = _build("impact.diameters", diam_cfg,
                       {"dirac": DiracDiameter, "truncated_normal": TruncatedNormalDiameter,
                        "histogram": HistogramDiameter})
    return ImpactModel(diss, ej, angles, diameters)
