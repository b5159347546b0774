"""Low-level flight controller: ArduPilot building blocks, the kernel's contract, and the
closed loop on the real vehicle model (step response, hold, yaw, land, crosswind)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_bridge.physics import _llfc_layout as col
from sim_bridge.physics import geometry
from sim_bridge.physics._llfc_attitude import (
    attitude_from_thrust_vector_t,
    thrust_vector_rotation_angles_t,
)
from sim_bridge.physics._llfc_math import (
    inv_sqrt_controller_t,
    limit_accel_corner_xy_t,
    shape_pos_vel_accel_t,
    shape_vel_accel_t,
    shape_vel_accel_xy_t,
    sqrt_controller_t,
    update_pos_vel_accel_t,
    update_pos_vel_accel_xy_t,
)
from sim_bridge.physics._llfc_mixer import (
    PITCH_FACTOR,
    ROLL_FACTOR,
    YAW_FACTOR,
    mix_t,
    thrust_to_actuator_t,
)
from sim_bridge.physics.constants import GRAVITY_M_S2
from sim_bridge.physics.errors import ParameterError
from sim_bridge.physics.llfc import (
    ARDUPILOT_PARAM_NAMES,
    FLAG_BAD_INPUT,
    LLFC_STATE_SIZE,
    LLFCMode,
    LLFCParams,
    hover_throttle_from_pwm,
    llfc_initial_state,
    llfc_step_batch,
    params_from_ardupilot,
    params_to_ardupilot,
    throttle_to_pwm,
)
from sim_bridge.physics.propulsion import PropulsionParams, omega_command_t
from sim_bridge.physics.quat import to_euler_t
from sim_bridge.physics.vehicle import SimParams, Simulator
from sim_bridge.physics.wind import WindParams

DT = 1.0 / 400.0
START = np.array([0.0, 30.0, -40.0])  # 30 m east of the default conductor, 20 m above it


# ---- square-root controller and kinematic shaping -----------------------------------------


@pytest.mark.parametrize(("error", "p", "lim", "dt", "expected"), [
    (0.5, 1.0, 1.0, 0.0, 0.5),                        # linear region: p e
    (2.0, 1.0, 1.0, 0.0, math.sqrt(3.0)),             # sqrt(2 a (e - a/(2p²)))
    (-2.0, 1.0, 1.0, 0.0, -math.sqrt(3.0)),
    (2.0, 0.0, 1.0, 0.0, 2.0),                        # p = 0: sqrt(2 a e)
    (2.0, 3.0, 0.0, 0.0, 6.0),                        # no limit: linear
    (0.001, 1.0, 10.0, 0.01, 0.001),                  # linear, below the |e|/dt clamp
    (0.001, 200.0, 1e6, 0.01, 0.1),                   # p e = 0.2, clamped to |e|/dt
])
def test_sqrt_controller_matches_hand_values(error, p, lim, dt, expected):
    """sqrt_controller reproduces control.cpp's piecewise law and its |e|/dt clamp."""
    assert sqrt_controller_t(error, p, lim, dt) == pytest.approx(expected, rel=1e-12)


@settings(max_examples=200, deadline=None)
@given(st.floats(-50.0, 50.0), st.floats(0.05, 10.0), st.floats(0.05, 20.0))
def test_inv_sqrt_controller_inverts_sqrt_controller(output, p, lim):
    """The stopping distance for a rate, fed back in, gives that rate again."""
    err = inv_sqrt_controller_t(output, p, lim)
    assert sqrt_controller_t(err, p, lim, 0.0) == pytest.approx(output, rel=1e-9, abs=1e-9)


def _run_shaper_xy(v_cmd, accel_max, jerk_max, n=2000):
    vx = vy = ax = ay = 0.0
    hist = np.empty((n, 4))
    for k in range(n):
        _, _, vx, vy = update_pos_vel_accel_xy_t(0.0, 0.0, vx, vy, ax, ay, DT, 0.0, 0.0, 0.0,
                                                 0.0, 0.0, 0.0)
        ax, ay = shape_vel_accel_xy_t(v_cmd[0], v_cmd[1], 0.0, 0.0, vx, vy, ax, ay, accel_max,
                                      jerk_max, DT, False)
        hist[k] = vx, vy, ax, ay
    return hist


def test_velocity_shaper_respects_accel_and_jerk_limits_without_overshoot():
    """A 3 m/s velocity step is shaped with |a| <= accel_max, |jerk| <= jerk_max, no overshoot."""
    cmd = np.array([3.0, -1.5])
    h = _run_shaper_xy(cmd, 2.5, 5.0)
    speed_along = h[:, :2] @ cmd / np.linalg.norm(cmd)
    accel = np.linalg.norm(h[:, 2:], axis=1)
    jerk = np.linalg.norm(np.diff(h[:, 2:], axis=0), axis=1) / DT
    assert accel.max() <= 2.5 + 1e-9
    assert jerk.max() <= 5.0 + 1e-6
    assert speed_along.max() <= np.linalg.norm(cmd) * (1 + 1e-6)
    np.testing.assert_allclose(h[-1, :2], cmd, atol=1e-3)


def test_vertical_shaper_uses_its_asymmetric_limits():
    """shape_vel_accel climbs at most at accel_max and descends at most at -accel_min."""
    for v_cmd, a_lim in ((2.0, 1.0), (-2.0, 0.5)):
        v = a = 0.0
        acc = []
        for _ in range(4000):
            _, v = update_pos_vel_accel_t(0.0, v, a, DT, 0.0, 0.0, 0.0)
            a = shape_vel_accel_t(v_cmd, 0.0, v, a, -0.5, 1.0, 5.0, DT, False)
            acc.append(a)
        assert max(abs(x) for x in acc) <= a_lim + 1e-9
        assert v == pytest.approx(v_cmd, abs=1e-3)


def test_position_shaper_arrives_without_overshoot_within_speed_limit():
    """shape_pos_vel_accel reaches a 10 m target at <= vel_max and never passes it."""
    p = v = a = 0.0
    ps, vs = [], []
    for _ in range(8000):
        p, v = update_pos_vel_accel_t(p, v, a, DT, 0.0, 0.0, 0.0)
        a = shape_pos_vel_accel_t(10.0, 0.0, 0.0, p, v, a, -1.5, 2.0, -1.0, 1.0, 5.0, DT, False)
        ps.append(p)
        vs.append(v)
    assert max(ps) <= 10.0 + 0.02  # ≈ 1 cm: control.cpp 4.5 (no sqrt_controller_accel)
    assert max(vs) <= 2.0 + 1e-6
    assert ps[-1] == pytest.approx(10.0, abs=1e-3)


def test_limit_accel_corner_keeps_cross_track_authority():
    """When the along-track demand dominates, cross-track keeps accel_max/√2 (control.cpp)."""
    ax, ay = limit_accel_corner_xy_t(1.0, 0.0, 10.0, 5.0, 2.0)
    assert math.hypot(ax, ay) == pytest.approx(2.0)
    assert ay == pytest.approx(2.0 / math.sqrt(2.0))
    ax, ay = limit_accel_corner_xy_t(1.0, 0.0, 1.0, 0.5, 2.0)  # inside the limit: unchanged
    assert (ax, ay) == (1.0, 0.5)


def test_limit_vector_stops_integration_toward_the_saturated_direction():
    """update_pos_vel_accel freezes the path where the output is saturated and the error grows."""
    p, v = update_pos_vel_accel_t(0.0, 1.0, 1.0, 0.1, 1.0, 0.5, 0.5)
    assert (p, v) == (0.0, 1.0)
    p, v = update_pos_vel_accel_t(0.0, 1.0, 1.0, 0.1, 0.0, 0.5, 0.5)
    assert p == pytest.approx(0.105)
    assert v == pytest.approx(1.1)


# ---- attitude geometry ----------------------------------------------------------------------


def test_thrust_vector_to_attitude_gives_the_lean_that_produces_the_acceleration():
    """(a_N, a_E, -g) maps to pitch = -atan(a_N/g) and roll = atan(a_E/g) at zero heading."""
    aw, ax, ay, az = attitude_from_thrust_vector_t(2.0, 0.0, -GRAVITY_M_S2, 0.0)
    roll, pitch, yaw = to_euler_t(aw, ax, ay, az)
    assert pitch == pytest.approx(-math.atan(2.0 / GRAVITY_M_S2))
    assert roll == pytest.approx(0.0, abs=1e-12)
    assert yaw == pytest.approx(0.0, abs=1e-12)
    aw, ax, ay, az = attitude_from_thrust_vector_t(0.0, 1.5, -GRAVITY_M_S2, 0.0)
    roll, pitch, _ = to_euler_t(aw, ax, ay, az)
    assert roll == pytest.approx(math.atan(1.5 / GRAVITY_M_S2))
    assert pitch == pytest.approx(0.0, abs=1e-12)


def test_thrust_vector_rotation_angles_split_tilt_and_heading():
    """From level to 10° roll plus 30° yaw: tilt error (0.1745, 0) and heading error 30°."""
    from sim_bridge.physics.quat import from_euler_t

    tw, tx, ty, tz = from_euler_t(math.radians(10.0), 0.0, math.radians(30.0))
    ex, ey, ez, *_rest, t_err = thrust_vector_rotation_angles_t(tw, tx, ty, tz, 1.0, 0, 0, 0)
    assert math.hypot(ex, ey) == pytest.approx(math.radians(10.0))
    assert t_err == pytest.approx(math.radians(10.0))
    assert ez == pytest.approx(math.radians(30.0), abs=1e-9)


# ---- mixer and thrust linearisation ---------------------------------------------------------


def test_mixer_factors_follow_the_octaquad_x_table():
    """Roll factor −0.5·sign(y), pitch +0.5·sign(x), yaw +0.5·spin for every motor."""
    pos = geometry.MOTOR_POS_FRD_M
    np.testing.assert_allclose(ROLL_FACTOR, -0.5 * np.sign(pos[:, 1]), atol=1e-12)
    np.testing.assert_allclose(PITCH_FACTOR, 0.5 * np.sign(pos[:, 0]), atol=1e-12)
    np.testing.assert_allclose(YAW_FACTOR, 0.5 * geometry.MOTOR_SPIN, atol=1e-12)


@pytest.mark.parametrize(("axis", "expected"), [
    ("roll", lambda: -np.sign(geometry.MOTOR_POS_FRD_M[:, 1])),   # left side (y < 0) up
    ("pitch", lambda: np.sign(geometry.MOTOR_POS_FRD_M[:, 0])),   # front (x > 0) up
    ("yaw", lambda: geometry.MOTOR_SPIN),                          # CCW rotors up: nose right
])
def test_mixer_differentials_have_the_right_sign_per_motor(axis, expected):
    """A positive roll/pitch/yaw demand raises exactly the motors whose torque produces it."""
    cmd = {"roll": 0.0, "pitch": 0.0, "yaw": 0.0, axis: 0.2}
    out = np.empty(8)
    *_flags, collective = mix_t(cmd["roll"], cmd["pitch"], cmd["yaw"], 0.5, 0.5, 0.2, out)
    np.testing.assert_allclose(out - collective, 0.1 * expected(), atol=1e-12)
    assert collective == pytest.approx(0.5)


def test_mixer_saturation_keeps_attitude_priority():
    """Roll 1.6 + yaw 0.8 at 90 % throttle: yaw is cut to MOT_YAW_HEADROOM (0.2), roll+yaw
    scaled by 1/1.8 to span exactly [0, 1] (collective gives way), all limit flags set."""
    out = np.empty(8)
    lr, lp, ly, _lo, up, collective = mix_t(1.6, 0.0, 0.8, 0.9, 0.9, 0.2, out)
    assert out.min() == pytest.approx(0.0, abs=1e-12)
    assert out.max() == pytest.approx(1.0, abs=1e-12)
    assert lr
    assert lp
    assert ly
    assert up
    assert collective == pytest.approx(0.5)
    np.testing.assert_allclose(out - collective, (1.6 * ROLL_FACTOR + 0.2 * YAW_FACTOR) / 1.8,
                               atol=1e-12)
    # moderate demand at high collective: collective is lowered so the top motor sits at 1,
    # the differential is kept whole
    lr, _lp, _ly, _lo, up, collective = mix_t(0.4, 0.0, 0.0, 0.95, 0.95, 0.2, out)
    assert not lr
    assert up
    assert collective == pytest.approx(0.8)
    assert out.max() == pytest.approx(1.0)
    np.testing.assert_allclose(out - collective, 0.4 * ROLL_FACTOR, atol=1e-12)


@settings(max_examples=300, deadline=None)
@given(st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3), st.floats(-0.5, 1.5),
       st.floats(0.0, 1.0))
def test_mixer_output_always_fits_and_keeps_the_roll_pitch_ratio(roll, pitch, yaw, thr, mix):
    """Any demand gives motor thrusts in [0, 1]; roll and pitch are scaled by one factor."""
    out = np.empty(8)
    *_flags, collective = mix_t(roll, pitch, yaw, thr, max(thr, mix), 0.2, out)
    assert np.all(out >= -1e-12)
    assert np.all(out <= 1.0 + 1e-12)
    d = out - collective
    # roll and pitch parts recovered from the differential (factors are orthogonal, ±0.5)
    r_part = d @ ROLL_FACTOR / (ROLL_FACTOR @ ROLL_FACTOR)
    p_part = d @ PITCH_FACTOR / (PITCH_FACTOR @ PITCH_FACTOR)
    assert r_part * pitch == pytest.approx(p_part * roll, abs=1e-9)


def test_thrust_linearisation_inverts_the_plant_expo():
    """With SPIN_MIN/MAX = 0/1 and MOT_THST_EXPO = the plant's, thrust ∝ the command exactly."""
    prop = PropulsionParams()
    llfc = LLFCParams(mot_spin_arm=0.0, mot_spin_min=0.0, mot_spin_max=1.0,
                      mot_thst_expo=prop.thrust_expo)
    thrust = np.linspace(0.0, 1.0, 41)
    pwm = throttle_to_pwm(llfc, thrust)
    omega = np.array([omega_command_t(prop, p) for p in pwm])
    np.testing.assert_allclose((omega / prop.omega_max_rad_s) ** 2, thrust, atol=1e-12)


def test_thrust_linearisation_spans_spin_min_to_spin_max():
    """Thrust 0 → MOT_SPIN_MIN, 1 → MOT_SPIN_MAX, monotonic in between."""
    p = LLFCParams()
    a = [thrust_to_actuator_t(t, p.mot_thst_expo, p.mot_spin_min, p.mot_spin_max)
         for t in np.linspace(0, 1, 51)]
    assert a[0] == pytest.approx(p.mot_spin_min)
    assert a[-1] == pytest.approx(p.mot_spin_max)
    assert np.all(np.diff(a) > 0)


def test_hover_throttle_round_trips_through_pwm():
    """hover_throttle_from_pwm is the inverse of throttle_to_pwm inside the spin range."""
    p = LLFCParams()
    for pwm in (1300.0, 1526.4, 1650.0):
        assert throttle_to_pwm(p, hover_throttle_from_pwm(p, pwm))[0] == pytest.approx(pwm)


# ---- parameters -----------------------------------------------------------------------------


@pytest.mark.parametrize("kwargs", [
    {"atc_rat_rll_p": float("nan")},
    {"psc_velxy_i": -1.0},
    {"wpnav_accel_m_s2": 0.0},
    {"atc_accel_r_max_rad_s2": -1.0},
    {"angle_max_rad": 0.0},
    {"angle_max_rad": math.radians(80.0)},
    {"mot_spin_min": 0.05},  # below spin_arm
    {"mot_spin_max": 0.1},
    {"mot_thst_hover": 1.0},
    {"mot_thst_expo": 1.5},
    {"mot_pwm_max_us": 1100.0},
    {"mot_yaw_headroom": 0.8},
    {"land_speed_m_s": float("inf")},
])
def test_bad_parameters_are_refused(kwargs):
    """NaN/inf gains, negative or zero limits and inconsistent motor ranges raise ParameterError."""
    with pytest.raises(ParameterError):
        LLFCParams(**kwargs)


def test_replace_revalidates():
    """``_replace`` goes through the same validation as the constructor."""
    with pytest.raises(ParameterError):
        LLFCParams()._replace(psc_posxy_p=-1.0)
    assert LLFCParams()._replace(psc_posxy_p=0.5).psc_posxy_p == 0.5


def test_ardupilot_names_map_onto_fields_with_units():
    """Every mapped name names a field; ANGLE_MAX is cdeg, WPNAV_ACCEL cm/s², round trip exact."""
    fields = set(LLFCParams._fields)
    assert all(field in fields for field, _ in ARDUPILOT_PARAM_NAMES.values())
    p = params_from_ardupilot(LLFCParams(), {"ANGLE_MAX": 3000, "WPNAV_ACCEL": 250,
                                             "atc_rat_rll_p": 0.3, "MOT_YAW_HEADROOM": 300})
    assert p.angle_max_rad == pytest.approx(math.radians(30.0))
    assert p.wpnav_accel_m_s2 == pytest.approx(2.5)
    assert p.atc_rat_rll_p == 0.3
    assert p.mot_yaw_headroom == pytest.approx(0.3)
    back = params_from_ardupilot(LLFCParams(), params_to_ardupilot(p))
    np.testing.assert_allclose(np.array(back), np.array(p), rtol=1e-12)
    with pytest.raises(KeyError):
        params_from_ardupilot(LLFCParams(), {"NOT_A_PARAM": 1.0})


# ---- kernel contract ------------------------------------------------------------------------


def _tick(params, state, mode, *, pos=None, vel=None, q=None, gyro=None, accel=None,
          vel_cmd=None, yaw_rate=0.0, pos_cmd=None):
    n = state.shape[0]
    z3 = np.zeros((n, 3))
    return llfc_step_batch(
        params, state, np.full(n, int(mode)), z3 if vel_cmd is None else vel_cmd, yaw_rate,
        z3 if pos_cmd is None else pos_cmd, z3 if pos is None else pos, z3 if vel is None else vel,
        np.tile([1.0, 0, 0, 0], (n, 1)) if q is None else q, z3 if gyro is None else gyro,
        z3 if accel is None else accel, DT)


def test_initial_state_layout():
    """Initial rows: targets at the position, level target at the yaw, hover throttle."""
    p = LLFCParams()
    s = llfc_initial_state(p, np.array([[1.0, 2.0, -3.0]]), np.array([0.4]))
    assert s.shape == (1, LLFC_STATE_SIZE)
    assert s[0, col.POS_TARGET_N] == 1.0
    assert s[0, col.POS_TARGET_U] == 3.0
    _r, _p, yaw = to_euler_t(*s[0, col.ATT_TARGET_W:col.ATT_TARGET_Z + 1])
    assert yaw == pytest.approx(0.4)
    assert s[0, col.THROTTLE_FILT] == p.mot_thst_hover
    assert s[0, col.VELXY_INTEG_N] == 0.0
    assert s[0, col.LAST_MODE] == -1.0


def test_disarmed_stops_and_spin_armed_idles_the_motors():
    """DISARMED writes MOT_PWM_MIN (rotors stop), SPIN_ARMED the MOT_SPIN_ARM command."""
    p = LLFCParams()
    s = llfc_initial_state(p, np.zeros((2, 3)), np.zeros(2))
    pwm, _ = _tick(p, s, LLFCMode.DISARMED)
    assert np.all(pwm == 1200.0)
    pwm, _ = _tick(p, s, LLFCMode.SPIN_ARMED)
    np.testing.assert_allclose(pwm, 1200.0 + 500.0 * p.mot_spin_arm)


def test_trimmed_hover_outputs_the_hover_command_on_every_motor():
    """At rest, level and trimmed, the first HOLD tick outputs the hover PWM on all 8 motors."""
    p = LLFCParams()._replace(mot_thst_hover=hover_throttle_from_pwm(LLFCParams(), 1526.0))
    s = llfc_initial_state(p, np.zeros((1, 3)), np.zeros(1))
    pwm, diag = _tick(p, s, LLFCMode.HOLD)
    np.testing.assert_allclose(pwm, 1526.0, atol=1e-6)
    assert diag[0, 3] == 0.0


@pytest.mark.parametrize("bad", ["pos", "q", "gyro", "accel", "vel_cmd"])
def test_non_finite_input_gives_nan_output_and_leaves_the_state(bad):
    """A NaN measurement (or the mode's command) writes NaN PWM, flags it, keeps the state."""
    p = LLFCParams()
    s = llfc_initial_state(p, np.zeros((1, 3)), np.zeros(1))
    before = s.copy()
    width = 4 if bad == "q" else 3
    kwargs = {bad: np.full((1, width), np.nan)}
    pwm, diag = _tick(p, s, LLFCMode.VELOCITY, **kwargs)
    assert np.all(np.isnan(pwm))
    assert int(diag[0, 3]) & FLAG_BAD_INPUT
    np.testing.assert_array_equal(s, before)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 5), st.lists(st.floats(-3.0, 3.0), min_size=19, max_size=19),
       st.integers(1, 40))
def test_kernel_output_is_finite_and_in_the_pwm_range(mode, x, ticks):
    """Any finite state and command keeps every motor command finite and inside
    [MOT_PWM_MIN, MOT_PWM_MAX]."""
    p = LLFCParams()
    s = llfc_initial_state(p, np.zeros((1, 3)), np.zeros(1))
    q = np.array([[1.0, 0.3 * x[0], 0.3 * x[1], 0.3 * x[2]]])
    q /= np.linalg.norm(q)
    for _ in range(ticks):
        pwm, _ = _tick(p, s, mode, pos=np.array([x[3:6]]) * 10.0, vel=np.array([x[6:9]]),
                       q=q, gyro=np.array([x[9:12]]), accel=np.array([x[12:15]]),
                       vel_cmd=np.array([x[15:18]]), yaw_rate=x[18],
                       pos_cmd=np.array([x[0:3]]) * 20.0)
        assert np.all(np.isfinite(pwm))
        assert np.all((pwm >= 1200.0) & (pwm <= 1700.0))
    assert np.all(np.isfinite(s))


def test_batch_of_n_equals_n_batches_of_one():
    """Stepping N perturbed trajectories together equals stepping each alone (serial/parallel)."""
    rng = np.random.default_rng(7)
    p = LLFCParams()
    n = 80  # above PARALLEL_MIN_BATCH: the threaded driver
    pos = rng.normal(size=(n, 3))
    vel = rng.normal(scale=0.5, size=(n, 3))
    q = rng.normal(scale=0.05, size=(n, 4))
    q[:, 0] += 1.0
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    gyro = rng.normal(scale=0.2, size=(n, 3))
    accel = rng.normal(scale=0.5, size=(n, 3))
    vel_cmd = rng.normal(size=(n, 3))
    mode = rng.integers(0, 6, size=n)
    s_all = llfc_initial_state(p, pos, rng.uniform(-3, 3, n))
    s_one = s_all.copy()
    for _ in range(5):
        pwm_all, diag_all = llfc_step_batch(p, s_all, mode, vel_cmd, 0.1, pos + 1.0, pos, vel,
                                            q, gyro, accel, DT)
        for i in range(n):
            row = s_one[i:i + 1]
            pwm_i, diag_i = llfc_step_batch(p, row, mode[i:i + 1], vel_cmd[i:i + 1], 0.1,
                                            pos[i:i + 1] + 1.0, pos[i:i + 1], vel[i:i + 1],
                                            q[i:i + 1], gyro[i:i + 1], accel[i:i + 1], DT)
            s_one[i] = row[0]
            np.testing.assert_array_equal(pwm_i[0], pwm_all[i])
            np.testing.assert_array_equal(diag_i[0], diag_all[i])
    np.testing.assert_array_equal(s_one, s_all)


def test_mode_change_captures_position_and_velocity_continuously():
    """Entering HOLD while moving puts the shaper at the current position/velocity and keeps
    the horizontal integrator (no output jump)."""
    p = LLFCParams()
    s = llfc_initial_state(p, np.zeros((1, 3)), np.zeros(1))
    vel = np.array([[2.0, -1.0, 0.3]])
    pos = np.array([[5.0, 6.0, -7.0]])
    for _ in range(400):  # flying the command exactly (the kinematics consistent)
        pwm_v, _ = _tick(p, s, LLFCMode.VELOCITY, pos=pos, vel=vel, vel_cmd=vel)
        pos = pos + vel * DT
    integ = s[0, col.VELXY_INTEG_N:col.VELXY_INTEG_E + 1].copy()
    pwm_h, _ = _tick(p, s, LLFCMode.HOLD, pos=pos, vel=vel)
    assert s[0, col.LAST_MODE] == LLFCMode.HOLD
    np.testing.assert_allclose(s[0, col.HOLD_POS_N:col.HOLD_POS_D + 1], pos[0])
    # captured here, then one shaper step along the captured velocity
    np.testing.assert_allclose(s[0, col.POS_TARGET_N:col.POS_TARGET_E + 1],
                               pos[0, :2] + vel[0, :2] * DT, atol=1e-6)
    assert s[0, col.POS_TARGET_U] == pytest.approx(-pos[0, 2] - vel[0, 2] * DT, abs=1e-6)
    np.testing.assert_allclose(s[0, col.VELXY_INTEG_N:col.VELXY_INTEG_E + 1], integ, atol=0.05)
    assert np.abs(pwm_h - pwm_v).max() < 5.0


# ---- closed loop on the vehicle model -------------------------------------------------------


def _lean_deg(q):
    return np.degrees(np.arccos(np.clip(1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2), -1.0, 1.0)))


def _target_lean_deg(llfc_state):
    q = llfc_state[:, col.ATT_TARGET_W:col.ATT_TARGET_Z + 1]
    return _lean_deg(q)


def _fly(sim, seconds, every=4):
    """Advance in chunks; record time, position, velocity, lean, target lean, yaw."""
    rec = {"t": [], "pos": [], "vel": [], "lean": [], "target_lean": [], "yaw": []}
    t0 = float(sim.t_s[0])
    for _ in range(round(seconds / (every * DT))):
        s = sim.advance(every)
        rec["t"].append(float(sim.t_s[0]) - t0)
        rec["pos"].append(s.pos_ned_m.copy())
        rec["vel"].append(s.vel_ned_m_s.copy())
        rec["lean"].append(_lean_deg(s.q_ned_frd))
        rec["target_lean"].append(_target_lean_deg(s.llfc))
        q = s.q_ned_frd
        rec["yaw"].append(np.arctan2(2 * (q[:, 0] * q[:, 3] + q[:, 1] * q[:, 2]),
                                     1 - 2 * (q[:, 2] ** 2 + q[:, 3] ** 2)))
    return {k: np.array(v) for k, v in rec.items()}


def _sim(n=1, llfc=None, wind=None, seed=0, start=START):
    sim = Simulator(SimParams(llfc=llfc), n=n, seed=seed, wind=wind)
    sim.reset(np.tile(start, (n, 1)), 0.0)
    return sim


ANGLE_MAX_DEG = math.degrees(LLFCParams().angle_max_rad)


def test_lateral_velocity_step_is_fast_and_well_damped():
    """1 m/s sideways step in still air: 90 % within 2 s (measured 0.94 s), overshoot under
    20 % (1.1 %), within 5 % from 3 s on (a 3 % dip while the velocity integrator takes
    over the drag), altitude within 5 cm, lean below ANGLE_MAX."""
    sim = _sim()
    sim.set_inputs(mode=LLFCMode.VELOCITY, vel_cmd_ned_m_s=[0.0, 1.0, 0.0])
    r = _fly(sim, 6.0)
    ve = r["vel"][:, 0, 1]
    t90 = r["t"][np.argmax(ve >= 0.9)]
    assert ve.max() >= 0.9
    assert t90 < 2.0
    assert t90 < 1.3  # the tuned figure, with margin
    assert ve.max() - 1.0 < 0.2
    assert ve.max() - 1.0 < 0.05
    assert np.abs(ve[r["t"] >= 3.0] - 1.0).max() < 0.05
    assert np.abs(ve[r["t"] >= 5.5] - 1.0).max() < 0.015
    assert np.abs(r["vel"][:, 0, 0]).max() < 0.01  # no cross-coupling into north
    assert np.abs(r["pos"][:, 0, 2] - START[2]).max() < 0.05
    assert r["lean"].max() < ANGLE_MAX_DEG


def test_hover_recovers_altitude_from_a_wrong_hover_throttle():
    """With MOT_THST_HOVER 15 % off the plant's, HOLD sags < 15 cm and is back within 1 cm
    after 5 s (the acceleration PID's integrator trims it); level within 0.1°."""
    sim = Simulator(SimParams(llfc=LLFCParams(mot_thst_hover=0.40), learned_hover=False),
                    n=1, seed=0)
    sim.reset(START[None], 0.0)
    sim.set_inputs(mode=LLFCMode.HOLD)
    r = _fly(sim, 8.0)
    dz = r["pos"][:, 0, 2] - START[2]
    assert np.abs(dz).max() < 0.15
    assert np.abs(dz[r["t"] >= 5.0]).max() < 0.01
    assert np.linalg.norm(r["pos"][-1, 0, :2] - START[:2]) < 0.01
    assert r["lean"].max() < 0.1


def test_yaw_rate_command_is_tracked_without_translation():
    """0.3 rad/s yaw-rate command: 90 % of the rate within 1 s (measured 0.4 s), within 4 %
    from 2 s and 1 % from 3.5 s on; the drone stays within 5 cm of its spot, level."""
    sim = _sim()
    sim.set_inputs(mode=LLFCMode.VELOCITY, vel_cmd_ned_m_s=[0.0, 0.0, 0.0],
                   yaw_rate_cmd_rad_s=0.3)
    r = _fly(sim, 4.0)
    yaw = np.unwrap(r["yaw"][:, 0])
    rate = np.gradient(yaw, r["t"])
    assert r["t"][np.argmax(rate >= 0.27)] < 1.0
    assert np.abs(rate[r["t"] >= 2.0] - 0.3).max() < 0.012
    assert np.abs(rate[r["t"] >= 3.5] - 0.3).max() < 0.003
    assert np.abs(r["pos"][:, 0] - START).max() < 0.05
    assert r["lean"].max() < 1.0


def test_hold_after_motion_brakes_to_a_stop():
    """HOLD entered at 3 m/s north: brakes within 2 s to under 0.1 m/s, stops ≈ 2.8 m on
    (shaper at 2.5 m/s², 5 m/s³), creeps on < 10 cm while the velocity integrator unwinds,
    then holds; lean below ANGLE_MAX."""
    sim = _sim()
    sim.set_inputs(mode=LLFCMode.VELOCITY, vel_cmd_ned_m_s=[3.0, 0.0, 0.0])
    sim.advance(400 * 4)
    entry = sim.state.pos_ned_m[0].copy()
    sim.set_inputs(mode=LLFCMode.HOLD)
    r = _fly(sim, 6.0)
    north = r["pos"][:, 0, 0] - entry[0]
    speed = np.linalg.norm(r["vel"][:, 0], axis=1)
    assert np.all(speed[r["t"] >= 2.0] < 0.1)
    assert np.all(speed[r["t"] >= 5.0] < 0.05)
    assert 2.0 < north[-1] < 4.0
    stop = north[np.argmax(speed < 0.1)]
    assert north.max() - stop < 0.15
    assert r["lean"].max() < ANGLE_MAX_DEG


def test_land_descends_at_land_speed_holding_position_until_touchdown():
    """LAND from 6 m: settles to LAND_SPEED (0.5 m/s ± 1 % from 4 s on) with < 5 cm drift,
    and reaches the ground."""
    sim = _sim(start=np.array([0.0, 30.0, -6.0]))
    sim.set_inputs(mode=LLFCMode.LAND)
    r = _fly(sim, 14.0)
    touched = sim.state.on_ground[0]
    vd = r["vel"][:, 0, 2]
    steady = (r["t"] > 4.0) & (r["pos"][:, 0, 2] < -1.2)
    assert steady.sum() > 100
    np.testing.assert_allclose(vd[steady], 0.5, rtol=0.01)
    assert np.abs(r["pos"][:, 0, :2] - START[:2]).max() < 0.05
    assert touched
    assert r["lean"].max() < ANGLE_MAX_DEG


def test_position_mode_flies_to_the_target():
    """POSITION 10 m east and 2 m up: within 10 cm in under 7 s (measured 4.6 s), overshoot
    < 20 cm (11 cm), within 5 cm at 9 s."""
    sim = _sim()
    target = START + np.array([0.0, 10.0, -2.0])
    sim.set_inputs(mode=LLFCMode.POSITION, pos_cmd_ned_m=target)
    r = _fly(sim, 9.0)
    err = np.linalg.norm(r["pos"][:, 0] - target, axis=1)
    assert r["t"][np.argmax(err < 0.1)] < 7.0
    assert err[-1] < 0.05
    assert r["pos"][:, 0, 1].max() - target[1] < 0.2
    assert r["lean"].max() < ANGLE_MAX_DEG


def test_takeoff_from_the_ground():
    """DISARMED on the ground → SPIN_ARMED → POSITION 5 m up: lifts off and holds 5 m."""
    sp = SimParams()
    feet = float(sp.ground.feet_frd_m[0, 2])
    sim = Simulator(sp, n=1, seed=0)
    sim.reset(np.array([[0.0, 30.0, -feet]]), 0.0, airborne=False)
    sim.set_inputs(mode=LLFCMode.SPIN_ARMED)
    sim.advance(400)
    assert sim.state.on_ground[0]
    sim.set_inputs(mode=LLFCMode.POSITION, pos_cmd_ned_m=[0.0, 30.0, -5.0])
    r = _fly(sim, 10.0)
    assert not sim.state.on_ground[0]
    assert abs(r["pos"][-1, 0, 2] + 5.0) < 0.02
    assert r["lean"].max() < 1.0


def test_lean_limit_bounds_the_commanded_lean():
    """With ANGLE_MAX = 10° a 5 m/s step saturates the lean: the target never exceeds 10°, the
    body overshoots it by < 0.5° (measured ≈ 0.3°)."""
    sim = _sim(llfc=LLFCParams(angle_max_rad=math.radians(10.0)))
    sim.set_inputs(mode=LLFCMode.VELOCITY, vel_cmd_ned_m_s=[0.0, 5.0, 0.0])
    r = _fly(sim, 6.0, every=1)
    assert r["target_lean"].max() <= 10.0 + 1e-6
    assert r["target_lean"].max() > 9.9  # the limit was reached
    assert r["lean"].max() < 10.5


def test_position_hold_in_20_kmh_crosswind():
    """HOLD in 20 km/h mean crosswind with σ = 1 m/s (3.6 km/h) turbulence, 16 winds × 60 s
    after 10 s of settling: horizontal error < 0.35 m (measured over 3 × 64 × 120 s: max
    0.19 m, rms 0.05 m), altitude error < 0.3 m (0.16 m), lean < 20° (13.5°, mean 5.9° into
    the wind) and below ANGLE_MAX; nothing diverges."""
    n = 16
    wind = WindParams(mean_speed_m_s=20 / 3.6, sigma_m_s=1.0, from_deg=90.0)
    sim = _sim(n=n, wind=wind, seed=11)
    sim.set_inputs(mode=LLFCMode.HOLD)
    sim.advance(400 * 10)
    r = _fly(sim, 60.0, every=8)
    err = np.linalg.norm(r["pos"][:, :, :2] - START[:2], axis=2)
    assert not sim.state.diverged.any()
    assert err.max() < 0.35
    assert np.abs(r["pos"][:, :, 2] - START[2]).max() < 0.3
    assert r["lean"].max() < 20.0
    assert r["lean"].max() < ANGLE_MAX_DEG
    assert r["lean"].mean() > 4.0  # it does lean into the wind
