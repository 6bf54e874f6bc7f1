"""trajdb: trajectories of windblown sand grains (reference thesis, Chapters 2-5).

The names below are imported on first use (PEP 562), so ``import trajdb`` and
the ``trajdb`` command start fast and a Ctrl-C during start-up lands in the
command's own handler.
"""

from trajdb._version import __version__

_EXPORTS = {
    "Physics": "trajdb.physics", "DEFAULT_PHYSICS": "trajdb.physics",
    "TimeStepRule": "trajdb.integrators.newmark", "THESIS_RULE": "trajdb.integrators.newmark",
    "DirectTrajectories": "trajdb.trajectory", "Integrator": "trajdb.trajectory",
    "TrajectoryModel": "trajdb.trajectory", "integrate": "trajdb.trajectory", "trajectory_path": "trajdb.flight_path",
    "GridSpec": "trajdb.grid", "load_grid": "trajdb.grid",
    "build_database": "trajdb.database", "open_database": "trajdb.database",
    "TrajectoryLookup": "trajdb.surrogate",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'trajdb' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
