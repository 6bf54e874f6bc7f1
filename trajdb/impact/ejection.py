"""Ejection models, §4.2 of the reference thesis: sharing e0_post among the leaving grains.

Both models conserve energy in the weak sense of Eq. (4.6): the energies of
the leaving grains add up to at most the energy ``e0_post`` left by the
dissipation model, and every leaving grain has at least ``e_min``.  The
rebounding impactor is counted among the leaving grains (N_ej includes it)
and, if any grain leaves, the first one is the rebound.

* :class:`EjectionEquipartition` (Ejection Model 1, Eqs. 4.8-4.10):
  N_ej ~ U{0, ..., floor(e0_post / e_min)}, each grain gets e0_post / N_ej.
* :class:`EjectionSequential` (Ejection Model 2, §4.2.2-4.2.3): consecutive
  extractions.  The residual energy is drawn uniformly on (0, residual); the
  extracted energy is the difference; the sequence stops as soon as the
  residual falls below e_min.  Extractions >= e_min are ejected grains, and the
  largest is the rebound (Eq. 4.13).

The theory of Ejection Model 2 (normalised by e0_post, threshold
S = e_min / e0_post, Eq. 4.9) is here too: the pdf of the k-th normalised
residual (Eq. 4.21), the distribution of the number of extractions
(Eq. 4.23) and the mean number of ejected grains, a closed form the thesis
only tabulated (Table 4.1): E[N_ej] = -ln S (:func:`mean_n_ejected`).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from scipy import special

from trajdb.checks import check_array, check_rng, check_scalar
from trajdb.impact.kernels import EJECTION_SEQUENTIAL, extract, rng_pointers
from trajdb.params import Params, choice, number
from trajdb.signals import deferred_signals

__all__ = [
    "EjectionEquipartition",
    "EjectionSequential",
    "ExtractionSequences",
    "residual_pdf",
    "residual_cdf",
    "n_extractions_pmf",
    "mean_n_extractions",
    "mean_n_ejected",
    "mean_n_ejected_equipartition",
    "max_n_ejected",
    "E_MIN_UNITS",
]

logger = logging.getLogger(__name__)


# --------------------------------------------------------------------------
# Theory of the consecutive extractions (§4.2.3)
# --------------------------------------------------------------------------

def _check_S(S):
    return check_array("S", S, 0.0, math.inf, lo_open=True, units="1")


def residual_pdf(x, k: int):
    """pdf of the k-th normalised residual energy X_k, Eq. (4.21) of the reference thesis [1].

    f_{X_k}(x) = (-ln x)^(k-1) / (k-1)!  on (0, 1), i.e. -ln X_k ~ Gamma(k, 1).

    Parameters
    ----------
    x : float or array [1]
        Normalised residual e_k^res / e0_post.
    k : int
        Index of the extraction, >= 1.
    """
    k = int(check_scalar("k", k, 1, math.inf))
    x = np.asarray(x, float)
    inside = (x > 0) & (x < 1)
    xs = np.where(inside, x, 0.5)
    return np.where(inside, (-np.log(xs)) ** (k - 1) / math.factorial(k - 1), 0.0)


def residual_cdf(x, k: int):
    """CDF of X_k of Eq. (4.21): P(X_k <= x) = Q(k, -ln x), Q the regularised upper gamma [1]."""
    k = int(check_scalar("k", k, 1, math.inf))
    x = np.clip(np.asarray(x, float), 0.0, 1.0)
    with np.errstate(divide="ignore"):
        return np.where(x <= 0, 0.0, special.gammaincc(k, -np.log(np.where(x > 0, x, 1.0))))


def n_extractions_pmf(n, S):
    """P(N = n) of the number of extractions, Eq. (4.23) of the reference thesis [1].

    P(N = n) = S (-ln S)^(n-1) / (n-1)!,  n = 1, 2, ...  for 0 < S <= 1:
    N - 1 is Poisson with mean -ln S.

    Parameters
    ----------
    n : int or array
        Number of extractions, >= 1.
    S : float [1]
        Normalised threshold e_min / e0_post, in (0, 1].
    """
    S = float(check_scalar("S", S, 0.0, 1.0, lo_open=True, units="1"))
    n = np.asarray(n)
    lam = -math.log(S)
    from scipy.stats import poisson

    return np.where(n >= 1, poisson.pmf(n - 1, lam), 0.0)


def mean_n_extractions(S):
    """Mean number of extractions E[N] = 1 - ln S (0 < S <= 1), from Eq. (4.23) [1]."""
    S = _check_S(S)
    return np.where(S <= 1.0, 1.0 - np.log(np.minimum(S, 1.0)), 0.0)


def max_n_ejected(S):
    """N_ej^max = floor(1 / S), Eq. (4.14) of the reference thesis [1]."""
    return np.floor(1.0 / _check_S(S)).astype(np.int64)


def mean_n_ejected_equipartition(S):
    """Mean N_ej of Ejection Model 1, floor(1 / S) / 2 (§4.2.1 after Eq. 4.8) [1]."""
    return 0.5 * max_n_ejected(S)


def mean_n_ejected(S):
    """Mean number of ejected grains of Ejection Model 2: E[N_ej] = -ln S for 0 < S <= 1, else 0 [1].

    The thesis tabulates this mean from simulations (Table 4.1, Fig. 4.10);
    it has the closed form below, which reproduces every entry of Table 4.1
    within its Monte Carlo error (e.g. S = 0.1: 2.303 against 2.31).

    Derivation
    ----------
    Normalise by e0_post: x_0 = 1, x_k = u_k x_{k-1} with u_k iid U(0, 1)
    (Eq. 4.17); the sequence stops at N = min{k : x_k < S} (Eq. 4.12).  The
    k-th extraction is y_k = x_{k-1} - x_k and is an ejected grain iff
    y_k >= S.  It is made iff k <= N, i.e. iff x_{k-1} >= S, so

        N_ej = sum_{k>=1} 1{x_{k-1} >= S} 1{y_k >= S}.

    Given x_{k-1} = x >= S, y_k = (1 - u_k) x is U(0, x), so
    P(y_k >= S | x) = 1 - S / x, and

        E[N_ej] = sum_{k>=1} E[1{x_{k-1} >= S} (1 - S / x_{k-1})].

    The k = 1 term is 1 - S (x_0 = 1).  For k >= 2, x_{k-1} has the pdf
    f_{k-1} of Eq. (4.21), and the residuals visit (0, 1) with intensity

        sum_{j>=1} f_j(x) = sum_{j>=1} (-ln x)^(j-1) / (j-1)! = exp(-ln x) = 1 / x,

    so (Fubini, all terms positive)

        E[N_ej] = (1 - S) + int_S^1 (1 - S / x) dx / x
                = (1 - S) + (-ln S) - (1 - S) = -ln S.

    The same intensity gives E[N] = 1 + int_S^1 dx / x = 1 - ln S, the mean of
    Eq. (4.23): on average exactly one extraction per impact is lost below
    e_min, E[N - N_ej] = 1.  For S > 1 nothing is extracted and N_ej = 0.

    Parameters
    ----------
    S : float or array [1]
        Normalised threshold e_min / e0_post (Eq. 4.9), > 0.
    """
    S = _check_S(S)
    return np.where(S <= 1.0, -np.log(np.minimum(S, 1.0)), 0.0)


# --------------------------------------------------------------------------
# Models
# --------------------------------------------------------------------------

#: Units an ejection model's e_min may be given in
E_MIN_UNITS = ("J", "mgd")


def _e_min_field():
    return number(units="J", lo=0.0, lo_open=True, units_by=("e_min_units", {"mgd": "m g d"}),
                  doc="minimum energy of a leaving grain")


def _e_min_units_field():
    return choice("J", E_MIN_UNITS, doc="units of e_min: J, or m g d of the bed's mean grain")


def _check_joules(model) -> None:
    if model.e_min_units != "J":
        raise ValueError(f"{type(model).__name__}: e_min = {model.e_min!r} is in units of m g d of the bed's grain; "
                         f"eject through an ImpactModel (which knows the bed) or give e_min in J")


def _check_e_post(e_post):
    return np.ascontiguousarray(check_array("e_post", e_post, 0.0, math.inf, units="J"), dtype=float).ravel()


@dataclass(frozen=True, eq=False)
class ExtractionSequences:
    """All residuals and extractions of Ejection Model 2 for many impacts (flat arrays).

    Attributes
    ----------
    residual : array (M,) [J]
        e_k^res after each extraction, k = 1..N of each impact in turn.
    extracted : array (M,) [J]
        e_k^ex = e_{k-1}^res - e_k^res, Eq. (4.11).
    n_extractions : array (n_impacts,) of int64
        N of each impact (0 when e0_post < e_min).
    e_post : array (n_impacts,) [J]
    e_min : float [J]
    """

    residual: np.ndarray
    extracted: np.ndarray
    n_extractions: np.ndarray
    e_post: np.ndarray
    e_min: float

    @property
    def offsets(self) -> np.ndarray:
        """Start of each impact's extractions in the flat arrays (length n_impacts + 1)."""
        return np.concatenate([[0], np.cumsum(self.n_extractions)])

    @property
    def parent(self) -> np.ndarray:
        return np.repeat(np.arange(self.n_extractions.size), self.n_extractions)

    @property
    def step(self) -> np.ndarray:
        """k (1-based) of each flat entry."""
        off = self.offsets
        return np.arange(self.residual.size) - np.repeat(off[:-1], self.n_extractions) + 1

    @property
    def is_ejected(self) -> np.ndarray:
        """True for the extractions >= e_min (ejected grains)."""
        return self.extracted >= self.e_min

    @property
    def n_ejected(self) -> np.ndarray:
        """N_ej of each impact, the rebound included."""
        return np.bincount(self.parent[self.is_ejected], minlength=self.n_extractions.size)

    def normalised_residual(self, k: int) -> np.ndarray:
        """X_k = e_k^res / e0_post of the impacts with at least k extractions [1]."""
        sel = self.step == k
        return self.residual[sel] / self.e_post[self.parent[sel]]


@dataclass(frozen=True)
class EjectionSequential(Params):
    """Ejection Model 2: consecutive extractions of energy, §4.2.2-4.2.3 of the reference thesis.

    From e_0^res = e0_post, each step draws the new residual uniformly on
    (0, e_k^res) (Eq. 4.15) and extracts e_{k+1}^ex = e_k^res - e_{k+1}^res
    (Eq. 4.11); the sequence stops as soon as the residual is below ``e_min``
    (Eq. 4.12).  The extractions >= e_min are the leaving grains; the largest
    is the rebound (Eq. 4.13), the others follow in extraction order.  The last
    residual and the extractions below e_min are lost, so
    sum(ejected) <= e0_post (Eq. 4.6), and N_ej <= floor(e0_post / e_min)
    (Eq. 4.14).

    Attributes
    ----------
    e_min : float [J, or m g d]
        Minimum energy of a leaving grain, > 0.  Tables 5.2-5.3 use 5e-9 J,
        Table 5.1 5e-8 J.
    e_min_units : {"J", "mgd"}
        "J" (default, the thesis): e_min in joules.  "mgd": in units of
        m g d of the bed's mean grain (the energy that lifts it one diameter),
        the size-aware e_min of §5.2's last paragraph; an :class:`ImpactModel`
        turns it into joules for its bed.
    """

    PREFIX = "EjectionSequential"

    e_min: float = _e_min_field()
    e_min_units: str = _e_min_units_field()

    def kernel_spec(self):
        """(:data:`~trajdb.impact.kernels.EJECTION_SEQUENTIAL`, (e_min,)) of the compiled kernel
        (:func:`trajdb.impact.kernels.eject`); None while e_min is in units of m g d (the bed's
        :class:`ImpactModel` gives the model in joules)."""
        if self.e_min_units != "J":
            return None
        return EJECTION_SEQUENTIAL, np.array([float(self.e_min)])

    def _extract(self, e_post, rng, record):
        """The compiled extraction loop (:func:`trajdb.impact.kernels.extract`) on checked inputs."""
        with deferred_signals():
            return extract(e_post, float(self.e_min), record, *rng_pointers(rng))

    def eject(self, e_post: float, rng: np.random.Generator) -> np.ndarray:
        """Ejected energies of one impact [J], rebound first: :meth:`eject_many` of one impact (one
        ``rng.random()`` per extraction)."""
        check_rng(rng)
        _check_joules(self)
        r = float(check_scalar("e_post", e_post, 0.0, math.inf, units="J"))
        return self._extract(np.array([r]), rng, False)[0].copy()

    def eject_many(self, e_post, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Ejected energies of many impacts (numba kernel).

        Parameters
        ----------
        e_post : array (n,) [J]
            Energy left after dissipation, >= 0.
        rng : numpy.random.Generator

        Returns
        -------
        energies : array (M,) [J]
            Grouped by impact, rebound first in each group.
        parent : array (M,) of int64
            Impact index of each energy (non-decreasing).
        """
        check_rng(rng)
        _check_joules(self)
        energies, parent, _, _ = self._extract(_check_e_post(e_post), rng, False)
        return energies.copy(), parent.copy()

    def extraction_sequence(self, e_post: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Residuals and extractions of one impact [J] (Fig. 4.5): (e_k^res, e_k^ex), k = 1..N."""
        check_rng(rng)
        _check_joules(self)
        r = float(check_scalar("e_post", e_post, 0.0, math.inf, units="J"))
        ext, _, res, _ = self._extract(np.array([r]), rng, True)
        return res.copy(), ext.copy()

    def extraction_sequences(self, e_post, rng: np.random.Generator) -> ExtractionSequences:
        """Every residual and extraction of many impacts (numba kernel), see :class:`ExtractionSequences`."""
        check_rng(rng)
        _check_joules(self)
        e_post = _check_e_post(e_post)
        ext, _, res, counts = self._extract(e_post, rng, True)
        return ExtractionSequences(res.copy(), ext.copy(), counts, e_post, self.e_min)


@dataclass(frozen=True)
class EjectionEquipartition(Params):
    """Ejection Model 1: energy equi-ripartition, Eqs. (4.8)-(4.10) of the reference thesis.

    N_ej is uniform on {0, 1, ..., N_ej^max}, N_ej^max = floor(e0_post / e_min)
    (Eq. 4.8), and every leaving grain, the rebound first, gets e0_post / N_ej
    (Eq. 4.10).  Mean N_ej = N_ej^max / 2.

    Attributes
    ----------
    e_min : float [J, or m g d]
        Minimum energy of a leaving grain, > 0.
    e_min_units : {"J", "mgd"}
        As in :class:`EjectionSequential`.

    Notes
    -----
    N_ej^max grows like e0_post / e_min without bound: with e_min = 1e-9 J an
    impact leaving 1e-6 J may eject up to 1000 grains (§5.2 finds this model
    ejects too many grains).
    """

    PREFIX = "EjectionEquipartition"

    e_min: float = _e_min_field()
    e_min_units: str = _e_min_units_field()

    def kernel_spec(self):
        """None: no compiled kernel (its draws are numpy's ``integers``)."""
        return None

    def n_max(self, e_post) -> np.ndarray:
        """N_ej^max = floor(e0_post / e_min), Eq. (4.8), made safe against rounding so that
        e0_post / N_ej^max >= e_min holds in floating point too."""
        e_post = np.asarray(e_post, float)
        nmax = np.floor(e_post / self.e_min)
        bad = (nmax > 0) & (e_post / np.maximum(nmax, 1.0) < self.e_min)
        nmax = np.where(bad, nmax - 1, nmax)
        return nmax.astype(np.int64)

    def eject(self, e_post: float, rng: np.random.Generator) -> np.ndarray:
        """Ejected energies of one impact [J], all equal (Eq. 4.10); rebound first."""
        check_rng(rng)
        _check_joules(self)
        e = float(check_scalar("e_post", e_post, 0.0, math.inf, units="J"))
        n = int(rng.integers(0, int(self.n_max(e)) + 1))
        return np.full(n, e / n) if n else np.empty(0)

    def eject_many(self, e_post, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Ejected energies of many impacts (vectorised numpy); see :meth:`EjectionSequential.eject_many`."""
        check_rng(rng)
        _check_joules(self)
        e_post = _check_e_post(e_post)
        n = rng.integers(0, self.n_max(e_post) + 1)
        total = int(n.sum())
        if total > 50_000_000:
            logger.warning("EjectionEquipartition: %d grains from %d impacts (e_min = %g J)", total,
                           e_post.size, self.e_min)
        energies = np.repeat(e_post / np.maximum(n, 1), n)
        parent = np.repeat(np.arange(e_post.size, dtype=np.int64), n)
        return energies, parent
