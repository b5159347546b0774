"""Conductors, drone geometry, cable pose in the body frame and cable contact."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_bridge.physics.cable import (
    N_CONTACT_STATIONS,
    CableParams,
    ContactPart,
    DroneGeometry,
    cable_in_body_t,
    conductor_poses_body,
    contact_batch,
    contact_omega_dt,
    contact_t,
)
from sim_bridge.physics.constants import GRAVITY_M_S2
from sim_bridge.physics.errors import ParameterError
from sim_bridge.physics.quat import from_euler_t, from_rotvec_t, quat_mul_t, rotate_t, to_euler_t

C = CableParams()
G = DroneGeometry()
LEVEL = (1.0, 0.0, 0.0, 0.0)
ZERO3 = (0.0, 0.0, 0.0)
H = C.height_m
MASS_KG = 20.0
INERTIA = np.array([3.52, 3.31, 3.84])
DT = 1.0 / 400.0
SEAT_Z = G.cage_bottom_z_m + C.radius_m  # cable centre, body z, when just touching the seat


def _contact_at(y_b, z_b, cable=C, vel_frd=ZERO3, rate=ZERO3):
    """contact_t for a level drone whose conductor 0 sits at body (y_b, z_b)."""
    return contact_t(cable, G, 0.0, -y_b, -cable.height_m - z_b, *LEVEL, *vel_frd, *rate)


# ---- cable pose in the body frame -------------------------------------------------------------


def test_level_drone_two_metres_above_and_one_left_sees_cable_right_and_below():
    """A level drone 2 m above and 1 m left (west) of a north–south cable: y = +1, z = +2."""
    y, z, yaw, s = cable_in_body_t(C, 0, 5.0, -1.0, -H - 2.0, *LEVEL)
    assert (y, z, yaw) == pytest.approx((1.0, 2.0, 0.0), abs=1e-12)
    assert s == pytest.approx(5.0)


def test_yawed_drone_sees_the_cable_yawed_the_other_way():
    """Nose yawed +0.3 rad: yaw_b = −0.3 and the pierce point is 1/cos(0.3) to the right."""
    psi = 0.3
    y, z, yaw, s = cable_in_body_t(C, 0, 0.0, -1.0, -H - 2.0, *from_euler_t(0.0, 0.0, psi))
    assert y == pytest.approx(1.0 / math.cos(psi), rel=1e-12)
    assert z == pytest.approx(2.0, rel=1e-12)
    assert yaw == pytest.approx(-psi, abs=1e-12)
    assert s == pytest.approx(-math.tan(psi), rel=1e-12)


def test_rolled_drone_sees_the_cable_below_shift_right():
    """Rolled right by φ straight above the cable: y = 2 sin φ, z = 2 cos φ, yaw 0."""
    phi = 0.2
    y, z, yaw, _ = cable_in_body_t(C, 0, 0.0, 0.0, -H - 2.0, *from_euler_t(phi, 0.0, 0.0))
    assert y == pytest.approx(2.0 * math.sin(phi), rel=1e-12)
    assert z == pytest.approx(2.0 * math.cos(phi), rel=1e-12)
    assert yaw == pytest.approx(0.0, abs=1e-12)


def test_pitched_drone_pierce_point_moves_along_the_cable():
    """Nose up by θ above the cable: the y–z plane meets it 2 tan θ ahead, at z = 2 / cos θ."""
    theta = 0.25
    y, z, yaw, s = cable_in_body_t(C, 0, 0.0, 0.0, -H - 2.0, *from_euler_t(0.0, theta, 0.0))
    assert y == pytest.approx(0.0, abs=1e-12)
    assert z == pytest.approx(2.0 / math.cos(theta), rel=1e-12)
    assert yaw == pytest.approx(0.0, abs=1e-12)
    assert s == pytest.approx(2.0 * math.tan(theta), rel=1e-12)


def test_sag_lowers_the_conductor_parabolically():
    """5 m sag: 2 m above the mid-span low point reads z = 2; at a quarter span 3/4 of it."""
    cable = CableParams(sag_m=5.0)
    mid_z = -H + 5.0
    assert cable_in_body_t(cable, 0, 0.0, 0.0, mid_z - 2.0, *LEVEL)[1] == pytest.approx(2.0)
    quarter = cable_in_body_t(cable, 0, 75.0, 0.0, -H + 3.75 - 2.0, *LEVEL)
    assert quarter[1] == pytest.approx(2.0, abs=1e-12)
    assert quarter[2] == pytest.approx(0.0, abs=1e-12)  # the slope is in x–z, not seen as yaw
    tower = cable_in_body_t(cable, 0, 150.0, 0.0, -H - 2.0, *LEVEL)
    assert tower[1] == pytest.approx(2.0, abs=1e-12)


def test_parallel_conductors_on_an_east_west_span():
    """Span yaw 90°, offsets ±0.5 m (along −north): a drone facing east sees them at y ∓ 0.5."""
    cable = CableParams(conductor_offsets_m=[-0.5, 0.5], conductor_ids=[7, 8],
                        span_yaw_rad=math.pi / 2)
    q = from_euler_t(0.0, 0.0, math.pi / 2)
    near = cable_in_body_t(cable, 0, 0.0, 0.0, -H - 2.0, *q)
    far = cable_in_body_t(cable, 1, 0.0, 0.0, -H - 2.0, *q)
    assert near[:3] == pytest.approx((-0.5, 2.0, 0.0), abs=1e-12)
    assert far[:3] == pytest.approx((0.5, 2.0, 0.0), abs=1e-12)


@pytest.mark.parametrize(("span_deg", "drone_deg", "expected_deg"), [
    (100.0, 0.0, -80.0), (0.0, 100.0, 80.0), (0.0, 180.0, 0.0), (0.0, -90.0 + 1e-6, 90.0),
])
def test_conductor_yaw_is_a_line_angle_in_half_open_half_turn(span_deg, drone_deg, expected_deg):
    """A line has no direction: yaw_b = span − drone yaw, wrapped to (−90°, 90°]."""
    cable = CableParams(span_yaw_rad=math.radians(span_deg))
    q = from_euler_t(0.0, 0.0, math.radians(drone_deg))
    yaw = cable_in_body_t(cable, 0, 0.0, 0.0, -H - 2.0, *q)[2]
    assert math.degrees(yaw) == pytest.approx(expected_deg, abs=1e-4)
    assert -math.pi / 2 < yaw <= math.pi / 2


def test_pose_is_nan_when_undefined_or_fed_nan():
    """Body y–z plane parallel to the conductor, or a NaN input: every output is NaN."""
    parallel = cable_in_body_t(C, 0, 0.0, -1.0, -H - 2.0, *from_euler_t(0.0, 0.0, math.pi / 2))
    assert all(math.isnan(v) for v in parallel)
    nan_in = cable_in_body_t(C, 0, math.nan, 0.0, -H - 2.0, *LEVEL)
    assert all(math.isnan(v) for v in nan_in)


@settings(max_examples=200, deadline=None)
@given(px=st.floats(-140.0, 140.0), py=st.floats(-5.0, 5.0), dz=st.floats(0.5, 10.0),
       roll=st.floats(-0.5, 0.5), pitch=st.floats(-0.5, 0.5), yaw=st.floats(-1.2, 1.2),
       sag=st.floats(0.0, 10.0), span_yaw=st.floats(-math.pi, math.pi),
       offset=st.floats(-3.0, 3.0))
def test_pierce_point_lies_on_the_conductor_and_in_the_body_plane(
        px, py, dz, roll, pitch, yaw, sag, span_yaw, offset):
    """Mapping (0, y_b, z_b) back to NED lands on the sagging conductor at station x_along."""
    cable = CableParams(conductor_offsets_m=[offset], sag_m=sag, span_yaw_rad=span_yaw)
    q = from_euler_t(roll, pitch, yaw + span_yaw)
    pz = -H - dz
    y, z, _, s = cable_in_body_t(cable, 0, px, py, pz, *q)
    rx, ry, rz = rotate_t(*q, 0.0, y, z)
    point = np.array([px + rx, py + ry, pz + rz])
    d = np.array([math.cos(span_yaw), math.sin(span_yaw), 0.0])
    n = np.array([-math.sin(span_yaw), math.cos(span_yaw), 0.0])
    half = 0.5 * cable.span_length_m
    assert point @ d == pytest.approx(s, abs=1e-6)
    assert point @ n == pytest.approx(offset, abs=1e-6)
    assert point[2] == pytest.approx(-H + sag * (1.0 - (s / half) ** 2), abs=1e-6)


def test_batch_poses_match_the_kernel_and_are_nan_beyond_the_span():
    """conductor_poses_body equals cable_in_body_t per row (serial and threaded), NaN past
    the towers."""
    rng = np.random.default_rng(3)
    cable = CableParams(conductor_offsets_m=[-1.0, 0.0, 2.0], conductor_ids=[1, 2, 3], sag_m=4.0)
    n = 80
    pos = np.column_stack([rng.uniform(-100, 100, n), rng.uniform(-3, 3, n),
                           rng.uniform(-H - 5, -H + 2, n)])
    pos[0, 0] = 200.0  # beyond the tower at 150 m
    q = np.array([from_euler_t(*a) for a in rng.uniform(-0.4, 0.4, (n, 3))])
    serial = conductor_poses_body(cable, pos, q, parallel=False)
    threaded = conductor_poses_body(cable, pos, q, parallel=True)
    np.testing.assert_array_equal(serial, threaded)
    assert serial.shape == (n, 3, 3)
    assert np.all(np.isnan(serial[0]))
    for i in range(1, n):
        for j in range(3):
            np.testing.assert_allclose(serial[i, j], cable_in_body_t(cable, j, *pos[i], *q[i])[:3],
                                       rtol=0, atol=0)


# ---- contact: which part ----------------------------------------------------------------------


def _first_part_descending(y_b, cable=C):
    """Lower a level drone over the cable 1 mm at a time; first non-NONE contact."""
    for z_b in np.arange(1.0, 0.0, -0.001):
        res = _contact_at(y_b, z_b, cable)
        if res[0] != ContactPart.NONE:
            return ContactPart(res[0]), z_b, res
    return ContactPart.NONE, None, None


def test_descending_centred_enters_the_legs_zone_first():
    """Centred on the cable the first contact is LEGS_ZONE, at the slot's mouth, force-free."""
    part, z_b, res = _first_part_descending(0.0)
    assert part is ContactPart.LEGS_ZONE
    assert z_b == pytest.approx(G.legs_bottom_z_m, abs=1.5e-3)
    assert res[1] == 0
    assert res[2:] == (0.0,) * 6


def test_descending_half_a_metre_aside_hits_the_cage():
    """0.5 m aside the cable first touches the cage bottom (CAGE), which pushes the drone up."""
    part, z_b, _ = _first_part_descending(0.5)
    assert part is ContactPart.CAGE
    assert z_b == pytest.approx(SEAT_Z, abs=1.5e-3)
    pressed = _contact_at(0.5, SEAT_Z - 0.002)
    assert pressed[0] == ContactPart.CAGE
    assert pressed[4] == pytest.approx(-C.contact_stiffness_n_m * 0.002)
    assert pressed[5] == pytest.approx(0.5 * pressed[4])  # roll moment y × F_z


def test_descending_onto_a_strut_hits_the_leg():
    """Straight under a strut the cable first touches its lower end (LEG)."""
    y_strut = G.legs_zone_half_width_m + 0.5 * G.leg_thickness_m
    part, z_b, _ = _first_part_descending(y_strut)
    assert part is ContactPart.LEG
    assert z_b == pytest.approx(G.legs_bottom_z_m + C.radius_m, abs=1.5e-3)


def test_grazing_a_strut_corner_on_the_way_in_is_a_leg_hit():
    """A cable 10 mm inside the slot edge clips the strut's corner before entering: LEG."""
    part, z_b, _ = _first_part_descending(G.legs_zone_half_width_m - 0.01)
    assert part is ContactPart.LEG
    assert z_b > G.legs_bottom_z_m


def test_no_contact_far_away_or_beyond_the_towers():
    """A cable 2 m below, 1 m aside, or past the towers gives NONE and a zero wrench."""
    for res in (_contact_at(0.0, 2.0), _contact_at(1.0, 0.0),
                contact_t(C, G, 160.0, 0.0, -H - SEAT_Z + 0.005, *LEVEL, *ZERO3, *ZERO3)):
        assert res[:2] == (ContactPart.NONE, -1)
        assert res[2:] == (0.0,) * 6


def test_nan_state_gives_no_part_and_nan_wrench():
    """A NaN anywhere in the state: part NONE, conductor −1, NaN wrench (no crash)."""
    res = contact_t(C, G, 0.0, 0.0, -H - SEAT_Z, *LEVEL, 0.0, math.nan, 0.0, *ZERO3)
    assert res[:2] == (0, -1)
    assert all(math.isnan(v) for v in res[2:])


def test_reports_the_conductor_in_the_slot_among_several():
    """With conductors at 0 and 3 m, a drone seated on the second reports conductor 1."""
    cable = CableParams(conductor_offsets_m=[0.0, 3.0], conductor_ids=[10, 11])
    res = contact_t(cable, G, 0.0, 3.0, -H - SEAT_Z + 0.003, *LEVEL, *ZERO3, *ZERO3)
    assert res[:2] == (ContactPart.LEGS_ZONE, 1)
    assert res[4] == pytest.approx(-cable.contact_stiffness_n_m * 0.003)


# ---- contact: forces --------------------------------------------------------------------------


def test_seated_spring_force_is_k_times_penetration_straight_up():
    """Seated 3 mm deep at rest: F = −k δ along body z, no moment (the stations' shares sum)."""
    res = _contact_at(0.05, SEAT_Z - 0.003)
    assert res[0] == ContactPart.LEGS_ZONE
    fx, fy, fz, mx, my, mz = res[2:]
    assert fz == pytest.approx(-C.contact_stiffness_n_m * 0.003, rel=1e-9)
    assert (fx, fy, my, mz) == pytest.approx((0.0, 0.0, 0.0, 0.0), abs=1e-9)
    assert mx == pytest.approx(0.05 * fz, rel=1e-9)


def test_strut_acts_as_a_wall_inside_the_slot():
    """The cable pressed 4 mm into the right strut's inner face pushes the drone right and
    rolls it left (the force acts below the CoM)."""
    y_b = G.legs_zone_half_width_m - C.radius_m + 0.004
    res = _contact_at(y_b, 0.4)
    assert res[0] == ContactPart.LEGS_ZONE
    _fx, fy, fz, mx, _my, _mz = res[2:]
    assert fy == pytest.approx(C.contact_stiffness_n_m * 0.004, rel=1e-9)
    assert fz == pytest.approx(0.0, abs=1e-9)
    assert mx == pytest.approx(-0.4 * fy, rel=1e-9)


def test_damping_adds_while_closing_and_never_pulls():
    """Moving into the seat raises the force by c·v; moving away fast gives no adhesion."""
    depth = 0.003
    closing = _contact_at(0.0, SEAT_Z - depth, vel_frd=(0.0, 0.0, 0.1))  # drone moves down
    assert closing[4] == pytest.approx(-C.contact_stiffness_n_m * depth
                                       - C.contact_damping_n_s_m * 0.1, rel=1e-9)
    opening = _contact_at(0.0, SEAT_Z - depth, vel_frd=(0.0, 0.0, -1.0))
    assert opening[0] == ContactPart.LEGS_ZONE
    assert opening[2:] == (0.0,) * 6


def test_friction_opposes_sliding_along_the_cable_within_the_coulomb_limit():
    """Sliding forward at 1 m/s on the seat: fx = −μ F_n, and it pitches the nose down."""
    res = _contact_at(0.0, SEAT_Z - 0.004, vel_frd=(1.0, 0.0, 0.0))
    fx, fz, my = res[2], res[4], res[6]
    assert fx == pytest.approx(C.friction_coefficient * fz, rel=1e-9)  # fz < 0
    assert my == pytest.approx(G.cage_bottom_z_m * fx, rel=1e-9)  # r_z × F_x
    slow = _contact_at(0.0, SEAT_Z - 0.004, vel_frd=(1e-3, 0.0, 0.0))
    assert slow[2] == pytest.approx(-C.contact_damping_n_s_m * 1e-3, rel=1e-9)


@settings(max_examples=200, deadline=None)
@given(y=st.floats(-1.0, 1.0), z=st.floats(-0.5, 0.8), vy=st.floats(-1.0, 1.0),
       vz=st.floats(-1.0, 1.0), p=st.floats(-1.0, 1.0))
def test_contact_is_mirror_symmetric_in_body_y(y, z, vy, vz, p):
    """Mirroring the cable and the motion across the body x–z plane mirrors the wrench."""
    a = _contact_at(y, z, vel_frd=(0.0, vy, vz), rate=(p, 0.0, 0.0))
    b = _contact_at(-y, z, vel_frd=(0.0, -vy, vz), rate=(-p, 0.0, 0.0))
    assert a[0] == b[0]
    assert a[0] in set(ContactPart)
    mirror = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0])
    np.testing.assert_allclose(np.array(b[2:]), mirror * np.array(a[2:]), atol=1e-7)
    if a[0] == ContactPart.NONE:
        assert a[2:] == (0.0,) * 6


def test_contact_batch_matches_the_kernel_serial_and_threaded():
    """contact_batch gives contact_t's answer per row, the same serial and threaded."""
    rng = np.random.default_rng(5)
    n = 100
    pos = np.column_stack([rng.uniform(-1, 1, n), rng.uniform(-0.8, 0.8, n),
                           -H - rng.uniform(-0.2, 0.7, n)])
    q = np.array([from_euler_t(*a) for a in rng.uniform(-0.2, 0.2, (n, 3))])
    vel = rng.normal(0, 0.5, (n, 3))
    rate = rng.normal(0, 0.5, (n, 3))
    part_s, cond_s, w_s = contact_batch(C, G, pos, q, vel, rate, parallel=False)
    part_p, cond_p, w_p = contact_batch(C, G, pos, q, vel, rate, parallel=True)
    np.testing.assert_array_equal(part_s, part_p)
    np.testing.assert_array_equal(cond_s, cond_p)
    np.testing.assert_array_equal(w_s, w_p)
    assert len(set(part_s.tolist())) >= 3
    for i in range(n):
        res = contact_t(C, G, *pos[i], *q[i], *vel[i], *rate[i])
        assert (part_s[i], cond_s[i]) == res[:2]
        np.testing.assert_array_equal(w_s[i], res[2:])


# ---- resting on the cable ---------------------------------------------------------------------


def test_default_contact_is_stable_at_the_physics_step():
    """Defaults: ω·dt = 0.11 at 400 Hz for 20 kg, critically damped, 4.9 mm seat depth."""
    assert contact_omega_dt(C, MASS_KG, DT) == pytest.approx(0.1118, abs=1e-4)
    assert C.contact_damping_n_s_m == pytest.approx(
        2.0 * math.sqrt(C.contact_stiffness_n_m * MASS_KG), rel=1e-3)
    assert MASS_KG * GRAVITY_M_S2 / C.contact_stiffness_n_m < C.radius_m
    assert N_CONTACT_STATIONS == 3


def test_point_mass_dropped_into_the_slot_comes_to_rest_seated():
    """A level 20 kg point mass falling into the slot at 0.5 m/s (ZOH wrench, dt = 1/400)
    never goes through the seat and rests at δ = m g / k."""
    p = np.array([0.0, 0.02, -H - 0.30])  # cable 0.30 m below the CoM: in the slot
    v = np.array([0.0, 0.0, 0.5])
    depth_max = 0.0
    parts = set()
    for _ in range(int(3.0 / DT)):
        part, _, fx, fy, fz, *_ = contact_t(C, G, *p, *LEVEL, *v, *ZERO3)
        parts.add(part)
        a = np.array([fx, fy, fz]) / MASS_KG + [0.0, 0.0, GRAVITY_M_S2]
        p += v * DT + 0.5 * a * DT**2
        v += a * DT
        depth_max = max(depth_max, SEAT_Z - (-H - p[2]))
    depth_static = MASS_KG * GRAVITY_M_S2 / C.contact_stiffness_n_m
    assert parts == {ContactPart.LEGS_ZONE}
    assert depth_max < C.radius_m
    assert SEAT_Z - (-H - p[2]) == pytest.approx(depth_static, rel=1e-3)
    assert np.linalg.norm(v) < 1e-4


ROLL_KP, ROLL_KD = 300.0, 60.0  # N·m/rad, N·m·s/rad: a roll hold standing in for the LLFC
G_NO_LATCH = G._replace(latch_roll_stiffness_nm_rad=0.0, latch_roll_damping_nms_rad=0.0)


def _rigid_body_run(p, v, q, w, seconds, hold_roll=True, geom=G_NO_LATCH):
    """Integrate the 6-DOF body on the cable at dt = 1/400 s: gravity + contact wrench held
    over the step + an optional roll hold (motors otherwise idle). Returns per step
    (part, y_b, z_b, yaw_b, roll, pitch, yaw, |v|, |ω|) and the final (p, v, q, ω)."""
    q = tuple(q)
    out = []
    for _ in range(int(seconds / DT)):
        part, _, fx, fy, fz, mx, my, mz = contact_t(C, geom, *p, *q, *v, *w)
        if hold_roll:
            mx -= ROLL_KP * to_euler_t(*q)[0] + ROLL_KD * w[0]
        a = np.array(rotate_t(*q, fx, fy, fz)) / MASS_KG + [0.0, 0.0, GRAVITY_M_S2]
        p = p + v * DT + 0.5 * a * DT**2
        v = v + a * DT
        w_dot = (np.array([mx, my, mz]) - np.cross(w, INERTIA * w)) / INERTIA
        w_new = w + w_dot * DT
        q = quat_mul_t(*q, *from_rotvec_t(*(0.5 * (w + w_new) * DT)))
        norm = math.sqrt(sum(c * c for c in q))
        q = tuple(c / norm for c in q)
        w = w_new
        out.append((part, *cable_in_body_t(C, 0, *p, *q)[:3], *to_euler_t(*q),
                    np.linalg.norm(v), np.linalg.norm(w)))
    return np.array(out), (p, v, q, w)


def test_rigid_body_lands_sideways_hits_a_strut_and_rests_seated():
    """Falling into the slot with 0.6 m/s sideways, rolled and yawed (roll held, pitch and
    yaw free): the strut stops the slide and the drone comes to rest seated in the slot's
    corner, in static equilibrium, never through the seat."""
    p = np.array([0.0, 0.12, -H - 0.33])  # cable at body y ≈ −0.12: near the left strut
    v = np.array([0.0, 0.6, 0.4])
    traj, (p, v, q, w) = _rigid_body_run(p, v, from_euler_t(0.03, 0.02, 0.05), np.zeros(3),
                                         seconds=4.0)
    part, y_b, z_b = traj[:, 0], traj[:, 1], traj[:, 2]
    assert np.all(np.isfinite(traj))
    assert set(part.tolist()) == {ContactPart.LEGS_ZONE}
    assert np.all(np.abs(y_b) < G.legs_zone_half_width_m)  # the wall held
    assert np.min(z_b) > G.cage_bottom_z_m  # the centre never got past the seat
    final = traj[-1]
    assert final[1] == pytest.approx(-(G.legs_zone_half_width_m - C.radius_m), abs=2e-3)
    assert SEAT_Z - final[2] == pytest.approx(MASS_KG * GRAVITY_M_S2 / C.contact_stiffness_n_m,
                                              rel=0.02)
    assert final[7] < 1e-3
    assert final[8] < 1e-3
    assert abs(final[5]) < 1e-3
    assert abs(final[3]) < 0.06
    _, _, fx, fy, fz, mx, _my, _mz = contact_t(C, G_NO_LATCH, *p, *q, *v, *w)
    f_ned = np.array(rotate_t(*q, fx, fy, fz))
    np.testing.assert_allclose(f_ned, [0.0, 0.0, -MASS_KG * GRAVITY_M_S2], atol=0.5)
    roll = final[4]
    assert 0.0 < roll < 0.2  # leaning on the corner, balanced by the roll hold
    assert mx == pytest.approx(ROLL_KP * roll, rel=0.01)


def test_unheld_seated_drone_without_latch_is_pitch_stable_but_tips_in_roll():
    """Disarmed on the cable with the latch off: the line contact restores pitch, but with
    the CoM above the conductor a small roll grows (an inverted pendulum about the cable)."""
    p = np.array([0.0, 0.0, -H - SEAT_Z + 0.0049])
    traj, _ = _rigid_body_run(p, np.zeros(3), from_euler_t(0.01, 0.02, 0.0), np.zeros(3),
                              seconds=2.5, hold_roll=False)
    roll, pitch = traj[:, 4], traj[:, 5]
    assert np.max(np.abs(pitch[-200:])) < 0.005
    assert abs(roll[-1]) > 0.3


def test_seated_drone_with_latch_rests_upright_disarmed():
    """With the legs' latch (default geometry) a disarmed drone seated on the cable with a
    small roll rights itself and stays at rest in the slot: it rests on the cable."""
    p = np.array([0.0, 0.0, -H - SEAT_Z + 0.0049])
    traj, (_, v, _, w) = _rigid_body_run(p, np.zeros(3), from_euler_t(0.05, 0.02, 0.0),
                                         np.zeros(3), seconds=4.0, hold_roll=False, geom=G)
    part, roll, pitch = traj[:, 0], traj[:, 4], traj[:, 5]
    assert set(part[-400:].tolist()) == {ContactPart.LEGS_ZONE}
    assert np.max(np.abs(roll[-200:])) < 0.01
    assert np.max(np.abs(pitch[-200:])) < 0.005
    assert np.linalg.norm(v) < 1e-3
    assert np.linalg.norm(w) < 1e-3


# ---- parameters -------------------------------------------------------------------------------


@pytest.mark.parametrize("kwargs", [
    {"conductor_offsets_m": []},
    {"conductor_offsets_m": [0.0, np.nan]},
    {"conductor_offsets_m": [[0.0]]},
    {"conductor_offsets_m": [0.0, 1.0], "conductor_ids": [3]},
    {"conductor_offsets_m": [0.0, 1.0], "conductor_ids": [3, 3]},
    {"conductor_ids": [0.5]},
    {"conductor_ids": [True]},
    {"conductor_ids": ["a"]},
    {"height_m": 0.0},
    {"sag_m": -1.0},
    {"sag_m": 20.0},
    {"span_length_m": 0.0},
    {"radius_m": 0.0},
    {"contact_stiffness_n_m": -1.0},
    {"contact_damping_n_s_m": math.inf},
    {"contact_damping_n_s_m": 0.0},
    {"friction_coefficient": -0.1},
    {"span_yaw_rad": math.nan},
])
def test_bad_cable_parameters_are_refused(kwargs):
    """Empty, NaN, misshapen, duplicate-id, unphysical cable parameters raise ParameterError."""
    with pytest.raises(ParameterError):
        CableParams(**kwargs)


@pytest.mark.parametrize("kwargs", [
    {"cage_half_width_m": 0.0},
    {"cage_top_z_m": 0.3},
    {"legs_bottom_z_m": 0.1},
    {"legs_zone_half_width_m": 0.74},
    {"leg_thickness_m": 0.0},
    {"legs_half_length_m": -0.3},
    {"cage_bottom_z_m": math.nan},
])
def test_bad_geometry_is_refused(kwargs):
    """Inverted boxes, struts wider than the cage, non-positive sizes raise ParameterError."""
    with pytest.raises(ParameterError):
        DroneGeometry(**kwargs)


def test_parameters_are_coerced_and_replace_validates():
    """Arrays become read-only float64/int64; _replace goes through the same validation."""
    cable = CableParams(conductor_offsets_m=[0, 1], conductor_ids=np.array([4, 5], np.int32))
    assert cable.conductor_offsets_m.dtype == np.float64
    assert cable.conductor_ids.dtype == np.int64
    assert not cable.conductor_offsets_m.flags.writeable
    assert not cable.conductor_ids.flags.writeable
    with pytest.raises(ParameterError):
        cable._replace(sag_m=-2.0)
    with pytest.raises(ParameterError):
        G._replace(legs_bottom_z_m=0.0)
    with pytest.raises(ParameterError):
        contact_omega_dt(C, 0.0)
