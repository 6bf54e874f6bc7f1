"""trajdb: trajectories of windblown sand grains (reference thesis, Chapters 2-5)."""

from trajdb._version import __version__

from trajdb.physics import Physics, DEFAULT_PHYSICS  # noqa: E402
from trajdb.integrators.newmark import TimeStepRule, THESIS_RULE  # noqa: E402
from trajdb.trajectory import (DirectTrajectories, Integrator, TrajectoryModel, integrate,  # noqa: E402
                               trajectory_path)
from trajdb.grid import GridSpec, load_grid  # noqa: E402
from trajdb.database import build_database, open_database  # noqa: E402
from trajdb.surrogate import TrajectoryLookup  # noqa: E402

__all__ = ["__version__", "Physics", "DEFAULT_PHYSICS", "TimeStepRule", "THESIS_RULE",
           "Integrator", "integrate", "trajectory_path", "TrajectoryModel", "DirectTrajectories",
           "GridSpec", "load_grid", "build_database", "open_database", "TrajectoryLookup"]
