"""Low-level flight controller: an emulation of ArduPilot Copter's GUIDED control chain.

Cascade per 400 Hz tick (PHYSICS.md 3.10): kinematic shaper of the command (3.2) →
horizontal position/velocity controller with the lean-angle limit (3.3) and vertical
position/velocity/acceleration controller to throttle (3.4) → thrust vector + yaw rate →
attitude input shaping and quaternion square-root attitude controller (3.5) → rate PIDs
(3.6) → X8 coaxial mixer with yaw headroom and attitude priority (3.7) → thrust
linearisation and PWM (3.8). The building blocks are in ``_llfc_math`` (control.cpp,
AC_PID), ``_llfc_attitude`` (AC_AttitudeControl), ``_llfc_mixer`` (AP_MotorsMatrix,
thrust linearisation); the tick itself in ``_llfc_kernel``.

Public API::

    LLFCParams(...)                           # ArduPilot parameters, lower-case, SI units
    LLFCMode                                  # DISARMED .. LAND
    LLFC_STATE_SIZE, llfc_initial_state(P, pos_ned_m (N, 3), yaw_rad (N,)) -> (N, SIZE)
    llfc_step_t(P, s, mode, vn_cmd, ve_cmd, vd_cmd, yaw_rate_cmd, pn_cmd, pe_cmd, pd_cmd,
                pn, pe, pd, vn, ve, vd, qw, qx, qy, qz, gyro_p, gyro_q, gyro_r,
                accel_n, accel_e, accel_d, dt_s, out_pwm)
        -> (roll_target_rad, pitch_target_rad, collective_throttle, flags)
    llfc_step_batch(...)                      # the same over (N, ...) arrays
    ARDUPILOT_PARAM_NAMES, params_from_ardupilot, params_to_ardupilot
    hover_throttle_from_pwm(P, pwm_us), throttle_to_pwm(P, thrust)

Modes (``LLFCMode``; ``mode`` is an int per tick, a change re-initialises the position
controller at the current position/velocity with continuous outputs, as a mode change
does in ArduPilot):

* ``DISARMED`` (0): every motor at ``mot_pwm_min_us`` (rotors stop); all targets follow
  the vehicle, integrators zero.
* ``SPIN_ARMED`` (1): armed on the ground, motors at ``mot_spin_arm``; otherwise as
  DISARMED.
* ``VELOCITY`` (2): GUIDED velocity + yaw rate: ``(vn, ve, vd)_cmd`` NED m/s and
  ``yaw_rate_cmd`` rad/s through ``input_vel_accel_xy/_z``; the shaper integrates a
  position target, so position errors (gusts) are corrected back toward the path.
* ``POSITION`` (3): fly to / hold ``(pn, pe, pd)_cmd`` NED m with the yaw-rate command
  (GUIDED PosVelAccel: ``input_pos_vel_accel_xy/_z`` at WPNAV speeds and accelerations).
* ``HOLD`` (4): BRAKE/LOITER with centred sticks: on the first tick the shaper is captured
  at the current position and velocity, then decelerated to zero (jerk-limited at
  ``wpnav_accel_m_s2``) and holds where it stops; yaw rate 0.
* ``LAND`` (5): horizontal as HOLD; descend at ``land_speed_m_s`` with the descent limit
  ignored (the shell disarms on touchdown); yaw rate 0.

State row (``LLFC_STATE_SIZE`` = 70 float64, columns named in ``_llfc_layout``; vertical
position-controller quantities are up-positive as in AC_PosControl):

====== ============================================================================
 0-2   POS_TARGET_N/E/U: shaper position target, m
 3-5   VEL_DESIRED_N/E/U: shaper velocity, m/s
 6-8   ACCEL_DESIRED_N/E/U: shaper acceleration, m/s²
 9-11  ACCEL_TARGET_N/E/U: acceleration demanded of the vehicle, m/s² (NE lean-limited)
12-14  LIMIT_N/E/U: limit vector (saturated acceleration direction / throttle ±1)
15-17  POS_ERROR_N/E/U: position error after the P controller's clamp, m
18-23  VELXY_ERROR/DERIV/INTEG_N/E: horizontal velocity PID (m/s, m/s², m/s²)
24-26  VELZ_ERROR/DERIV/INTEG: climb-rate PID
27-30  ACCZ_TARGET/ERROR/DERIV/INTEG: vertical acceleration PID (integrator in throttle)
31     THROTTLE_IN: throttle demand before angle boost (0..1)
32     THROTTLE_FILT: the motors' 2 Hz filtered throttle (0..1)
33     ALTHOLD_LEAN_MAX: throttle-based lean limit, rad (1 s filter)
34-37  ATT_TARGET_W/X/Y/Z: target attitude quaternion, target→NED
38-40  ANG_VEL_TARGET_X/Y/Z: target angular velocity in the target frame, rad/s
41-52  RATE_ROLL/PITCH/YAW + 0..3: rate PID filtered target, error, derivative, integrator
53-55  GYRO_FILT_X/Y/Z: INS_GYRO_FILTER output, rad/s FRD
56-58  ACCEL_FILT_N/E/D: INS_ACCEL_FILTER output (kinematic acceleration), m/s² NED
59-63  LIMIT_ROLL/PITCH/YAW/THR_LOWER/THR_UPPER: mixer saturation flags of the last tick
64     LAST_MODE: mode of the last tick (−1: never stepped)
65-66  RESET_POS / RESET_RATE: re-seed the PID filters at the next update
67-69  HOLD_POS_N/E/D: position when the current flying mode was entered, m NED
====== ============================================================================

Inputs of ``llfc_step_t``: ``s`` this trajectory's state row (updated in place); position
NED m, velocity NED m/s, ``q_ned_frd`` scalar first, gyro FRD rad/s (raw: the LLFC applies
INS_GYRO_FILTER), ``accel_*`` the measured kinematic acceleration NED m/s² (gravity not
included; the LLFC applies INS_ACCEL_FILTER), ``dt_s`` > 0; ``out_pwm`` an (8,) row
receiving the motor commands in µs in CONTRACT.md's motor order. Non-finite measurements,
a non-finite command used by the mode, dt <= 0 or an unknown mode write NaN to
``out_pwm``, leave ``s`` untouched and return ``FLAG_BAD_INPUT``.

Flags (returned bit set): 1 roll, 2 pitch, 4 yaw saturated, 8 throttle lower, 16 throttle
upper limit, 32 horizontal acceleration lean-limited, 64 bad input.

Deviations from ArduPilot (4.5-era code; PHYSICS.md 3.10 lists what may be simplified):

* no EKF: the measured state is whatever the vehicle passes; INS_GYRO_FILTER and
  INS_ACCEL_FILTER are applied here; no notch filters, no vibration compensation, EKF
  gain scalers 1; GUIDED intake and GUID_TIMEOUT belong to the shell;
* POSITION is GUIDED's PosVelAccel sub-mode (``input_pos_vel_accel``), not the S-curve
  waypoint navigation GUIDED uses for a position-only target;
* HOLD is LOITER/BRAKE with centred sticks as ``input_vel_accel(0)`` from the captured state
  at WPNAV_ACCEL and PSC_JERK_XY (BRAKE's 7.5 m/s² and LOITER's own brake parameters are
  not emulated); LAND is only the final descent at LAND_SPEED (no LAND_ALT_LOW fast
  phase, no land detector, ATC_THR_MIX stays at its in-flight value);
* spool states are reduced to DISARMED / SPIN_ARMED / flying; entering a flying mode from
  the ground zeroes the integrators and raises the collective from 0 through the 2 Hz
  filter (ArduPilot's takeoff code manages the integrator differently);
* no MOT_HOVER_LEARN (the vehicle sets MOT_THST_HOVER), battery compensation, MOT_SLEW,
  motor-loss boost, throttle gain boost, rate slew limiters (SMAX) or rate time constants;
  PWM is not rounded to whole µs; angle boost uses this tick's measured tilt;
* yaw is always rate-commanded (``input_thrust_vector_rate_heading``); HOLD and LAND
  command 0, which holds the target heading;
* ``shape_pos_vel_accel`` is the 4.5 form, without master's ``sqrt_controller_accel``
  closing-rate term (a ~1 cm overshoot on a 10 m move).
"""

from __future__ import annotations

import math
from enum import IntEnum
from typing import Any

import numpy as np

from sim_bridge.physics import _llfc_layout
from sim_bridge.physics._jit import PARALLEL_MIN_BATCH, batch_drivers
from sim_bridge.physics._llfc_kernel import (
    FLAG_BAD_INPUT,
    FLAG_LEAN_LIMITED,
    FLAG_LIMIT_PITCH,
    FLAG_LIMIT_ROLL,
    FLAG_LIMIT_THR_LOWER,
    FLAG_LIMIT_THR_UPPER,
    FLAG_LIMIT_YAW,
    llfc_step_t,
)
from sim_bridge.physics._llfc_mixer import actuator_to_thrust_t, thrust_to_actuator_t
from sim_bridge.physics._llfc_params import (
    ARDUPILOT_PARAM_NAMES,
    LLFCParams,
    params_from_ardupilot,
    params_to_ardupilot,
)
from sim_bridge.physics.quat import from_euler_t

__all__ = [
    "ARDUPILOT_PARAM_NAMES",
    "FLAG_BAD_INPUT",
    "FLAG_LEAN_LIMITED",
    "FLAG_LIMIT_PITCH",
    "FLAG_LIMIT_ROLL",
    "FLAG_LIMIT_THR_LOWER",
    "FLAG_LIMIT_THR_UPPER",
    "FLAG_LIMIT_YAW",
    "LLFC_STATE_SIZE",
    "LLFCMode",
    "LLFCParams",
    "hover_throttle_from_pwm",
    "llfc_initial_state",
    "llfc_step_batch",
    "llfc_step_t",
    "params_from_ardupilot",
    "params_to_ardupilot",
    "throttle_to_pwm",
]

LLFC_STATE_SIZE: int = _llfc_layout.STATE_SIZE
"""Length of the per-trajectory LLFC state row."""


class LLFCMode(IntEnum):
    """Flight mode of the low-level controller (see the module docstring)."""

    DISARMED = 0
    SPIN_ARMED = 1
    VELOCITY = 2
    POSITION = 3
    HOLD = 4
    LAND = 5


def hover_throttle_from_pwm(params: LLFCParams, pwm_us: float) -> float:
    """MOT_THST_HOVER that makes the mixer output ``pwm_us`` on every motor at zero
    roll/pitch/yaw (the vehicle's trim), inverting the thrust linearisation."""
    act = (float(pwm_us) - params.mot_pwm_min_us) / (params.mot_pwm_max_us - params.mot_pwm_min_us)
    t = float(actuator_to_thrust_t(act, params.mot_thst_expo, params.mot_spin_min,
                                   params.mot_spin_max))
    return min(max(t, 1e-3), 1.0 - 1e-3)


def throttle_to_pwm(params: LLFCParams, thrust: np.ndarray | float) -> np.ndarray:
    """Normalised motor thrust (0..1) → PWM µs through the linearisation (numpy helper)."""
    t = np.atleast_1d(np.asarray(thrust, dtype=np.float64))
    out = np.empty_like(t)
    flat_in, flat_out = t.ravel(), out.ravel()
    span = params.mot_pwm_max_us - params.mot_pwm_min_us
    for k in range(flat_in.size):
        flat_out[k] = params.mot_pwm_min_us + span * thrust_to_actuator_t(
            flat_in[k], params.mot_thst_expo, params.mot_spin_min, params.mot_spin_max)
    return out


def llfc_initial_state(params: LLFCParams, pos_ned_m: np.ndarray, yaw_rad: np.ndarray
                       ) -> np.ndarray:
    """(N, LLFC_STATE_SIZE) states: targets at ``pos_ned_m`` (N, 3), level attitude target at
    ``yaw_rad`` (N,), integrators zero, throttle at ``mot_thst_hover`` (airborne trim); the
    first tick of a flying mode captures the measured position and velocity."""
    L = _llfc_layout
    pos = np.atleast_2d(np.asarray(pos_ned_m, dtype=np.float64))
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"pos_ned_m must have shape (N, 3), got {pos.shape}")
    n = pos.shape[0]
    yaw = np.broadcast_to(np.asarray(yaw_rad, dtype=np.float64), (n,))
    s = np.zeros((n, LLFC_STATE_SIZE))
    s[:, L.POS_TARGET_N] = pos[:, 0]
    s[:, L.POS_TARGET_E] = pos[:, 1]
    s[:, L.POS_TARGET_U] = -pos[:, 2]
    for i in range(n):
        s[i, L.ATT_TARGET_W:L.ATT_TARGET_Z + 1] = from_euler_t(0.0, 0.0, float(yaw[i]))
    s[:, L.THROTTLE_IN] = params.mot_thst_hover
    s[:, L.THROTTLE_FILT] = params.mot_thst_hover
    s[:, L.ALTHOLD_LEAN_MAX] = 0.5 * math.pi
    s[:, L.LAST_MODE] = -1.0
    s[:, L.RESET_POS] = 1.0
    s[:, L.RESET_RATE] = 1.0
    s[:, L.HOLD_POS_N:L.HOLD_POS_D + 1] = pos
    return s


def _llfc_batch(lo, hi, P, s, mode, vel_cmd, yaw_rate_cmd, pos_cmd, pos, vel, q, gyro,
                accel, dt_s, out_pwm, out_diag):
    for i in range(lo, hi):
        r_t, p_t, thr, flags = llfc_step_t(
            P, s[i], mode[i], vel_cmd[i, 0], vel_cmd[i, 1], vel_cmd[i, 2], yaw_rate_cmd[i],
            pos_cmd[i, 0], pos_cmd[i, 1], pos_cmd[i, 2], pos[i, 0], pos[i, 1], pos[i, 2],
            vel[i, 0], vel[i, 1], vel[i, 2], q[i, 0], q[i, 1], q[i, 2], q[i, 3],
            gyro[i, 0], gyro[i, 1], gyro[i, 2], accel[i, 0], accel[i, 1], accel[i, 2], dt_s,
            out_pwm[i])
        out_diag[i, 0] = r_t
        out_diag[i, 1] = p_t
        out_diag[i, 2] = thr
        out_diag[i, 3] = flags


_batch_serial, _batch_parallel = batch_drivers(_llfc_batch)


def llfc_step_batch(params: LLFCParams, state: np.ndarray, mode: np.ndarray,
                    vel_cmd_ned_m_s: np.ndarray, yaw_rate_cmd_rad_s: np.ndarray,
                    pos_cmd_ned_m: np.ndarray, pos_ned_m: np.ndarray, vel_ned_m_s: np.ndarray,
                    q_ned_frd: np.ndarray, gyro_frd_rad_s: np.ndarray,
                    accel_ned_m_s2: np.ndarray, dt_s: float
                    ) -> tuple[np.ndarray, np.ndarray]:
    """``llfc_step_t`` over a batch; ``state`` (N, LLFC_STATE_SIZE) is updated in place.

    Returns:
        (pwm_us (N, 8), diag (N, 4) = roll target rad, pitch target rad, collective, flags).
    """
    n = state.shape[0]

    def arr(a: Any, shape: tuple[int, ...], dtype: Any = np.float64) -> np.ndarray:
        return np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype=dtype), shape))

    pwm = np.empty((n, 8))
    diag = np.empty((n, 4))
    driver = _batch_parallel if n >= PARALLEL_MIN_BATCH else _batch_serial
    driver(n, params, state, arr(mode, (n,), np.int64), arr(vel_cmd_ned_m_s, (n, 3)),
           arr(yaw_rate_cmd_rad_s, (n,)), arr(pos_cmd_ned_m, (n, 3)), arr(pos_ned_m, (n, 3)),
           arr(vel_ned_m_s, (n, 3)), arr(q_ned_frd, (n, 4)), arr(gyro_frd_rad_s, (n, 3)),
           arr(accel_ned_m_s2, (n, 3)), float(dt_s), pwm, diag)
    return pwm, diag
