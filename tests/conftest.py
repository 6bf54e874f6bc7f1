import os
import shutil
import tempfile

import numpy as np
import pytest


def pytest_configure(config):
    """The lookup's table cache (trajdb.lookup_cache) in a folder of this test run, not the user's ~/.cache
    (set before any test, so the CLI subprocesses inherit it)."""
    if "TRAJDB_CACHE_DIR" not in os.environ:
        config._trajdb_cache = tempfile.mkdtemp(prefix="trajdb-test-cache-")
        os.environ["TRAJDB_CACHE_DIR"] = config._trajdb_cache


def pytest_unconfigure(config):
    folder = getattr(config, "_trajdb_cache", None)
    if folder:
        shutil.rmtree(folder, ignore_errors=True)
        os.environ.pop("TRAJDB_CACHE_DIR", None)


def interrupt_after(cmd, delay: float, timeout: float, cwd=None):
    """Start ``cmd``, send it SIGINT after ``delay`` s and wait up to ``timeout`` s: (return code, stderr,
    seconds from the signal to the exit), or None when it hung (then killed).  In the child SIGINT has its
    default action, as a terminal delivers it, even if this test run was started with SIGINT ignored (a
    background job of a non-interactive shell), so Python installs its handler."""
    import signal
    import subprocess
    import time

    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=cwd,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    time.sleep(delay)
    proc.send_signal(signal.SIGINT)
    t0 = time.monotonic()
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        return None
    return proc.returncode, err, time.monotonic() - t0


@pytest.fixture
def rng():
    return np.random.default_rng(20261214)


def table21_random(rng, n, phi_range=(-180.0, 180.0), z0_log_range=(-4.0, -2.0)):
    """Random ejections over the Table 2.1 ranges (log-uniform e1 and z0)."""
    return dict(
        e1=10 ** rng.uniform(-9, -5, n),
        theta1=rng.uniform(10, 80, n),
        phi1=rng.uniform(*phi_range, n),
        d=rng.uniform(2e-4, 1e-3, n),
        ustar=rng.uniform(0.2, 0.7, n),
        z0=10 ** rng.uniform(*z0_log_range, n),
    )


# ---------------------------------------------------------------------------
# A small surrogate database for the simulator tests, built once per test run,
# and only when a test asks for it (so `make test` on a fresh clone, with no
# data/ built, runs those tests instead of skipping them, and a single
# unrelated test file does not pay for it).  Same ranges as
# pipelines/surrogate.toml, coarser in d and u* (nodes at the standard setups'
# d = 5e-4 m and u* = 0.5 m/s).
# ---------------------------------------------------------------------------

def _sim_grid():
    from trajdb.grid import GridSpec

    return GridSpec(e1=tuple(np.geomspace(1e-9, 1e-5, 37)), theta1=tuple(np.arange(10.0, 80.1, 5.0)),
                    phi1=tuple(np.arange(0.0, 90.1, 10.0)), d=(2e-4, 5e-4, 1e-3), ustar=(0.2, 0.5, 0.7),
                    z0=(1e-3,), name="test_surrogate")


@pytest.fixture(scope="session")
def sim_database(tmp_path_factory):
    """Path of the small surrogate database of the simulator tests (built on first use)."""
    from trajdb.database import build_database

    path = tmp_path_factory.mktemp("sim-database") / "test_surrogate.nc"
    build_database(_sim_grid(), path, method="adaptive", scheduler="synchronous", progress=False)
    return path


@pytest.fixture(scope="session")
def lookup(sim_database):
    """The trajectory lookup of the simulator tests, on :func:`sim_database`."""
    from trajdb.setup import TrajectoryConfig, trajectory_model

    return trajectory_model(TrajectoryConfig(database=str(sim_database)))


class StandInModel:
    """Base of the tests' stand-in trajectory models: the whole ``TrajectoryModel`` face.

    Subclasses define ``impact_arrays``; ``impact`` wraps it in a Dataset,
    ``ranges`` is unbounded and ``describe`` names the class.
    """

    def impact_arrays(self, e1, theta1, phi1, d, ustar, z0, fields=None):  # pragma: no cover - abstract
        raise NotImplementedError

    def impact(self, e1, theta1, phi1, d, ustar, z0):
        import xarray as xr

        res = self.impact_arrays(e1, theta1, phi1, d, ustar, z0)
        return xr.Dataset({k: ("trajectory", np.asarray(v)) for k, v in res.items()})

    def ranges(self):
        return {}

    def describe(self):
        return {"trajectory_model": type(self).__name__, "trajectory_model_repr": repr(self)}
