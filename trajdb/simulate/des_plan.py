"""What every run of one (setup, trajectory model) of the discrete-event simulation (:mod:`trajdb.simulate.des`)
uses and no run changes, made once and kept while both are the same objects: the entrainment model and its
lifetimes, the lookup at the run's (d, u*, z0), the impact model's compiled kernels."""

from __future__ import annotations

import weakref

import numpy as np

from trajdb.setup import check_coverage
from trajdb.simulate.des_events import lifetimes

__all__ = ["Plan", "plan_of"]

#: the outputs of the trajectory model a growth uses
_FLIGHT_FIELDS = ("e0", "theta0", "phi0", "t_impact")


def _single_diameter(setup, ent):
    """The one grain diameter of the run [m] (Dirac bed, fluid grains ``ent`` from the same bed), else None."""
    from trajdb.beds import DiracDiameter

    beds = (getattr(setup.impact, "diameters", None), ent.diameters)
    if all(type(b) is DiracDiameter for b in beds) and beds[0].d == beds[1].d:
        return float(beds[0].d)
    return None


def _fixed_lookup(model, setup, ent):
    """The lookup specialised at the run's (d, u*, z0) (``TrajectoryLookup.fixed``) when every grain has one
    diameter: a table in cache, and the same answers whatever the lookup answered before; else None."""
    fixed = getattr(model, "fixed", None)
    d = _single_diameter(setup, ent)
    if fixed is None or d is None:
        return None
    return fixed(d, setup.flow.ustar, setup.flow.z0)


def _compiled_flights(fixed, fused):
    """What :func:`~trajdb.simulate.des_growth.grow_generations` needs to fly a growth's grains with the
    lookup's own kernel (the fixed lookup's ``kernel_grid()``, the outputs' rows, (d, u*, z0) as length-1
    arrays), for a fixed lookup with a table and an impact model with compiled kernels; else None (each
    generation is then a call of the trajectory model)."""
    grid_of = getattr(fixed, "kernel_grid", None)
    grid = grid_of() if fused is not None and callable(grid_of) else None
    if grid is None:
        return None
    from trajdb.lookup_args import _field_rows

    rows, names = _field_rows(_FLIGHT_FIELDS)
    which = np.array([names.index(k) for k in _FLIGHT_FIELDS], np.int64)
    return (grid, rows, which, np.array([fixed.d]), np.array([fixed.ustar]), np.array([fixed.z0]))


def _fused_impact(impact):
    """(kinds, parameters) of the impact model's compiled kernels (its ``kernel_spec()``, composed by
    :func:`~trajdb.simulate.des_growth.launch_impacts`), else None (the impact model is then called as it
    is)."""
    spec = getattr(impact, "kernel_spec", None)
    return spec() if callable(spec) else None


class Plan:
    """What every run of one (setup, trajectory model) uses and no run changes, made once (:func:`plan_of`):
    the entrainment model ``ent``, its lifetimes 1/f_wind(N) of Eq. (3.7) tabulated as far as N goes
    (``life``, never written), the lookup at the run's (d, u*, z0) (``fixed``, :func:`_fixed_lookup`), the
    impact model's compiled kernels (``fused``, :func:`_fused_impact`) and what flies a growth with the
    lookup's kernel (``compiled``, :func:`_compiled_flights`)."""

    __slots__ = ("ent", "life", "fixed", "fused", "compiled")

    def __init__(self, setup, model, ent=None, life=None):
        if ent is None:
            ent = setup.entrainment_model()
            life = np.asarray(lifetimes(ent, setup.flow.ustar, 0, min(setup.des.max_particles + 2, 1024)), float)
        self.ent, self.life = ent, life
        self.fused = _fused_impact(setup.impact)
        self.fixed = _fixed_lookup(model, setup, ent)
        self.compiled = _compiled_flights(self.fixed, self.fused)


#: the plan of the last (setup, model) (weak references to both, the plan's makers, the plan); the plan's fixed
#: lookup holds its lookup, so the last model run stays in memory until a run of another one replaces it
_KEPT: list = [None]


def plan_of(setup, model) -> Plan:
    """The :class:`Plan` of (setup, model), the model's coverage of the setup checked first
    (:func:`~trajdb.setup.check_coverage`): the last one made while setup and model are the same objects (a
    setup is frozen; a model is taken as unchanged between runs, its coverage and physics checked once),
    else made and kept in place of it.  Seeds run one after another share it (a few tenths of a
    millisecond a run); every run is the one a fresh plan gives."""
    makers = (_fused_impact, _fixed_lookup, _compiled_flights)
    kept = _KEPT[0]
    if kept is not None and kept[0]() is setup and kept[1]() is model and kept[2] == makers:
        return kept[3]
    check_coverage(setup, model)
    plan = Plan(setup, model)
    try:
        _KEPT[0] = (weakref.ref(setup), weakref.ref(model), makers, plan)
    except TypeError:  # not weakly referable: made for each run
        pass
    return plan
