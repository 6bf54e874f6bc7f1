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
