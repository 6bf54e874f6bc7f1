"""The simulators behind one table: how each is set up, run over seeds and summarised.

Every simulator is a :class:`Simulator` in :data:`SIMULATORS`, keyed by its
name: ``"genealogy"`` (Algorithm 2), ``"des"`` (Algorithm 3),
``"des_feedback"`` (Algorithm 3 with wind feedback) and ``"saltation"``
(Algorithm 1).  :func:`simulator_for` picks the one of a loaded setup (its
``setup.algorithm``; a DES setup with ``flow.feedback = "kok2009"`` is the
feedback DES).  Callers (the sweep, the command line, the studies) ask the
entry instead of branching on the algorithm's name::

    sim = simulator_for(setup)
    seeds = sim.seeds(root_seed, n)          # the one seed rule, per_run_seeds
    runs = [sim.run(setup, model, s) for s in seeds]
    ds = sim.combine(runs)

Seeds.  Run i of n gets its seed from :func:`trajdb.simulate.common.per_run_seeds`
with the simulator's ``seed_policy``: ``"spawn"``
(``SeedSequence(root_seed).spawn(n)[i]``, the samplers) or ``"offset"``
(the integer ``root_seed + i``, Algorithm 1, whose runs are addressed by an
integer seed in checkpoints and on the command line).

The simulators are imported when an entry is used, so importing this table
costs nothing.  The validation paths (``trajdb validate-sim``) build on the
simulators and live a layer above, in :mod:`trajdb.simulate.validation`
(:data:`~trajdb.simulate.validation.VALIDATION_PATHS`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import xarray as xr

from trajdb.simulate.common import DEFAULT_ROOT_SEED, per_run_seeds, seed_streams_text

__all__ = ["Simulator", "SIMULATORS", "get_simulator", "simulator_for", "simulator_names"]


# --------------------------------------------------------------------------
# Each simulator's functions (module level: they travel to worker processes by name)
# --------------------------------------------------------------------------

def _run_genealogy(setup, model, rng, record):
    from trajdb.simulate.genealogy import simulate_genealogy

    return simulate_genealogy(setup, model, rng, record_grains=record)


def _run_des(setup, model, rng, record):
    from trajdb.simulate.des import simulate_des

    return simulate_des(setup, model, rng, record_events=record)


def _run_des_feedback(setup, model, rng, record):
    from trajdb.simulate.des_feedback import simulate_des_feedback

    return simulate_des_feedback(setup, model, rng)


def _run_saltation(setup, model, rng, record, seed=None):
    from trajdb.simulate.saltation.runner import simulate_saltation

    return simulate_saltation(setup, None, rng, seed=seed)


def _combine_genealogy(runs):
    from trajdb.simulate.genealogy import combine_genealogies

    return combine_genealogies(runs)


def _combine_des(runs):
    from trajdb.simulate.des_events import combine_des

    return combine_des(runs)


def _combine_des_feedback(runs):
    from trajdb.simulate.des_feedback import combine_des_feedback

    return combine_des_feedback(runs)


def _combine_saltation(runs):
    from trajdb.simulate.saltation.runner import combine_saltation

    return combine_saltation(runs)


def _units_des():
    from trajdb.simulate.des_events import _SUMMARY_ATTRS

    return dict(_SUMMARY_ATTRS)


def _units_des_feedback():
    from trajdb.simulate.des_feedback import SUMMARY_UNITS

    return dict(SUMMARY_UNITS)


def _units_saltation():
    return {"Q": ("kg m-1 s-1", "total horizontal mass flux Q"),
            "saltation_height": ("m", "height below which half of Q flows"),
            "steady_state": ("1", "1 if the run reached a steady state"),
            "particle_steps": ("1", "grain-steps computed")}


# --------------------------------------------------------------------------
# The table
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class Simulator:
    """One simulator: what it runs, how its runs are seeded, combined and summarised.

    Attributes
    ----------
    name : str
        Key in :data:`SIMULATORS`.
    algorithm : str
        The ``setup.algorithm`` of its setups (:func:`trajdb.setup.load_setup`).
    description : str
    needs_model : bool
        Whether a run takes a trajectory model (built from the setup's ``[trajectory]``).
    seed_policy : {"spawn", "offset"}
        How run i of n gets its seed (:func:`trajdb.simulate.common.per_run_seeds`).
    default_root_seed
        The root seed when the caller gives none.
    record_what : str
        What ``record=True`` keeps in a run (the event log, the grains), or "".
    simulate : callable
        ``simulate(setup, model, rng, record)``: one run (module level, so it travels to worker
        processes, :func:`trajdb.simulate.common.run_seeds`).
    """

    name: str
    algorithm: str
    description: str
    needs_model: bool
    seed_policy: str
    default_root_seed: Any
    record_what: str
    simulate: Callable
    _combine: Callable
    _units: Callable[[], dict]

    # -- seeds ---------------------------------------------------------------
    def root(self, root_seed=None):
        """``root_seed``, or the simulator's default root when it is None."""
        return self.default_root_seed if root_seed is None else root_seed

    def seeds(self, root_seed, n: int) -> list:
        """The seeds of runs 0..n-1 (:func:`~trajdb.simulate.common.per_run_seeds`)."""
        return per_run_seeds(self.root(root_seed), n, self.seed_policy)

    @property
    def seed_streams(self) -> str:
        """The seed rule in words, for the provenance."""
        return seed_streams_text(self.seed_policy)

    # -- runs ----------------------------------------------------------------
    def run(self, setup, model, seed, *, record: bool = False) -> xr.Dataset:
        """One run of ``setup`` with the Generator of ``seed`` (one of :meth:`seeds`)."""
        rng = np.random.default_rng(seed)
        if self.seed_policy == "offset":
            return self.simulate(setup, model, rng, record, seed=int(seed))
        return self.simulate(setup, model, rng, record)

    def combine(self, runs) -> xr.Dataset:
        """The runs of one setup stacked along ``seed``, in seed order."""
        return self._combine(list(runs))

    @property
    def summary_units(self) -> dict[str, tuple[str, str]]:
        """Summary numbers of a run (its global attributes): name -> (units, long name)."""
        return self._units()


SIMULATORS: dict[str, Simulator] = {s.name: s for s in (
    Simulator("genealogy", "genealogy", "genealogy tree (Algorithm 2)", True, "spawn", DEFAULT_ROOT_SEED,
              "grains", _run_genealogy, _combine_genealogy, dict),
    Simulator("des", "des", "discrete-event simulation (Algorithm 3)", True, "spawn", DEFAULT_ROOT_SEED,
              "events", _run_des, _combine_des, _units_des),
    Simulator("des_feedback", "des", "discrete-event simulation with wind feedback (Algorithm 3 + Kok & Renno "
              "2009)", True, "spawn", DEFAULT_ROOT_SEED, "", _run_des_feedback, _combine_des_feedback,
              _units_des_feedback),
    Simulator("saltation", "saltation", "Lagrangian saltation in a periodic box (Algorithm 1)", False, "offset", 0,
              "", _run_saltation, _combine_saltation, _units_saltation),
)}


def simulator_names() -> list[str]:
    """Names in :data:`SIMULATORS`."""
    return list(SIMULATORS)


def get_simulator(name: str) -> Simulator:
    """The entry of ``name``; a ValueError naming the known ones otherwise."""
    try:
        return SIMULATORS[name]
    except KeyError:
        raise ValueError(f"simulator {name!r} is not known; allowed: {sorted(SIMULATORS)}") from None


def simulator_for(setup) -> Simulator:
    """The simulator of a loaded setup: its ``setup.algorithm``, the feedback DES for a DES with feedback."""
    algorithm = getattr(setup, "ALGORITHM", None)
    if algorithm == "des" and getattr(getattr(setup, "flow", None), "feedback", "none") != "none":
        return SIMULATORS["des_feedback"]
    for s in SIMULATORS.values():
        if s.algorithm == algorithm:
            return s
    raise ValueError(f"setup {getattr(setup, 'name', setup)!r}: algorithm {algorithm!r} has no simulator; "
                     f"allowed: {sorted({s.algorithm for s in SIMULATORS.values()})}")

