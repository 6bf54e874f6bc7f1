"""Simulators of the number of saltating grains: Algorithms 2 and 3 of the reference thesis.

* :mod:`trajdb.simulate.genealogy`: the genealogy tree (Algorithm 2, §3.2.1,
  §5.3), :func:`run_genealogy` and :func:`simulate_genealogy`;
* :mod:`trajdb.simulate.des`: the discrete-event simulation (Algorithm 3,
  §3.2.2, §5.4), :func:`run_des` and :func:`simulate_des`;
* :mod:`trajdb.simulate.config`: their setups, frozen and validated, from TOML
  (``pipelines/table52.toml``, ``pipelines/table53.toml``, sweeps in
  ``pipelines/sweeps/``);
* :mod:`trajdb.simulate.validation`: the validation path, the lookup against
  direct integration (:func:`validate_sim`).

The simulators take any object with the
:class:`~trajdb.trajectory.TrajectoryModel` face and an explicit
``numpy.random.Generator``; several seeds run with streams from
``numpy.random.SeedSequence(root_seed).spawn(n)``.
"""

from trajdb.simulate.config import (
    DEFAULT_DATABASE,
    DESConfig,
    GenealogyConfig,
    load_config,
    load_des_config,
    load_genealogy_config,
    load_sweep,
)
from trajdb.simulate.des import combine_des, des_summary, run_des, simulate_des, simulate_des_reference
from trajdb.simulate.genealogy import DEFAULT_ROOT_SEED, combine_genealogies, run_genealogy, simulate_genealogy
from trajdb.simulate.validation import validate_sim, validation_markdown, write_sim_validation

__all__ = [
    "DEFAULT_DATABASE",
    "DEFAULT_ROOT_SEED",
    "GenealogyConfig",
    "DESConfig",
    "load_config",
    "load_genealogy_config",
    "load_des_config",
    "load_sweep",
    "simulate_genealogy",
    "run_genealogy",
    "combine_genealogies",
    "simulate_des",
    "simulate_des_reference",
    "run_des",
    "combine_des",
    "des_summary",
    "validate_sim",
    "validation_markdown",
    "write_sim_validation",
]
