"""The setup layer: every simulator's configuration as frozen, validated data.

* :mod:`~trajdb.setup.schema`: fields that declare their units and ranges, one
  generic validator, sections and setups built from mappings;
* :mod:`~trajdb.setup.overrides`: dotted-key overrides and the command line's
  ``--set KEY=VALUE`` (TOML is read and written by :mod:`trajdb.io`);
* :mod:`~trajdb.setup.common`: the wind, lifted grains, the trajectory model
  (:func:`trajectory_model`, the one factory) and :func:`check_coverage`;
* :mod:`~trajdb.setup.samplers`, :mod:`~trajdb.setup.saltation`: the setups of
  Algorithms 2-3 and 1;
* :mod:`~trajdb.setup.load`: :func:`load_setup`, the one loader;
* :mod:`~trajdb.setup.sweeps`: :func:`load_sweep`, lists of overrides of a base setup.
"""

from trajdb.setup.common import (FlowConfig, LiftedGrains, TrajectoryConfig, ValidationConfig, check_coverage,
                                 trajectory_model)
from trajdb.setup.load import SETUPS, load_des_config, load_genealogy_config, load_saltation_config, load_setup
from trajdb.paths import DEFAULT_DATABASE, TABLE21_DATABASE, resolve_database
from trajdb.setup.saltation import SaltationConfig
from trajdb.setup.samplers import DESConfig, GenealogyConfig
from trajdb.setup.schema import Section, Setup
from trajdb.setup.sweeps import Sweep, SweepCase, SweepPanel, load_sweep
from trajdb.io import read_toml, to_toml
from trajdb.setup.overrides import apply_overrides, parse_assignments

__all__ = [
    "Section", "Setup", "SETUPS", "load_setup", "load_genealogy_config", "load_des_config", "load_saltation_config",
    "GenealogyConfig", "DESConfig", "SaltationConfig", "FlowConfig", "LiftedGrains", "TrajectoryConfig",
    "ValidationConfig", "trajectory_model", "check_coverage", "DEFAULT_DATABASE", "TABLE21_DATABASE",
    "resolve_database", "Sweep", "SweepCase", "SweepPanel", "load_sweep", "apply_overrides", "parse_assignments",
    "read_toml", "to_toml",
]
