import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from trajdb.grid import AXES, GridSpec, load_grid


def test_table21_is_the_thesis_table():
    g = load_grid("pipelines/table21.toml")
    assert g.shape == (37, 8, 7, 9, 6, 1) and g.size == 111_888
    expected_e1 = [m * 10.0**k for k in range(-9, -5) for m in range(1, 10)] + [1e-5]
    np.testing.assert_allclose(g.e1, expected_e1, rtol=1e-15)
    assert g.theta1 == tuple(float(t) for t in range(10, 81, 10))
    assert g.phi1 == tuple(float(p) for p in range(0, 181, 30))
    np.testing.assert_allclose(g.d, np.arange(2, 11) * 1e-4, rtol=1e-15)
    np.testing.assert_allclose(g.ustar, [0.2, 0.3, 0.4, 0.5, 0.6, 0.7], rtol=1e-15)
    assert g.z0 == (0.001,)


def test_toml_round_trip_and_ranges():
    g = load_grid("pipelines/table21.toml")
    assert GridSpec.from_toml(g.to_toml()) == g
    r = GridSpec.from_toml("""[grid]
e1 = { start = 1e-9, stop = 1e-5, num = 5, spacing = "log" }
theta1 = { start = 10, stop = 80, step = 5 }
phi1 = { start = 0, stop = 180, step = 15 }
d = { start = 2e-4, stop = 1e-3, step = 1e-4 }
ustar = [0.5]
z0 = 1e-3
""")
    np.testing.assert_allclose(r.e1, [1e-9, 1e-8, 1e-7, 1e-6, 1e-5], rtol=1e-12)
    assert len(r.theta1) == 15 and r.theta1[-1] == 80.0 and len(r.phi1) == 13
    assert r.d == (2e-4, 3e-4, 4e-4, 5e-4, 6e-4, 7e-4, 8e-4, 9e-4, 1e-3)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(1e-10, 1e-3), min_size=1, max_size=6, unique=True),
       st.lists(st.floats(0.5, 89.5), min_size=1, max_size=5, unique=True))
def test_round_trip_property(e1, th):
    g = GridSpec(e1=sorted(e1), theta1=sorted(th), phi1=(0.0,), d=(5e-4,), ustar=(0.5,), z0=(1e-3,))
    assert GridSpec.from_toml(g.to_toml()) == g


@pytest.mark.parametrize("change,fragment", [
    (dict(theta1=(10.0, 90.0)), "grid.theta1 = 90.0 is outside the allowed range (0, 90)"),
    (dict(e1=(1e-9, 1e-9)), "grid.e1 must be strictly increasing"),
    (dict(d=(5e-4, 4e-4)), "grid.d must be strictly increasing"),
    (dict(ustar=(-0.1, 0.5)), "grid.ustar = -0.1 is outside"),
    (dict(z0=()), "grid.z0 is empty"),
    (dict(phi1=(0.0, 200.0)), "grid.phi1 = 200.0 is outside the allowed range [-180, 180]"),
    (dict(e1=(float("nan"),)), "grid.e1 = nan"),
])
def test_validation(change, fragment):
    base = dict(e1=(1e-8,), theta1=(45.0,), phi1=(0.0,), d=(5e-4,), ustar=(0.5,), z0=(1e-3,))
    base.update(change)
    with pytest.raises(ValueError) as exc:
        GridSpec(**base)
    assert fragment in str(exc.value)


def test_toml_errors(tmp_path):
    good = "\n".join(f"{ax} = [1.0]" for ax in AXES if ax != "theta1") + "\ntheta1 = [45.0]\n"
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['colour'\]"):
        GridSpec.from_toml("[grid]\ncolour = 1\n" + good)
    with pytest.raises(ValueError, match="missing axis"):
        GridSpec.from_toml("[grid]\ne1 = [1e-8]\n")
    with pytest.raises(ValueError, match="grid TOML"):
        GridSpec.from_toml("[grid\n")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_grid(tmp_path / "nope.toml")
