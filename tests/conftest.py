import math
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


def interrupt_after(cmd, delay: float, timeout: float, cwd=None, must_be_running: bool = False):
    """Start ``cmd``, send it SIGINT after ``delay`` s and wait up to ``timeout`` s: (return code, stderr,
    seconds from the signal to the exit), or None when it hung (then killed).  In the child SIGINT has its
    default action, as a terminal delivers it, even if this test run was started with SIGINT ignored (a
    background job of a non-interactive shell), so Python installs its handler.

    With ``must_be_running`` a command that has already exited when the signal is due fails the test
    (it would test nothing): the command is too short for the delay.
    """
    import signal
    import subprocess
    import time

    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=cwd,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    time.sleep(delay)
    if must_be_running and proc.poll() is not None:
        _, err = proc.communicate()
        pytest.fail(f"{' '.join(map(str, cmd))} exited (code {proc.returncode}) within "
                    f"{delay} s, before the SIGINT it should handle: make the command longer. {err[-500:]}")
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
    ``ranges`` is unbounded and ``describe`` names the class.  The stand-ins
    of every test file are defined below, once.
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


class FixedFlight(StandInModel):
    """Every flight lasts ``tau`` seconds and keeps its energy times ``gain``."""

    def __init__(self, tau=0.1, gain=1.0):
        self.tau = tau
        self.gain = gain

    def impact_arrays(self, e1, theta1, phi1, d, ustar, z0, fields=None):
        n = np.size(e1)
        return {"e0": self.gain * np.asarray(e1, float), "theta0": np.full(n, 60.0), "phi0": np.zeros(n),
                "t_impact": np.full(n, self.tau), "x_impact": np.zeros(n), "y_impact": np.zeros(n),
                "z_max": np.zeros(n), "status": np.zeros(n, np.int8)}


class ChaoticFlight(StandInModel):
    """Flights that differ (t_impact ~ sqrt(e1)) and sometimes do not land (theta1 > 79): streams that
    interleave.  Only +, *, %, sqrt: the same bits on every machine."""

    def __init__(self, tau=0.03, gain=1.3):
        self.tau = tau
        self.gain = gain

    def impact_arrays(self, e1, theta1, phi1, d, ustar, z0, fields=None):
        e1, theta1 = np.asarray(e1, float), np.asarray(theta1, float)
        n = e1.size
        return {"e0": self.gain * e1, "theta0": 20.0 + theta1 % 60.0, "phi0": 0.5 * np.asarray(phi1, float),
                "t_impact": self.tau * np.sqrt(e1 / 1e-7), "x_impact": np.zeros(n), "y_impact": np.zeros(n),
                "z_max": np.zeros(n), "status": np.where(theta1 > 79.0, 1, 0).astype(np.int8)}


class VacuumModel(StandInModel):
    """No gain, a fixed impact angle, the vacuum flight time; counts its calls."""

    def __init__(self, gain=1.0, theta0=60.0):
        self.gain = gain
        self.theta0 = theta0
        self.calls = 0

    def impact_arrays(self, e1, theta1, phi1, d, ustar, z0, fields=None):
        self.calls += 1
        e1 = np.asarray(e1, float)
        m = 2650.0 * math.pi / 6 * np.asarray(d, float) ** 3
        v = np.sqrt(2 * e1 / m)
        t = 2 * v * np.cos(np.deg2rad(theta1)) / 9.81
        n = e1.size
        return {"e0": self.gain * e1, "theta0": np.full(n, self.theta0), "phi0": np.zeros(n),
                "t_impact": t, "x_impact": np.zeros(n), "y_impact": np.zeros(n), "z_max": np.zeros(n),
                "status": np.zeros(n, np.int8)}

    def impact(self, *args):  # pragma: no cover - the fast path is used
        raise AssertionError("impact_arrays should be used")

    def describe(self):
        return {"trajectory_model": "VacuumModel", "trajectory_model_repr": repr(self)}


class SpyModel(VacuumModel):
    """Reports narrow database ranges and fails if asked for any flight."""

    def ranges(self):
        return {"e1": (1e-9, 1e-5), "theta1": (10.0, 80.0), "phi1": (-90.0, 90.0), "d": (2e-4, 1e-3),
                "ustar": (0.2, 0.7), "z0": (1e-3, 1e-3)}

    def impact_arrays(self, *args, fields=None):
        raise AssertionError("a flight was asked for before the setup was checked")


class BiasedModel(StandInModel):
    """Every grain gets ``factor`` (15 %) more impact energy than from the model it wraps."""

    def __init__(self, model, factor=1.15):
        self.model = model
        self.factor = factor

    def ranges(self):
        return self.model.ranges()

    def impact_arrays(self, *args, fields=None):
        out = dict(self.model.impact_arrays(*args, fields=fields))
        out["e0"] = out["e0"] * self.factor
        return out


class RangesOnlyModel(StandInModel):
    """Answers only ``ranges()``: the coverage of a small lookup (d, u*, z0), for the setup checks."""

    def ranges(self):
        return {"d": (2e-4, 1e-3), "ustar": (0.2, 0.7), "z0": (1e-3, 1e-3)}


#: The methods of the ``TrajectoryModel`` protocol (trajdb.trajectory) the simulators call.
MODEL_METHODS = ("impact", "impact_arrays", "ranges", "describe")


def assert_trajectory_model(model):
    """Assert that ``model`` has the ``TrajectoryModel`` face by behaviour: the four methods exist and are
    callable, ``ranges()`` gives (low, high) pairs of known axes and ``describe()`` flat strings naming
    the model.  The message names the model's class and what it lacks."""
    name = type(model).__name__
    missing = [m for m in MODEL_METHODS if not callable(getattr(model, m, None))]
    assert not missing, f"{name} lacks the TrajectoryModel method(s) {missing}"
    ranges = model.ranges()
    axes = {"e1", "theta1", "phi1", "d", "ustar", "z0"}
    assert isinstance(ranges, dict) and set(ranges) <= axes, f"{name}.ranges() = {ranges!r}: not a dict of axes"
    for axis, pair in ranges.items():
        lo, hi = pair
        assert float(lo) <= float(hi), f"{name}.ranges()[{axis!r}] = {pair!r}: low > high"
    info = model.describe()
    assert isinstance(info, dict) and all(isinstance(k, str) and isinstance(v, str) for k, v in info.items()), \
        f"{name}.describe() = {info!r}: not flat string attributes"
    assert info.get("trajectory_model"), f"{name}.describe() does not name the model: {info!r}"
