"""Structural drag: flat-plate force per body axis, applied above the centre of mass."""

import numpy as np
import pytest

from sim_bridge.physics.constants import AIR_DENSITY_KG_M3
from sim_bridge.physics.drag import DragParams, body_drag_t
from sim_bridge.physics.errors import ParameterError


def test_drag_at_6_m_s_matches_flat_plate_formula():
    """6 m/s of airspeed along one body axis gives ½ρv²·0.512 m² ≈ 11.29 N against it."""
    expected = 0.5 * AIR_DENSITY_KG_M3 * 6.0**2 * 0.512
    assert expected == pytest.approx(11.29, abs=0.01)
    for axis in range(3):
        v = [0.0, 0.0, 0.0]
        v[axis] = 6.0
        f = body_drag_t(DragParams(), *v)[:3]
        assert f[axis] == pytest.approx(-expected, rel=1e-12)
        assert all(f[k] == 0.0 for k in range(3) if k != axis)


def test_drag_is_quadratic_and_opposes_motion():
    """Doubling the airspeed quadruples the force; reversing it reverses the force."""
    f1 = body_drag_t(DragParams(), 0.0, 3.0, 0.0)[1]
    f2 = body_drag_t(DragParams(), 0.0, 6.0, 0.0)[1]
    fr = body_drag_t(DragParams(), 0.0, -6.0, 0.0)[1]
    assert f2 == pytest.approx(4.0 * f1)
    assert fr == pytest.approx(-f2)


def test_drag_above_com_rolls_the_vehicle_downwind():
    """Air coming from the left (body moving left relative to the air) rolls the vehicle
    right-side down: the drag acts 0.15 m above the CoM."""
    _, fy, _, mx, my, mz = body_drag_t(DragParams(), 0.0, -5.0, 0.0)
    assert fy > 0.0  # pushed to the right (downwind of a wind from the left)
    r_z = -0.15  # M = r × F with r = (0, 0, r_z): M_x = −r_z F_y
    assert mx == pytest.approx(-r_z * fy)
    assert mx > 0.0  # positive roll: right side down, i.e. rolls downwind
    assert my == 0.0
    assert mz == 0.0


@pytest.mark.parametrize("kwargs", [
    {"flat_plate_area_frd_m2": [-0.5, 0.5, 0.5]},
    {"flat_plate_area_frd_m2": [np.nan, 0.5, 0.5]},
    {"flat_plate_area_frd_m2": [0.5, 0.5]},
    {"air_density_kg_m3": 0.0},
    {"centre_of_drag_frd_m": [0.0, 0.0, np.inf]},
])
def test_bad_drag_parameters_are_refused(kwargs):
    """Negative, NaN, misshapen or zero-density parameters raise ParameterError."""
    with pytest.raises(ParameterError):
        DragParams(**kwargs)
