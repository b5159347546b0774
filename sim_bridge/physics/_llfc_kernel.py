"""The per-tick LLFC kernel: PHYSICS.md 3.10's emulation order for one trajectory.

sensor filters → mode entry (init) → kinematic shaper (3.2) → NE and U controllers (3.3,
3.4) → throttle with angle boost and the motors' 2 Hz filter → thrust vector + yaw rate →
attitude input shaping and quaternion controller (3.5) → rate PIDs (3.6) → mixer (3.7) →
thrust linearisation and PWM (3.8). See ``llfc.py`` for the public API and the state layout.
"""

from __future__ import annotations

import math

from sim_bridge.physics import _llfc_layout as col
from sim_bridge.physics._jit import jit
from sim_bridge.physics._llfc_attitude import (
    ACCEL_RP_CONTROLLER_MAX_RAD_S2,
    ACCEL_RP_CONTROLLER_MIN_RAD_S2,
    ACCEL_Y_CONTROLLER_MAX_RAD_S2,
    ACCEL_Y_CONTROLLER_MIN_RAD_S2,
    THRUST_ERROR_ANGLE_RAD,
    YAW_MAX_ERROR_ANGLE_RAD,
    ang_vel_limit_t,
    attitude_from_thrust_vector_t,
    input_shaping_ang_vel_t,
    input_shaping_angle_t,
    thrust_vector_rotation_angles_t,
)
from sim_bridge.physics._llfc_math import (
    clamp_t,
    inv_sqrt_controller_t,
    limit_length_t,
    lowpass_alpha_t,
    pid_2d_update,
    pid_basic_update,
    pid_update,
    shape_pos_vel_accel_t,
    shape_pos_vel_accel_xy_t,
    shape_vel_accel_t,
    shape_vel_accel_xy_t,
    sqrt_controller_t,
    sqrt_controller_xy_t,
    update_pos_vel_accel_t,
    update_pos_vel_accel_xy_t,
)
from sim_bridge.physics._llfc_mixer import mix_t, thrust_to_actuator_t
from sim_bridge.physics.constants import GRAVITY_M_S2
from sim_bridge.physics.quat import (
    from_rotvec_t,
    normalize_t,
    quat_mul_t,
    rotate_inv_t,
    rotate_t,
    to_euler_t,
    wrap_pi_t,
)

MODE_DISARMED, MODE_SPIN_ARMED, MODE_VELOCITY, MODE_POSITION, MODE_HOLD, MODE_LAND = range(6)

FLAG_LIMIT_ROLL = 1
FLAG_LIMIT_PITCH = 2
FLAG_LIMIT_YAW = 4
FLAG_LIMIT_THR_LOWER = 8
FLAG_LIMIT_THR_UPPER = 16
FLAG_LEAN_LIMITED = 32
FLAG_BAD_INPUT = 64

ANGLE_LIMIT_THROTTLE_MAX = 0.8
"""AC_ATTITUDE_CONTROL_ANGLE_LIMIT_THROTTLE_MAX: lean limit once throttle nears 80 %."""

ANGLE_LIMIT_MIN_RAD = math.radians(10.0)
"""AC_ATTITUDE_CONTROL_ANGLE_LIMIT_MIN: floor of the throttle-based lean limit."""

OVERSPEED_GAIN_Z = 2.0
"""POSCONTROL_OVERSPEED_GAIN_Z."""

ACCEL_Z_DOWN_MAX_M_S2 = 7.5
"""AC_PosControl caps the downward shaping acceleration at 750 cm/s²."""

_G = GRAVITY_M_S2


@jit
def _relax_t(s, pn, pe, pd, vn, ve, vd, qw, qx, qy, qz):
    """On the ground (DISARMED / SPIN_ARMED): every target follows the vehicle, PIDs reset."""
    for k in range(col.GYRO_FILT_X):
        s[k] = 0.0
    s[col.POS_TARGET_N] = pn
    s[col.POS_TARGET_E] = pe
    s[col.POS_TARGET_U] = -pd
    s[col.VEL_DESIRED_N] = vn
    s[col.VEL_DESIRED_E] = ve
    s[col.VEL_DESIRED_U] = -vd
    s[col.ALTHOLD_LEAN_MAX] = 0.5 * math.pi
    s[col.ATT_TARGET_W] = qw
    s[col.ATT_TARGET_X] = qx
    s[col.ATT_TARGET_Y] = qy
    s[col.ATT_TARGET_Z] = qz
    for k in range(col.LIMIT_ROLL, col.LIMIT_THR_UPPER + 1):
        s[k] = 0.0
    s[col.RESET_POS] = 1.0
    s[col.RESET_RATE] = 1.0
    s[col.HOLD_POS_N] = pn
    s[col.HOLD_POS_E] = pe
    s[col.HOLD_POS_D] = pd


@jit
def _init_controllers_t(P, s, from_ground, pn, pe, pd, vn, ve, vd):
    """init_xy_controller + init_z_controller on entering a flying mode: targets at the
    current position and velocity, integrators chosen so the outputs stay continuous."""
    lean = min(max(s[col.ALTHOLD_LEAN_MAX], ANGLE_LIMIT_MIN_RAD), P.angle_max_rad)
    an, ae = (0.0, 0.0) if from_ground else (s[col.ACCEL_TARGET_N], s[col.ACCEL_TARGET_E])
    an, ae, _ = limit_length_t(an, ae, _G * math.tan(lean))
    s[col.ACCEL_TARGET_N] = an
    s[col.ACCEL_TARGET_E] = ae
    in_, ie, _ = limit_length_t(an, ae, P.psc_velxy_imax_m_s2)
    s[col.VELXY_INTEG_N] = in_
    s[col.VELXY_INTEG_E] = ie
    s[col.POS_TARGET_N] = pn
    s[col.POS_TARGET_E] = pe
    s[col.VEL_DESIRED_N] = vn
    s[col.VEL_DESIRED_E] = ve
    s[col.ACCEL_DESIRED_N] = 0.0
    s[col.ACCEL_DESIRED_E] = 0.0
    s[col.POS_TARGET_U] = -pd
    s[col.VEL_DESIRED_U] = -vd
    s[col.VELZ_INTEG] = 0.0
    az = -s[col.ACCEL_FILT_D]
    ad = clamp_t(az, -P.wpnav_accel_z_m_s2, P.wpnav_accel_z_m_s2)
    s[col.ACCEL_DESIRED_U] = ad
    s[col.ACCEL_TARGET_U] = ad
    imax = max(P.psc_accz_imax, P.mot_thst_hover)
    if from_ground:
        s[col.ACCZ_INTEG] = 0.0
    else:
        s[col.ACCZ_INTEG] = clamp_t((s[col.THROTTLE_IN] - P.mot_thst_hover)
                                  - 0.1 * P.psc_accz_p * (ad - az), -imax, imax)
    s[col.RESET_POS] = 1.0
    s[col.HOLD_POS_N] = pn
    s[col.HOLD_POS_E] = pe
    s[col.HOLD_POS_D] = pd


@jit
def _shape_t(P, s, mode, vn_cmd, ve_cmd, vd_cmd, pn_cmd, pe_cmd, pd_cmd, accel_xy, jerk_xy,
             accel_z, jerk_z, dt):
    """input_vel_accel_* / input_pos_vel_accel_* for the mode: advance the kinematic path."""
    ptn, pte, vdn, vde = update_pos_vel_accel_xy_t(
        s[col.POS_TARGET_N], s[col.POS_TARGET_E], s[col.VEL_DESIRED_N], s[col.VEL_DESIRED_E],
        s[col.ACCEL_DESIRED_N], s[col.ACCEL_DESIRED_E], dt, s[col.LIMIT_N], s[col.LIMIT_E],
        s[col.POS_ERROR_N], s[col.POS_ERROR_E], s[col.VELXY_ERROR_N], s[col.VELXY_ERROR_E])
    adn, ade = s[col.ACCEL_DESIRED_N], s[col.ACCEL_DESIRED_E]
    if mode == MODE_POSITION:
        adn, ade = shape_pos_vel_accel_xy_t(
            pn_cmd, pe_cmd, 0.0, 0.0, 0.0, 0.0, ptn, pte, vdn, vde, adn, ade,
            P.wpnav_speed_m_s, accel_xy, jerk_xy, dt, False)
    else:
        vin_n, vin_e = (vn_cmd, ve_cmd) if mode == MODE_VELOCITY else (0.0, 0.0)
        adn, ade = shape_vel_accel_xy_t(vin_n, vin_e, 0.0, 0.0, vdn, vde, adn, ade, accel_xy,
                                        jerk_xy, dt, False)
    s[col.POS_TARGET_N] = ptn
    s[col.POS_TARGET_E] = pte
    s[col.VEL_DESIRED_N] = vdn
    s[col.VEL_DESIRED_E] = vde
    s[col.ACCEL_DESIRED_N] = adn
    s[col.ACCEL_DESIRED_E] = ade

    # vertical, up positive; over-speed raises the limits (calculate_overspeed_gain)
    vdu = s[col.VEL_DESIRED_U]
    gain = 1.0
    if vdu < -P.wpnav_speed_dn_m_s:
        gain = OVERSPEED_GAIN_Z * vdu / -P.wpnav_speed_dn_m_s
    elif vdu > P.wpnav_speed_up_m_s:
        gain = OVERSPEED_GAIN_Z * vdu / P.wpnav_speed_up_m_s
    az_max = accel_z * gain
    jz = jerk_z * gain
    limit_u = s[col.LIMIT_U]
    if mode == MODE_LAND:  # land_at_climb_rate_cm(ignore_descent_limit = true)
        limit_u = max(limit_u, 0.0)
    ptu, vdu = update_pos_vel_accel_t(s[col.POS_TARGET_U], vdu, s[col.ACCEL_DESIRED_U], dt, limit_u,
                                      s[col.POS_ERROR_U], s[col.VELZ_ERROR])
    adu = s[col.ACCEL_DESIRED_U]
    a_min = -min(az_max, ACCEL_Z_DOWN_MAX_M_S2)
    if mode == MODE_POSITION:
        adu = shape_pos_vel_accel_t(-pd_cmd, 0.0, 0.0, ptu, vdu, adu, -P.wpnav_speed_dn_m_s,
                                    P.wpnav_speed_up_m_s, a_min, az_max, jz, dt, False)
    else:
        if mode == MODE_VELOCITY:
            vin_u = -vd_cmd
        elif mode == MODE_LAND:
            vin_u = -P.land_speed_m_s
        else:
            vin_u = 0.0
        adu = shape_vel_accel_t(vin_u, 0.0, vdu, adu, a_min, az_max, jz, dt, False)
    s[col.POS_TARGET_U] = ptu
    s[col.VEL_DESIRED_U] = vdu
    s[col.ACCEL_DESIRED_U] = adu


@jit
def _ne_controller_t(P, s, pn, pe, vn, ve, accel_xy, dt, reset):
    """update_xy_controller: P on position (sqrt law) + PID on velocity + lean limit.
    Returns the horizontal acceleration target (m/s², NE) and whether it was lean-limited."""
    kp = P.psc_posxy_p
    ex, ey = s[col.POS_TARGET_N] - pn, s[col.POS_TARGET_E] - pe
    err_max = 0.0
    if kp > 0.0 and P.wpnav_speed_m_s > 0.0:
        err_max = inv_sqrt_controller_t(P.wpnav_speed_m_s, kp, accel_xy)
    if err_max > 0.0:
        ex, ey, limited = limit_length_t(ex, ey, err_max)
        if limited:
            s[col.POS_TARGET_N] = pn + ex
            s[col.POS_TARGET_E] = pe + ey
    s[col.POS_ERROR_N] = ex
    s[col.POS_ERROR_E] = ey
    cvn, cve = sqrt_controller_xy_t(ex, ey, kp, accel_xy, dt)
    vtn = cvn + s[col.VEL_DESIRED_N]
    vte = cve + s[col.VEL_DESIRED_E]
    atn, ate = pid_2d_update(
        s, col.VELXY_ERROR_N, col.VELXY_DERIV_N, col.VELXY_INTEG_N, vtn, vte, vn, ve,
        P.psc_velxy_p, P.psc_velxy_i, P.psc_velxy_d, P.psc_velxy_ff, P.psc_velxy_imax_m_s2,
        P.psc_velxy_flte_hz, P.psc_velxy_fltd_hz, dt, s[col.LIMIT_N], s[col.LIMIT_E], reset)
    atn += s[col.ACCEL_DESIRED_N]
    ate += s[col.ACCEL_DESIRED_E]
    lean = min(max(s[col.ALTHOLD_LEAN_MAX], ANGLE_LIMIT_MIN_RAD), P.angle_max_rad)
    atn, ate, lean_limited = limit_length_t(atn, ate, _G * math.tan(lean))
    s[col.LIMIT_N] = atn if lean_limited else 0.0
    s[col.LIMIT_E] = ate if lean_limited else 0.0
    s[col.ACCEL_TARGET_N] = atn
    s[col.ACCEL_TARGET_E] = ate
    return atn, ate, lean_limited


@jit
def _u_controller_t(P, s, pd, vd, accel_z, dt, reset):
    """update_z_controller: P on altitude, P(ID) on climb rate, PID on vertical acceleration
    → throttle (hover-trimmed). Returns the throttle demand before angle boost."""
    kp = P.psc_posz_p
    pu, vu = -pd, -vd
    ez = s[col.POS_TARGET_U] - pu
    if kp > 0.0:
        e_min = inv_sqrt_controller_t(-P.wpnav_speed_dn_m_s, kp, accel_z)
        e_max = inv_sqrt_controller_t(P.wpnav_speed_up_m_s, kp, accel_z)
        if ez < e_min:
            ez = e_min
            s[col.POS_TARGET_U] = pu + ez
        elif ez > e_max:
            ez = e_max
            s[col.POS_TARGET_U] = pu + ez
    s[col.POS_ERROR_U] = ez
    vtu = sqrt_controller_t(ez, kp, accel_z, dt) + s[col.VEL_DESIRED_U]
    lower = s[col.LIMIT_THR_LOWER] != 0.0
    upper = s[col.LIMIT_THR_UPPER] != 0.0
    atu = pid_basic_update(s, col.VELZ_ERROR, col.VELZ_DERIV, col.VELZ_INTEG, vtu, vu, P.psc_velz_p,
                           P.psc_velz_i, P.psc_velz_d, P.psc_velz_imax_m_s2, P.psc_velz_flte_hz,
                           P.psc_velz_fltd_hz, dt, lower, upper, reset)
    atu += s[col.ACCEL_DESIRED_U]
    s[col.ACCEL_TARGET_U] = atu
    az_meas = -s[col.ACCEL_FILT_D]
    imax = max(P.psc_accz_imax, P.mot_thst_hover)
    thr = pid_update(s, col.ACCZ_TARGET, col.ACCZ_ERROR, col.ACCZ_DERIV, col.ACCZ_INTEG, atu,
                     az_meas, 0.1 * P.psc_accz_p, 0.1 * P.psc_accz_i, 0.1 * P.psc_accz_d, 0.0, imax,
                     P.psc_accz_fltt_hz, P.psc_accz_flte_hz, P.psc_accz_fltd_hz, dt,
                     lower or upper, reset)
    s[col.LIMIT_U] = 1.0 if upper else (-1.0 if lower else 0.0)
    return thr + P.mot_thst_hover


@jit
def _attitude_t(P, s, atn, ate, yaw_rate_cmd, qw, qx, qy, qz, gz, dt):
    """input_thrust_vector_rate_heading + attitude_controller_run_quat.
    Returns the body-rate target (rad/s, FRD)."""
    tw, tx = s[col.ATT_TARGET_W], s[col.ATT_TARGET_X]
    ty, tz = s[col.ATT_TARGET_Y], s[col.ATT_TARGET_Z]
    dw, dx, dy, dz = attitude_from_thrust_vector_t(atn, ate, -_G, 0.0)
    ex, ey, _ez, _cw, _cx, _cy, _cz, _ta, _te = thrust_vector_rotation_angles_t(
        dw, dx, dy, dz, tw, tx, ty, tz)
    slew = P.atc_slew_yaw_rad_s
    if P.atc_rate_y_max_rad_s > 0.0:
        slew = min(slew, P.atc_rate_y_max_rad_s)
    heading_rate = clamp_t(yaw_rate_cmd, -slew, slew)
    wx = input_shaping_angle_t(ex, P.atc_input_tc_s, P.atc_accel_r_max_rad_s2,
                               s[col.ANG_VEL_TARGET_X], dt)
    wy = input_shaping_angle_t(ey, P.atc_input_tc_s, P.atc_accel_p_max_rad_s2,
                               s[col.ANG_VEL_TARGET_Y], dt)
    wz = input_shaping_ang_vel_t(s[col.ANG_VEL_TARGET_Z], heading_rate, P.atc_accel_y_max_rad_s2,
                                 dt)
    wx, wy, wz = ang_vel_limit_t(wx, wy, wz, P.atc_rate_r_max_rad_s, P.atc_rate_p_max_rad_s,
                                 slew)

    # attitude_controller_run_quat: error of the measured attitude from the target
    ex, ey, ez, cw, cx, cy, cz, _ta, t_err = thrust_vector_rotation_angles_t(
        tw, tx, ty, tz, qw, qx, qy, qz)
    yaw_acc = clamp_t(0.5 * P.atc_accel_y_max_rad_s2, ACCEL_Y_CONTROLLER_MIN_RAD_S2,
                      ACCEL_Y_CONTROLLER_MAX_RAD_S2)
    if P.atc_rat_yaw_p > 0.0 and P.atc_ang_yaw_p > 0.0:
        h_max = min(inv_sqrt_controller_t(1.0 / P.atc_rat_yaw_p, P.atc_ang_yaw_p, yaw_acc),
                    YAW_MAX_ERROR_ANGLE_RAD)
        if abs(ez) > h_max:
            ez = clamp_t(wrap_pi_t(ez), -h_max, h_max)
            hw, hx, hy, hz = from_rotvec_t(0.0, 0.0, ez)
            aw, ax, ay, az = quat_mul_t(qw, qx, qy, qz, cw, cx, cy, cz)
            tw, tx, ty, tz = quat_mul_t(aw, ax, ay, az, hw, hx, hy, hz)
    rp_acc_r = clamp_t(0.5 * P.atc_accel_r_max_rad_s2, ACCEL_RP_CONTROLLER_MIN_RAD_S2,
                       ACCEL_RP_CONTROLLER_MAX_RAD_S2)
    rp_acc_p = clamp_t(0.5 * P.atc_accel_p_max_rad_s2, ACCEL_RP_CONTROLLER_MIN_RAD_S2,
                       ACCEL_RP_CONTROLLER_MAX_RAD_S2)
    rx = sqrt_controller_t(ex, P.atc_ang_rll_p, rp_acc_r, dt)
    ry = sqrt_controller_t(ey, P.atc_ang_pit_p, rp_acc_p, dt)
    rz = sqrt_controller_t(ez, P.atc_ang_yaw_p, yaw_acc, dt)
    rx, ry, rz = ang_vel_limit_t(rx, ry, rz, P.atc_rate_r_max_rad_s, P.atc_rate_p_max_rad_s,
                                 P.atc_rate_y_max_rad_s)
    # target-frame angular velocity as seen in the body frame
    fn, fe, fd = rotate_t(tw, tx, ty, tz, wx, wy, wz)
    ffx, ffy, ffz = rotate_inv_t(qw, qx, qy, qz, fn, fe, fd)
    if t_err > 2.0 * THRUST_ERROR_ANGLE_RAD:
        rz = gz
    elif t_err > THRUST_ERROR_ANGLE_RAD:
        k = 1.0 - (t_err - THRUST_ERROR_ANGLE_RAD) / THRUST_ERROR_ANGLE_RAD
        rx += ffx
        ry += ffy
        rz = gz * (1.0 - k) + (rz + ffz) * k
    else:
        rx += ffx
        ry += ffy
        rz += ffz
    uw, ux, uy, uz = from_rotvec_t(wx * dt, wy * dt, wz * dt)
    tw, tx, ty, tz = quat_mul_t(tw, tx, ty, tz, uw, ux, uy, uz)
    tw, tx, ty, tz = normalize_t(tw, tx, ty, tz)
    s[col.ATT_TARGET_W] = tw
    s[col.ATT_TARGET_X] = tx
    s[col.ATT_TARGET_Y] = ty
    s[col.ATT_TARGET_Z] = tz
    s[col.ANG_VEL_TARGET_X] = wx
    s[col.ANG_VEL_TARGET_Y] = wy
    s[col.ANG_VEL_TARGET_Z] = wz
    return rx, ry, rz


@jit
def _finite6(a, b, c, d, e, f):
    return (math.isfinite(a) and math.isfinite(b) and math.isfinite(c) and math.isfinite(d)
            and math.isfinite(e) and math.isfinite(f))


@jit
def llfc_step_t(P, s, mode, vn_cmd, ve_cmd, vd_cmd, yaw_rate_cmd, pn_cmd, pe_cmd, pd_cmd,
                pn, pe, pd, vn, ve, vd, qw, qx, qy, qz, gyro_p, gyro_q, gyro_r,
                accel_n, accel_e, accel_d, dt_s, out_pwm):
    """One 400 Hz tick of the LLFC for one trajectory (documented in ``llfc.py``)."""
    ok = (_finite6(pn, pe, pd, vn, ve, vd) and _finite6(qw, qx, qy, qz, gyro_p, gyro_q)
          and _finite6(gyro_r, accel_n, accel_e, accel_d, dt_s, 0.0) and dt_s > 0.0
          and MODE_DISARMED <= mode <= MODE_LAND)
    if mode == MODE_VELOCITY:
        ok = ok and _finite6(vn_cmd, ve_cmd, vd_cmd, yaw_rate_cmd, 0.0, 0.0)
    elif mode == MODE_POSITION:
        ok = ok and _finite6(pn_cmd, pe_cmd, pd_cmd, yaw_rate_cmd, 0.0, 0.0)
    if not ok:
        for k in range(8):
            out_pwm[k] = math.nan
        return math.nan, math.nan, math.nan, FLAG_BAD_INPUT
    dt = dt_s
    a = lowpass_alpha_t(dt, P.ins_gyro_filter_hz)
    s[col.GYRO_FILT_X] += a * (gyro_p - s[col.GYRO_FILT_X])
    s[col.GYRO_FILT_Y] += a * (gyro_q - s[col.GYRO_FILT_Y])
    s[col.GYRO_FILT_Z] += a * (gyro_r - s[col.GYRO_FILT_Z])
    a = lowpass_alpha_t(dt, P.ins_accel_filter_hz)
    s[col.ACCEL_FILT_N] += a * (accel_n - s[col.ACCEL_FILT_N])
    s[col.ACCEL_FILT_E] += a * (accel_e - s[col.ACCEL_FILT_E])
    s[col.ACCEL_FILT_D] += a * (accel_d - s[col.ACCEL_FILT_D])
    gx, gy, gz = s[col.GYRO_FILT_X], s[col.GYRO_FILT_Y], s[col.GYRO_FILT_Z]
    qw, qx, qy, qz = normalize_t(qw, qx, qy, qz)
    pwm_span = P.mot_pwm_max_us - P.mot_pwm_min_us

    if mode <= MODE_SPIN_ARMED:
        _relax_t(s, pn, pe, pd, vn, ve, vd, qw, qx, qy, qz)
        s[col.LAST_MODE] = mode
        pwm = P.mot_pwm_min_us
        if mode == MODE_SPIN_ARMED:
            pwm += pwm_span * P.mot_spin_arm
        for k in range(8):
            out_pwm[k] = pwm
        return 0.0, 0.0, 0.0, 0

    last = s[col.LAST_MODE]
    if last != mode:
        from_ground = MODE_DISARMED <= last <= MODE_SPIN_ARMED
        _init_controllers_t(P, s, from_ground, pn, pe, pd, vn, ve, vd)
    s[col.LAST_MODE] = mode
    reset_pos = s[col.RESET_POS] != 0.0
    reset_rate = s[col.RESET_RATE] != 0.0
    s[col.RESET_POS] = 0.0
    s[col.RESET_RATE] = 0.0

    # shaping limits (set_max_speed_accel_xy / _z)
    accel_xy = P.wpnav_accel_m_s2
    jerk_xy = P.psc_jerk_xy_m_s3
    rate_rp = min(P.atc_rate_r_max_rad_s, P.atc_rate_p_max_rad_s)
    if rate_rp > 0.0:
        jerk_xy = min(jerk_xy, rate_rp * _G)
    snap = min(P.atc_accel_r_max_rad_s2, P.atc_accel_p_max_rad_s2) * _G
    jerk_xy = min(jerk_xy, 0.5 * math.sqrt(accel_xy * snap))
    accel_z = P.wpnav_accel_z_m_s2
    jerk_z = P.psc_jerk_z_m_s3
    for f_hz in (P.psc_accz_fltt_hz, P.psc_accz_flte_hz):
        if f_hz > 0.0:
            jerk_z = min(jerk_z, min(_G, accel_z) * 2.0 * math.pi * f_hz / 5.0)

    _shape_t(P, s, mode, vn_cmd, ve_cmd, vd_cmd, pn_cmd, pe_cmd, pd_cmd, accel_xy, jerk_xy,
             accel_z, jerk_z, dt)
    atn, ate, lean_limited = _ne_controller_t(P, s, pn, pe, vn, ve, accel_xy, dt, reset_pos)
    thr = _u_controller_t(P, s, pd, vd, accel_z, dt, reset_pos)

    # set_throttle_out: throttle-based lean limit, angle boost, mixer headroom, 2 Hz filter
    hover = P.mot_thst_hover
    s[col.THROTTLE_IN] = thr
    lean_target = math.acos(clamp_t(thr / ANGLE_LIMIT_THROTTLE_MAX, 0.0, 1.0))
    s[col.ALTHOLD_LEAN_MAX] += dt / (dt + P.atc_ang_lim_tc_s) * (lean_target
                                                               - s[col.ALTHOLD_LEAN_MAX])
    cos_tilt = 1.0 - 2.0 * (qx * qx + qy * qy)
    thr_boost = thr * clamp_t(10.0 * cos_tilt, 0.0, 1.0) / clamp_t(cos_tilt, 0.1, 1.0)
    t_avg = clamp_t(max(thr_boost, thr), 0.0, 1.0)
    mix = P.thr_mix_max
    avg_max = max(t_avg, t_avg * max(0.0, 1.0 - mix) + hover * mix)
    tf = s[col.THROTTLE_FILT]
    tf += lowpass_alpha_t(dt, P.throttle_cutoff_hz) * (thr_boost - tf)
    s[col.THROTTLE_FILT] = clamp_t(tf, 0.0, 1.0)

    rx, ry, rz = _attitude_t(P, s, atn, ate, yaw_rate_cmd if mode <= MODE_POSITION else 0.0,
                             qw, qx, qy, qz, gz, dt)

    r0, p0, y0 = col.RATE_ROLL, col.RATE_PITCH, col.RATE_YAW
    roll = pid_update(s, r0, r0 + 1, r0 + 2, r0 + 3, rx, gx, P.atc_rat_rll_p, P.atc_rat_rll_i,
                      P.atc_rat_rll_d, P.atc_rat_rll_ff, P.atc_rat_rll_imax,
                      P.atc_rat_rll_fltt_hz, P.atc_rat_rll_flte_hz, P.atc_rat_rll_fltd_hz, dt,
                      s[col.LIMIT_ROLL] != 0.0, reset_rate)
    pitch = pid_update(s, p0, p0 + 1, p0 + 2, p0 + 3, ry, gy, P.atc_rat_pit_p, P.atc_rat_pit_i,
                       P.atc_rat_pit_d, P.atc_rat_pit_ff, P.atc_rat_pit_imax,
                       P.atc_rat_pit_fltt_hz, P.atc_rat_pit_flte_hz, P.atc_rat_pit_fltd_hz, dt,
                       s[col.LIMIT_PITCH] != 0.0, reset_rate)
    yaw = pid_update(s, y0, y0 + 1, y0 + 2, y0 + 3, rz, gz, P.atc_rat_yaw_p, P.atc_rat_yaw_i,
                     P.atc_rat_yaw_d, P.atc_rat_yaw_ff, P.atc_rat_yaw_imax,
                     P.atc_rat_yaw_fltt_hz, P.atc_rat_yaw_flte_hz, P.atc_rat_yaw_fltd_hz, dt,
                     s[col.LIMIT_YAW] != 0.0, reset_rate)

    l_roll, l_pitch, l_yaw, l_low, l_up, collective = mix_t(
        roll, pitch, yaw, s[col.THROTTLE_FILT], avg_max, P.mot_yaw_headroom, out_pwm)
    s[col.LIMIT_ROLL] = 1.0 if l_roll else 0.0
    s[col.LIMIT_PITCH] = 1.0 if l_pitch else 0.0
    s[col.LIMIT_YAW] = 1.0 if l_yaw else 0.0
    s[col.LIMIT_THR_LOWER] = 1.0 if l_low else 0.0
    s[col.LIMIT_THR_UPPER] = 1.0 if l_up else 0.0
    for k in range(8):
        act = thrust_to_actuator_t(out_pwm[k], P.mot_thst_expo, P.mot_spin_min, P.mot_spin_max)
        out_pwm[k] = P.mot_pwm_min_us + pwm_span * act

    flags = ((FLAG_LIMIT_ROLL if l_roll else 0) | (FLAG_LIMIT_PITCH if l_pitch else 0)
             | (FLAG_LIMIT_YAW if l_yaw else 0) | (FLAG_LIMIT_THR_LOWER if l_low else 0)
             | (FLAG_LIMIT_THR_UPPER if l_up else 0) | (FLAG_LEAN_LIMITED if lean_limited else 0))
    roll_t, pitch_t, _yaw_t = to_euler_t(s[col.ATT_TARGET_W], s[col.ATT_TARGET_X],
                                         s[col.ATT_TARGET_Y], s[col.ATT_TARGET_Z])
    return roll_t, pitch_t, collective, flags
