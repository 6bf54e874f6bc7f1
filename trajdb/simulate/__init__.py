"""The simulators: Algorithms 1, 2 and 3 of the reference thesis.

* :mod:`trajdb.simulate.genealogy`: the genealogy tree (Algorithm 2, §3.2.1,
  §5.3), :func:`run_genealogy` and :func:`simulate_genealogy`;
* :mod:`trajdb.simulate.des`: the discrete-event simulation (Algorithm 3,
  §3.2.2, §5.4), :func:`run_des` and :func:`simulate_des`, with its event log
  (:mod:`~trajdb.simulate.des_events`) and the one-event-at-a-time reference
  (:mod:`~trajdb.simulate.des_reference`);
* :mod:`trajdb.simulate.saltation`: the Lagrangian saltation simulation in a
  periodic box (Algorithm 1, §3.1, §5.1-5.2), :func:`run_saltation`;
* :mod:`trajdb.simulate.des_feedback`: Algorithm 3 with wind feedback on a
  wind family, :func:`~trajdb.simulate.des_feedback.simulate_des_feedback`;
* :mod:`trajdb.simulate.feedback`: the wind-feedback rules Algorithm 1 and the
  feedback DES share (the counted stress, its average, u*_s, the steady test);
* :mod:`trajdb.simulate.common`: what they share (flights from a trajectory
  model, the one seed rule :func:`~trajdb.simulate.common.per_run_seeds`, runs
  over seeds, provenance);
* :mod:`trajdb.simulate.registry`: every simulator as one entry (setup, runs
  over seeds, combination, summary, validation) for the sweep, the studies and
  the command line;
* :mod:`trajdb.simulate.validation`: the validation path of Algorithms 2-3,
  the lookup against direct integration (:func:`validate_sim`).

Their setups are in :mod:`trajdb.setup`.  Algorithms 2 and 3 take any object
with the :class:`~trajdb.trajectory.TrajectoryModel` face and an explicit
``numpy.random.Generator``; several seeds run with streams from
``numpy.random.SeedSequence(root_seed).spawn(n)``.
"""

from trajdb.simulate.common import DEFAULT_ROOT_SEED
from trajdb.simulate.des import run_des, simulate_des
from trajdb.simulate.des_events import combine_des, des_summary
from trajdb.simulate.des_reference import simulate_des_reference
from trajdb.simulate.genealogy import combine_genealogies, run_genealogy, simulate_genealogy
from trajdb.simulate.saltation import run_saltation
from trajdb.simulate.validation import validate_sim, validation_markdown, write_sim_validation

__all__ = [
    "DEFAULT_ROOT_SEED",
    "simulate_genealogy",
    "run_genealogy",
    "combine_genealogies",
    "simulate_des",
    "simulate_des_reference",
    "run_des",
    "combine_des",
    "des_summary",
    "run_saltation",
    "validate_sim",
    "validation_markdown",
    "write_sim_validation",
]
