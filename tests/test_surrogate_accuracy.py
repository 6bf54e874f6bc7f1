"""The shipped default surrogate (data/surrogate.nc of pipelines/surrogate.toml) meets its stated accuracy
standard at each of its z0 on random queries of the simulators' domain, against direct integration at rtol
1e-10: e0 error p99 <= 1 %, max <= 3 %, theta0 max <= 0.5 degree (slow: opens the ~300 MB database)."""

from pathlib import Path

import numpy as np
import pytest

from trajdb.grid import GridSpec, load_grid
from trajdb.surrogate import TrajectoryLookup
from trajdb.trajectory import DirectTrajectories
from trajdb.validation import sample_domain

ROOT = Path(__file__).resolve().parents[1]
SURROGATE = ROOT / "data" / "surrogate.nc"
INPUTS = ("e1", "theta1", "phi1", "d", "ustar", "z0")


@pytest.fixture(scope="module")
def shipped():
    if not SURROGATE.is_file():
        pytest.skip("data/surrogate.nc not built (make database)")
    lk = TrajectoryLookup(SURROGATE)
    if GridSpec.from_toml(lk.attrs["grid_spec_toml"]) != load_grid(ROOT / "pipelines" / "surrogate.toml"):
        pytest.skip("data/surrogate.nc is of another grid than pipelines/surrogate.toml (make surrogate)")
    return lk


@pytest.mark.slow
@pytest.mark.parametrize("z0", [8.07e-6, 1e-3])
def test_the_default_surrogate_meets_its_standard_at_each_z0(shipped, z0):
    # 20,000 random ejections: the p99 estimate's standard error is ~0.01 % (the p99 of 20,000 of 100,000 random
    # ejections spread by 0.007 % at 8.07e-6 m, 0.008 % at 1e-3 m); measured p99 0.94 % and 0.88 %
    n = 20_000
    q = sample_domain(shipped, n, np.random.default_rng(3))
    q["z0"] = np.full(n, z0)
    got = shipped.impact_arrays(*(q[k] for k in INPUTS))
    ref = DirectTrajectories(method="adaptive", rtol=1e-10).impact_arrays(*(q[k] for k in INPUTS))
    assert (got["status"] == 0).all() and (ref["status"] == 0).all()
    err = np.abs(got["e0"] / ref["e0"] - 1)
    assert np.percentile(err, 99) <= 0.01, np.percentile(err, 99)
    assert err.max() <= 0.03, err.max()
    assert np.max(np.abs(got["theta0"] - ref["theta0"])) <= 0.5
