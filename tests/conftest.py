import numpy as np
import pytest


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
# A small surrogate database for the simulator tests, built once per test run
# so that `make test` on a fresh clone (no data/ built) runs them instead of
# skipping them.  Same ranges as pipelines/surrogate.toml, coarser in d and u*
# (nodes at the standard setups' d = 5e-4 m and u* = 0.5 m/s).
# ---------------------------------------------------------------------------
import shutil  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

_SIM_DIR = Path(tempfile.mkdtemp(prefix="trajdb-tests-"))
SIM_DATABASE = _SIM_DIR / "test_surrogate.nc"


def _sim_grid():
    from trajdb.grid import GridSpec

    return GridSpec(e1=tuple(np.geomspace(1e-9, 1e-5, 37)), theta1=tuple(np.arange(10.0, 80.1, 5.0)),
                    phi1=tuple(np.arange(0.0, 90.1, 10.0)), d=(2e-4, 5e-4, 1e-3), ustar=(0.2, 0.5, 0.7),
                    z0=(1e-3,), name="test_surrogate")


def pytest_configure(config):
    from trajdb.database import build_database

    build_database(_sim_grid(), SIM_DATABASE, method="adaptive", scheduler="synchronous", progress=False)


@pytest.fixture(scope="session")
def lookup():
    """The trajectory lookup of the simulator tests, on :data:`SIM_DATABASE`."""
    from trajdb.simulate.config import TrajectoryConfig

    return TrajectoryConfig(database=str(SIM_DATABASE)).build()


def pytest_unconfigure(config):
    shutil.rmtree(_SIM_DIR, ignore_errors=True)
