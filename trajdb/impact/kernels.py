"""Compiled kernels of the impact models: one kernel per role, and the parameter packs the models give them.

A model with a compiled kernel says so through its ``kernel_spec()``
(:class:`CompiledModel`): a small integer *kind* (which rule of its role)
and a float64 parameter array.  The role kernels below switch on the kind,
so each rule is written once, here, and every caller composes them: the
models' own methods (:meth:`~trajdb.impact.EjectionSequential.eject_many`,
:meth:`~trajdb.impact.DissipationUniform.dissipate`,
:meth:`~trajdb.impact.EjectionAngles.sample`) and the discrete-event
simulation's fused generation kernel (:func:`impact_grains`, in the order of
:meth:`~trajdb.impact.ImpactModel.impact`).  A model without a spec
(``kernel_spec()`` returns None) is called through its Python methods.

The kernels draw through the bit generator's ``next_double`` (``nd(st)``,
:func:`rng_pointers`): the Generator's own stream, the same numbers as its
``random()``, so a kernel and numpy's ``lo + (hi - lo) * rng.random(n)`` or
``rng.uniform(lo, hi, n)`` give the same bits and leave the Generator in the
same state.

Roles and kinds:

* dissipation (:func:`dissipate`): :data:`DISSIPATION_UNIFORM` (Dissipation
  Model 1, Eq. 4.2), parameters (alpha_inf, alpha_sup); the draw of alpha
  between two bounds (:func:`alpha_of`) serves every dissipation model;
* ejection (:func:`eject`, :func:`extract`): :data:`EJECTION_SEQUENTIAL`
  (Ejection Model 2, §4.2.2), parameters (e_min [J],);
* angles (:func:`angles`): :data:`ANGLES_UNIFORM` (Eq. 4.7), parameters
  (theta_lo, theta_hi - theta_lo, phi_lo, phi_hi - phi_lo) [degree];
* diameters of the bed's grains (:func:`bed_diameters`):
  :data:`DIAMETERS_DIRAC`, parameters (d [m],) (draws nothing).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from trajdb._jit import jit

__all__ = ["CompiledModel", "rng_pointers", "bed_kernel_spec", "DISSIPATION_UNIFORM", "EJECTION_SEQUENTIAL",
           "ANGLES_UNIFORM", "DIAMETERS_DIRAC", "alpha_of", "alpha_between", "dissipate", "extract", "eject",
           "angles", "bed_diameters", "place_diameters", "impact_grains"]

DISSIPATION_UNIFORM = 1
EJECTION_SEQUENTIAL = 1
ANGLES_UNIFORM = 1
DIAMETERS_DIRAC = 1


@runtime_checkable
class CompiledModel(Protocol):
    """A model part (dissipation, ejection, angles, bed, or a whole impact model) that may have a compiled
    kernel."""

    def kernel_spec(self):  # pragma: no cover - protocol
        """(kind, float64 parameters) of its role's kernel (a whole :class:`~trajdb.impact.ImpactModel`:
        (kinds, parameter arrays) of its four roles), or None when it has no compiled kernel."""
        ...


def rng_pointers(rng):
    """(next_double, state address) of a Generator's bit generator, for the kernels: the Generator's own
    stream (``nd(st)`` is its next ``random()``), passed for a fraction of what a Generator argument costs
    to unbox.  The Generator must outlive their use."""
    c = rng.bit_generator.ctypes
    return c.next_double, c.state_address


def bed_kernel_spec(bed):
    """(kind, parameters) of a bed's diameter kernel, or None: the bed's own ``kernel_spec()`` when it has
    one; a one-diameter bed (:class:`~trajdb.beds.DiracDiameter`, whose sample draws nothing) is
    :data:`DIAMETERS_DIRAC`."""
    spec = getattr(bed, "kernel_spec", None)
    if callable(spec):
        return spec()
    from trajdb.beds import DiracDiameter

    if type(bed) is DiracDiameter:
        return DIAMETERS_DIRAC, np.array([float(bed.d)])
    return None


# --------------------------------------------------------------------------
# Dissipation
# --------------------------------------------------------------------------

@jit
def alpha_of(lo, hi, u):
    """alpha ~ U(lo, hi) as lo + (hi - lo) u, u ~ U[0, 1) (so alpha < hi): the dissipation models' draw
    (Eqs. 4.2, 4.3) [1]."""
    return lo + (hi - lo) * u


@jit
def alpha_between(lo, hi, nd, st):
    """alpha of every impact between its bounds (:func:`alpha_of`), one draw per impact in order [1]."""
    n = lo.size
    out = np.empty(n)
    for i in range(n):
        out[i] = alpha_of(lo[i], hi[i], nd(st))
    return out


@jit
def dissipate(kind, par, e0, nd, st):
    """e0_post = alpha e0 of every impact [J] (Eq. 4.1), one alpha drawn per impact in order.
    :data:`DISSIPATION_UNIFORM`: alpha between the fixed bounds (alpha_inf, alpha_sup) = par (Dissipation
    Model 1, Eq. 4.2)."""
    if kind != DISSIPATION_UNIFORM:
        raise ValueError("dissipate: unknown kind")
    n = e0.size
    out = np.empty(n)
    for i in range(n):
        out[i] = alpha_of(par[0], par[1], nd(st)) * e0[i]
    return out


# --------------------------------------------------------------------------
# Ejection Model 2: the extraction loop
# --------------------------------------------------------------------------

@jit
def _extract_into(e_post, e_min, record, i, m, energies, parent, residual, n_ej, nd, st, fs, js):
    """Ejection Model 2 for impacts i, i+1, ... into the buffers from entry m, until done or out of room;
    returns (next impact, m).

    From r = e0_post, while r >= e_min: the new residual r' = r u, u ~ U[0, 1)
    (Eq. 4.15), the extraction r - r' (Eq. 4.11), r = r'.  Without ``record``
    the extractions >= e_min are kept, the largest (the first of equals)
    moved first: it is the rebound (Eq. 4.13); with ``record`` every
    extraction is kept, in order, with its residual in ``residual``.
    ``n_ej[i]`` is the number kept.  Out of room within an impact, its state
    (residual, largest so far, its first entry, the largest's entry) is left
    in ``fs``/``js`` (``js[0] = 1``) and the next call goes on from there,
    before any further draw; the buffers are never reallocated here, which
    keeps the loop fast.
    """
    n = e_post.size
    cap = energies.size
    while i < n:
        if js[0]:
            r, emax, start, imax = fs[0], fs[1], js[1], js[2]
            js[0] = 0
        else:
            r, emax, start, imax = e_post[i], -1.0, m, -1
        while r >= e_min:
            if m == cap:
                fs[0], fs[1], js[0], js[1], js[2] = r, emax, 1, start, imax
                return i, m
            r_new = r * nd(st)  # residual ~ U(0, r), Eq. (4.15)
            ex = r - r_new  # extraction, Eq. (4.11)
            if record:
                energies[m] = ex
                residual[m] = r_new
                parent[m] = i
                m += 1
            elif ex >= e_min:
                energies[m] = ex
                parent[m] = i
                if ex > emax:
                    emax = ex
                    imax = m
                m += 1
            r = r_new
        if imax > start:  # the largest is the rebound, Eq. (4.13), and goes first
            tmp = energies[start]
            energies[start] = energies[imax]
            energies[imax] = tmp
        n_ej[i] = m - start
        i += 1
    return i, m


@jit
def _longer(a, m):
    """``a`` twice as long, its first ``m`` entries kept."""
    b = np.empty(2 * a.size, a.dtype)
    b[:m] = a[:m]
    return b


@jit
def extract(e_post, e_min, record, nd, st):
    """Ejection Model 2 for every impact (:func:`_extract_into`): (energies, parent impact, residuals,
    count per impact); without ``record`` the ejected energies, rebound first in each impact, and no
    residuals; with it every extraction and its residual.  The arrays are views of the buffers."""
    n = e_post.size
    cap = max(64, 4 * n)
    energies = np.empty(cap)
    parent = np.empty(cap, np.int64)
    residual = np.empty(cap if record else 0)
    n_ej = np.zeros(n, np.int64)
    fs = np.zeros(2)
    js = np.zeros(3, np.int64)
    i, m = _extract_into(e_post, e_min, record, 0, 0, energies, parent, residual, n_ej, nd, st, fs, js)
    while i < n:  # out of room: twice as much, and on
        energies = _longer(energies, m)
        parent = _longer(parent, m)
        if record:
            residual = _longer(residual, m)
        i, m = _extract_into(e_post, e_min, record, i, m, energies, parent, residual, n_ej, nd, st, fs, js)
    return energies[:m], parent[:m], residual[:m], n_ej


@jit
def eject(kind, par, e_post, nd, st):
    """The grains leaving every impact: (energies [J], parent impact, N_ej per impact), rebound first in
    each impact.  :data:`EJECTION_SEQUENTIAL`: Ejection Model 2 with e_min = par[0] [J] (:func:`extract`)."""
    if kind != EJECTION_SEQUENTIAL:
        raise ValueError("eject: unknown kind")
    energies, parent, _, n_ej = extract(e_post, par[0], False, nd, st)
    return energies, parent, n_ej


# --------------------------------------------------------------------------
# Angles and diameters of the leaving grains
# --------------------------------------------------------------------------

@jit
def angles(kind, par, theta, phi, nd, st):
    """Fill ``theta`` and ``phi`` [degree] (theta1, phi1 of as many leaving grains).  :data:`ANGLES_UNIFORM`
    (Eq. 4.7): theta1 = theta_lo + (theta_hi - theta_lo) u of every grain, then phi1 likewise (numpy's
    ``uniform``)."""
    if kind != ANGLES_UNIFORM:
        raise ValueError("angles: unknown kind")
    for k in range(theta.size):
        theta[k] = par[0] + par[1] * nd(st)
    for k in range(phi.size):
        phi[k] = par[2] + par[3] * nd(st)


@jit
def bed_diameters(kind, par, n):
    """``n`` diameters of grains from the bed [m].  :data:`DIAMETERS_DIRAC`: all par[0], nothing drawn."""
    if kind != DIAMETERS_DIRAC:
        raise ValueError("bed_diameters: unknown kind")
    return np.full(n, par[0])


@jit
def place_diameters(parent, d0, d_bed, d):
    """Fill ``d`` with the diameters of the leaving grains (``parent``: impact of each, grouped): the
    rebound (the first of its impact) keeps its impactor's diameter ``d0``, the ejecta take the bed's
    ``d_bed`` in order."""
    prev = -1
    j = 0
    for k in range(parent.size):
        i = parent[k]
        if i != prev:
            d[k] = d0[i]
        else:
            d[k] = d_bed[j]
            j += 1
        prev = i


@jit
def impact_grains(kinds, pars, e0, d0, nd, st):
    """Many impacts with the four role kernels, in the order of :meth:`~trajdb.impact.ImpactModel.impact`:
    dissipation of every impact, the ejections impact after impact, theta1 then phi1 of every grain, the
    bed's diameters of the ejecta (the rebound keeps ``d0``).  ``kinds``/``pars``: the roles' kinds and
    parameters (dissipation, ejection, angles, bed; :meth:`~trajdb.impact.ImpactModel.kernel_spec`).

    Returns (rows, parent, N_ej per impact): ``rows`` (5, M) holds e1 [J], theta1, phi1 [degree] and d [m]
    of the M leaving grains in rows 1-4; row 0 is left to the caller (the DES's launch times).
    """
    e_post = dissipate(kinds[0], pars[0], e0, nd, st)
    energies, parent, n_ej = eject(kinds[1], pars[1], e_post, nd, st)
    m = energies.size
    rows = np.empty((5, m))
    rows[1] = energies
    angles(kinds[2], pars[2], rows[2], rows[3], nd, st)
    n_reb = 0
    for i in range(n_ej.size):
        if n_ej[i] > 0:
            n_reb += 1
    place_diameters(parent, d0, bed_diameters(kinds[3], pars[3], m - n_reb), rows[4])
    return rows, parent, n_ej
