import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from trajdb.kinematics import ejection_velocity, impact_state
from trajdb.physics import particle_mass


@settings(max_examples=300, deadline=None)
@given(e=st.floats(1e-10, 1e-4), th=st.floats(0.01, 89.99), phi=st.floats(-179.99, 180.0),
       d=st.floats(1e-4, 2e-3))
def test_round_trip(e, th, phi, d):
    m = particle_mass(d)
    v = ejection_velocity(e, th, phi, m)
    e2, th2, phi2 = impact_state(*v, m)
    assert abs(e2 / e - 1) < 1e-12
    assert abs(th2 - th) < 1e-12
    assert abs(phi2 - phi) < 1e-12
    assert -180 < phi2 <= 180


def test_conventions():
    m = particle_mass(5e-4)
    vx, vy, vz = ejection_velocity(1e-7, 90.0 - 1e-9, 90.0, m)
    assert abs(vx) < 1e-12 and vy > 0 and abs(vz) < 1e-9  # horizontal, towards +y
    # downward impact against the wind: theta from the vertical, phi keeps its quadrant
    e0, th0, ph0 = impact_state(np.array([-1.0]), np.array([-0.0]), np.array([-1.0]), m)
    assert th0[0] == 45.0 and ph0[0] == 180.0
    _, _, ph0 = impact_state(-1.0, -1.0, -1.0, m)
    assert ph0 == -135.0
