"""6-DOF rigid body: conservation laws and analytic motions."""

import numpy as np
import pytest

from sim_bridge.physics.constants import GRAVITY_M_S2
from sim_bridge.physics.errors import ParameterError
from sim_bridge.physics.quat import rotate_batch
from sim_bridge.physics.rigid_body import RigidBodyParams, rigid_body_rk4_t

DT = 1.0 / 400.0


def _state(rate=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0)):
    return np.array([0.0, 0.0, 0.0, *vel, 1.0, 0.0, 0.0, 0.0, *rate])


def test_torque_free_spin_keeps_unit_quaternion_and_angular_momentum():
    """A tumbling body with no torque keeps |q| = 1 and its angular momentum in NED
    (RK4 at 400 Hz, 20 s of an asymmetric spin about an unstable-ish axis mix)."""
    body = RigidBodyParams()
    s = _state(rate=(0.3, 2.0, 0.5))
    j = body.inertia_diag_kg_m2
    h0 = rotate_batch(s[6:10], j * s[10:13])[0]
    e0 = 0.5 * np.sum(j * s[10:13] ** 2)
    for _ in range(8000):
        rigid_body_rk4_t(body, s, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, DT)
        assert abs(np.linalg.norm(s[6:10]) - 1.0) < 1e-12
    h1 = rotate_batch(s[6:10], j * s[10:13])[0]
    e1 = 0.5 * np.sum(j * s[10:13] ** 2)
    np.testing.assert_allclose(h1, h0, atol=1e-6 * np.linalg.norm(h0))
    assert e1 == pytest.approx(e0, rel=1e-7)


def test_free_fall_matches_g():
    """With no force the body falls with g: v = g t, d = g t²/2."""
    s = _state()
    for _ in range(400):
        acc = rigid_body_rk4_t(RigidBodyParams(), s, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, DT)
    assert acc[2] == pytest.approx(GRAVITY_M_S2, rel=1e-12)
    assert s[5] == pytest.approx(GRAVITY_M_S2 * 1.0, rel=1e-12)
    assert s[2] == pytest.approx(0.5 * GRAVITY_M_S2 * 1.0, rel=1e-9)


def test_hover_force_balances_gravity():
    """A body-up force of m·g on a level body keeps it still."""
    body = RigidBodyParams()
    s = _state()
    for _ in range(400):
        rigid_body_rk4_t(body, s, 0.0, 0.0, -body.mass_kg * GRAVITY_M_S2, 0.0, 0.0, 0.0, DT)
    np.testing.assert_allclose(s[:6], 0.0, atol=1e-12)


def test_constant_torque_spins_up_about_that_axis():
    """A constant body-z torque M gives ω = M t / J_z with the nose turning right (FRD)."""
    body = RigidBodyParams()
    s = _state()
    for _ in range(400):
        rigid_body_rk4_t(body, s, 0.0, 0.0, 0.0, 0.0, 0.0, 2.0, DT)
    assert s[12] == pytest.approx(2.0 / body.inertia_diag_kg_m2[2], rel=1e-9)
    yaw = 2.0 * np.arctan2(s[9], s[6])
    assert yaw == pytest.approx(0.5 * 2.0 / body.inertia_diag_kg_m2[2], rel=1e-6)


@pytest.mark.parametrize("kwargs", [
    {"mass_kg": -20.0},
    {"mass_kg": 0.0},
    {"mass_kg": float("nan")},
    {"inertia_diag_kg_m2": [3.5, -3.3, 3.8]},
    {"inertia_diag_kg_m2": [1.0, 1.0, 5.0]},
    {"inertia_diag_kg_m2": [3.5, 3.3]},
])
def test_bad_mass_properties_are_refused(kwargs):
    """Negative/NaN mass, non-positive or non-physical inertia raise ParameterError."""
    with pytest.raises(ParameterError):
        RigidBodyParams(**kwargs)
