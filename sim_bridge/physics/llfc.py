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
"""

from __future__ import annotations

import math
from enum import IntEnum
from typing import Any, NamedTuple

import numba
import numpy as np

from sim_bridge.physics import _llfc_layout, _validate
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
from sim_bridge.physics.errors import ParameterError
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


_DEG = math.pi / 180.0


class _LLFCFields(NamedTuple):
    # horizontal position controller and shaper (AC_PosControl NE, AC_WPNav limits)
    psc_posxy_p: float = 1.0
    psc_velxy_p: float = 2.0
    psc_velxy_i: float = 1.0
    psc_velxy_d: float = 0.5
    psc_velxy_ff: float = 0.0
    psc_velxy_imax_m_s2: float = 10.0
    psc_velxy_flte_hz: float = 5.0
    psc_velxy_fltd_hz: float = 5.0
    wpnav_speed_m_s: float = 10.0
    wpnav_accel_m_s2: float = 2.5
    psc_jerk_xy_m_s3: float = 5.0
    angle_max_rad: float = 30.0 * _DEG
    # vertical (AC_PosControl U)
    psc_posz_p: float = 1.0
    psc_velz_p: float = 5.0
    psc_velz_i: float = 0.0
    psc_velz_d: float = 0.0
    psc_velz_imax_m_s2: float = 10.0
    psc_velz_flte_hz: float = 5.0
    psc_velz_fltd_hz: float = 5.0
    psc_accz_p: float = 0.5
    psc_accz_i: float = 1.0
    psc_accz_d: float = 0.0
    psc_accz_imax: float = 0.8
    psc_accz_fltt_hz: float = 0.0
    psc_accz_flte_hz: float = 10.0
    psc_accz_fltd_hz: float = 0.0
    wpnav_speed_up_m_s: float = 2.5
    wpnav_speed_dn_m_s: float = 1.5
    wpnav_accel_z_m_s2: float = 1.0
    psc_jerk_z_m_s3: float = 5.0
    land_speed_m_s: float = 0.5
    throttle_cutoff_hz: float = 2.0
    # attitude controller (AC_AttitudeControl)
    atc_input_tc_s: float = 0.2
    atc_ang_rll_p: float = 6.0
    atc_ang_pit_p: float = 6.0
    atc_ang_yaw_p: float = 4.5
    atc_accel_r_max_rad_s2: float = 250.0 * _DEG
    atc_accel_p_max_rad_s2: float = 250.0 * _DEG
    atc_accel_y_max_rad_s2: float = 60.0 * _DEG
    atc_rate_r_max_rad_s: float = 0.0
    atc_rate_p_max_rad_s: float = 0.0
    atc_rate_y_max_rad_s: float = 0.0
    atc_slew_yaw_rad_s: float = 30.0 * _DEG
    atc_ang_lim_tc_s: float = 1.0
    thr_mix_max: float = 0.5
    # rate PIDs (AC_AttitudeControl_Multi)
    atc_rat_rll_p: float = 0.5
    atc_rat_rll_i: float = 0.25
    atc_rat_rll_d: float = 0.03
    atc_rat_rll_ff: float = 0.0
    atc_rat_rll_imax: float = 0.5
    atc_rat_rll_fltt_hz: float = 10.0
    atc_rat_rll_flte_hz: float = 0.0
    atc_rat_rll_fltd_hz: float = 10.0
    atc_rat_pit_p: float = 0.5
    atc_rat_pit_i: float = 0.25
    atc_rat_pit_d: float = 0.03
    atc_rat_pit_ff: float = 0.0
    atc_rat_pit_imax: float = 0.5
    atc_rat_pit_fltt_hz: float = 10.0
    atc_rat_pit_flte_hz: float = 0.0
    atc_rat_pit_fltd_hz: float = 10.0
    atc_rat_yaw_p: float = 1.0
    atc_rat_yaw_i: float = 0.1
    atc_rat_yaw_d: float = 0.0
    atc_rat_yaw_ff: float = 0.0
    atc_rat_yaw_imax: float = 0.5
    atc_rat_yaw_fltt_hz: float = 10.0
    atc_rat_yaw_flte_hz: float = 2.5
    atc_rat_yaw_fltd_hz: float = 0.0
    # sensors
    ins_gyro_filter_hz: float = 20.0
    ins_accel_filter_hz: float = 10.0
    # motors (AP_MotorsMulticopter, AP_MotorsMatrix, thrust linearisation)
    mot_thst_expo: float = 0.65
    mot_spin_arm: float = 0.10
    mot_spin_min: float = 0.15
    mot_spin_max: float = 0.95
    mot_pwm_min_us: float = 1200.0
    mot_pwm_max_us: float = 1700.0
    mot_thst_hover: float = 0.35
    mot_yaw_headroom: float = 0.2


_NON_NEGATIVE = {
    f for f in _LLFCFields._fields
    if f.endswith(("_p", "_i", "_d", "_ff", "_imax", "_imax_m_s2", "_hz", "_rad_s", "_tc_s"))
} | {"thr_mix_max"}
_POSITIVE = {
    "wpnav_speed_m_s", "wpnav_accel_m_s2", "psc_jerk_xy_m_s3", "wpnav_speed_up_m_s",
    "wpnav_speed_dn_m_s", "wpnav_accel_z_m_s2", "psc_jerk_z_m_s3", "land_speed_m_s",
    "atc_accel_r_max_rad_s2", "atc_accel_p_max_rad_s2", "atc_accel_y_max_rad_s2",
    "atc_slew_yaw_rad_s", "atc_ang_lim_tc_s", "mot_pwm_min_us", "mot_pwm_max_us",
}


class LLFCParams(_LLFCFields):
    """ArduPilot Copter parameters of the emulated controller (lower-case names; the unit
    suffix says where a value is SI instead of ArduPilot's own unit).

    ``ARDUPILOT_PARAM_NAMES`` maps each ArduPilot name (and its unit scale) onto a field.
    Defaults are tuned for the 20 kg coaxial X8 (PHYSICS.md 3.9 start points: Callisto and
    the Mission Planner 30 in initial parameters; ArduPilot defaults where those are silent).

    Attributes:
        psc_posxy_p: PSC_POSXY_P, horizontal position gain, 1/s (ArduPilot 1.0).
        psc_velxy_p, psc_velxy_i, psc_velxy_d, psc_velxy_ff: PSC_VELXY_* velocity PID, 1/s,
            1/s², -, - (ArduPilot 2.0 / 1.0 / 0.5 / 0; lowered for the slower attitude loop).
        psc_velxy_imax_m_s2: PSC_VELXY_IMAX, m/s² (1000 cm/s²).
        psc_velxy_flte_hz, psc_velxy_fltd_hz: PSC_VELXY_FLTE/FLTD, Hz (5).
        wpnav_speed_m_s, wpnav_accel_m_s2: WPNAV_SPEED / WPNAV_ACCEL, m/s, m/s² (10, 2.5):
            shaper limits and position-correction limits.
        psc_jerk_xy_m_s3: PSC_JERK_XY, m/s³ (5), further capped by the attitude limits.
        angle_max_rad: ANGLE_MAX (= PSC_ANGLE_MAX), lean limit, rad (30°), in (0, 80°).
        psc_posz_p: PSC_POSZ_P, 1/s. psc_velz_p/i/d: PSC_VELZ_*, psc_velz_imax_m_s2 (10),
            psc_velz_flte_hz/fltd_hz (5 Hz).
        psc_accz_p, psc_accz_i, psc_accz_d: PSC_ACCZ_* in ArduPilot's unit (0.001 throttle
            per cm/s², i.e. 0.1 throttle per m/s² per unit gain); Mission Planner advises
            P = MOT_THST_HOVER, I = 2 P.
        psc_accz_imax: PSC_ACCZ_IMAX as a throttle fraction (800 → 0.8), raised to
            mot_thst_hover at run time as ArduPilot does.
        psc_accz_fltt_hz, psc_accz_flte_hz, psc_accz_fltd_hz: PSC_ACCZ filters, Hz.
        wpnav_speed_up_m_s, wpnav_speed_dn_m_s, wpnav_accel_z_m_s2: WPNAV_SPEED_UP/DN (2.5,
            1.5 m/s), WPNAV_ACCEL_Z (1 m/s²). psc_jerk_z_m_s3: PSC_JERK_Z (5 m/s³).
        land_speed_m_s: LAND_SPEED, final descent speed, m/s (0.5).
        throttle_cutoff_hz: POSCONTROL_THROTTLE_CUTOFF_FREQ_HZ, the motors' collective
            filter, Hz (2; a compile-time constant in ArduPilot).
        atc_input_tc_s: ATC_INPUT_TC, s. atc_ang_rll_p/pit_p/yaw_p: ATC_ANG_*_P, 1/s.
        atc_accel_r/p/y_max_rad_s2: ATC_ACCEL_R/P/Y_MAX, rad/s² (> 0).
        atc_rate_r/p/y_max_rad_s: ATC_RATE_R/P/Y_MAX, rad/s (0 = no limit).
        atc_slew_yaw_rad_s: ATC_SLEW_YAW, rad/s (Callisto 30°/s).
        atc_ang_lim_tc_s: ATC_ANG_LIM_TC, s (1). thr_mix_max: ATC_THR_MIX_MAX (0.5).
        atc_rat_{rll,pit,yaw}_{p,i,d,ff,imax}: ATC_RAT_*_P/I/D/FF/IMAX (normalised output
            per rad/s). atc_rat_*_fltt_hz / flte_hz / fltd_hz: target, error and
            derivative filters, Hz (0 = off).
        ins_gyro_filter_hz, ins_accel_filter_hz: INS_GYRO_FILTER (20), INS_ACCEL_FILTER
            (10, Mission Planner for 30 in props), Hz.
        mot_thst_expo: MOT_THST_EXPO in [−1, 1] (0.65 = the plant's, CONTRACT.md).
        mot_spin_arm, mot_spin_min, mot_spin_max: MOT_SPIN_* (0.10, 0.15, 0.95), fractions
            of the PWM range; spin_arm <= spin_min < spin_max <= 1.
        mot_pwm_min_us, mot_pwm_max_us: MOT_PWM_MIN/MAX, µs (1200 / 1700, DESIGN.md).
        mot_thst_hover: MOT_THST_HOVER, hover throttle in (0, 1); the vehicle sets it from
            its trim (``hover_throttle_from_pwm``).
        mot_yaw_headroom: MOT_YAW_HEADROOM as a fraction (200 → 0.2), in [0, 0.5].
    """

    __slots__ = ()

    def __new__(cls, *args: Any, **kwargs: Any) -> LLFCParams:
        raw = _LLFCFields(*args, **kwargs)
        values = {}
        for name, value in zip(raw._fields, raw, strict=True):
            if name in _POSITIVE:
                values[name] = _validate.positive(name, value)
            elif name in _NON_NEGATIVE:
                values[name] = _validate.non_negative(name, value)
            else:
                values[name] = _validate.finite(name, value)
        v = values
        if not 0.0 < v["angle_max_rad"] < 80.0 * _DEG:
            raise ParameterError(
                f"angle_max_rad must be within (0, 80°), got {v['angle_max_rad']!r}")
        _validate.in_range("mot_thst_expo", v["mot_thst_expo"], -1.0, 1.0)
        _validate.in_range("mot_yaw_headroom", v["mot_yaw_headroom"], 0.0, 0.5)
        if not 0.0 < v["mot_thst_hover"] < 1.0:
            raise ParameterError(
                f"mot_thst_hover must be within (0, 1), got {v['mot_thst_hover']!r}")
        if not 0.0 <= v["mot_spin_arm"] <= v["mot_spin_min"] < v["mot_spin_max"] <= 1.0:
            raise ParameterError(
                "need 0 <= mot_spin_arm <= mot_spin_min < mot_spin_max <= 1, got "
                f"{v['mot_spin_arm']!r}, {v['mot_spin_min']!r}, {v['mot_spin_max']!r}")
        if not v["mot_pwm_min_us"] < v["mot_pwm_max_us"]:
            raise ParameterError("mot_pwm_min_us must be below mot_pwm_max_us")
        return super().__new__(cls, **values)

    def _replace(self, **kwargs: Any) -> LLFCParams:  # re-validate (namedtuple's skips __new__)
        return type(self)(**{**self._asdict(), **kwargs})

    @classmethod
    def _make(cls, iterable: Any) -> LLFCParams:
        return cls(*iterable)


_CDEG = math.pi / 18000.0
ARDUPILOT_PARAM_NAMES: dict[str, tuple[str, float]] = {
    "PSC_POSXY_P": ("psc_posxy_p", 1.0),
    "PSC_VELXY_P": ("psc_velxy_p", 1.0),
    "PSC_VELXY_I": ("psc_velxy_i", 1.0),
    "PSC_VELXY_D": ("psc_velxy_d", 1.0),
    "PSC_VELXY_FF": ("psc_velxy_ff", 1.0),
    "PSC_VELXY_IMAX": ("psc_velxy_imax_m_s2", 0.01),
    "PSC_VELXY_FLTE": ("psc_velxy_flte_hz", 1.0),
    "PSC_VELXY_FLTD": ("psc_velxy_fltd_hz", 1.0),
    "WPNAV_SPEED": ("wpnav_speed_m_s", 0.01),
    "WPNAV_ACCEL": ("wpnav_accel_m_s2", 0.01),
    "PSC_JERK_XY": ("psc_jerk_xy_m_s3", 1.0),
    "ANGLE_MAX": ("angle_max_rad", _CDEG),
    "PSC_POSZ_P": ("psc_posz_p", 1.0),
    "PSC_VELZ_P": ("psc_velz_p", 1.0),
    "PSC_VELZ_I": ("psc_velz_i", 1.0),
    "PSC_VELZ_D": ("psc_velz_d", 1.0),
    "PSC_VELZ_IMAX": ("psc_velz_imax_m_s2", 0.01),
    "PSC_VELZ_FLTE": ("psc_velz_flte_hz", 1.0),
    "PSC_VELZ_FLTD": ("psc_velz_fltd_hz", 1.0),
    "PSC_ACCZ_P": ("psc_accz_p", 1.0),
    "PSC_ACCZ_I": ("psc_accz_i", 1.0),
    "PSC_ACCZ_D": ("psc_accz_d", 1.0),
    "PSC_ACCZ_IMAX": ("psc_accz_imax", 0.001),
    "PSC_ACCZ_FLTT": ("psc_accz_fltt_hz", 1.0),
    "PSC_ACCZ_FLTE": ("psc_accz_flte_hz", 1.0),
    "PSC_ACCZ_FLTD": ("psc_accz_fltd_hz", 1.0),
    "WPNAV_SPEED_UP": ("wpnav_speed_up_m_s", 0.01),
    "WPNAV_SPEED_DN": ("wpnav_speed_dn_m_s", 0.01),
    "WPNAV_ACCEL_Z": ("wpnav_accel_z_m_s2", 0.01),
    "PSC_JERK_Z": ("psc_jerk_z_m_s3", 1.0),
    "LAND_SPEED": ("land_speed_m_s", 0.01),
    "ATC_INPUT_TC": ("atc_input_tc_s", 1.0),
    "ATC_ANG_RLL_P": ("atc_ang_rll_p", 1.0),
    "ATC_ANG_PIT_P": ("atc_ang_pit_p", 1.0),
    "ATC_ANG_YAW_P": ("atc_ang_yaw_p", 1.0),
    "ATC_ACCEL_R_MAX": ("atc_accel_r_max_rad_s2", _CDEG),
    "ATC_ACCEL_P_MAX": ("atc_accel_p_max_rad_s2", _CDEG),
    "ATC_ACCEL_Y_MAX": ("atc_accel_y_max_rad_s2", _CDEG),
    "ATC_RATE_R_MAX": ("atc_rate_r_max_rad_s", _DEG),
    "ATC_RATE_P_MAX": ("atc_rate_p_max_rad_s", _DEG),
    "ATC_RATE_Y_MAX": ("atc_rate_y_max_rad_s", _DEG),
    "ATC_SLEW_YAW": ("atc_slew_yaw_rad_s", _CDEG),
    "ATC_ANG_LIM_TC": ("atc_ang_lim_tc_s", 1.0),
    "ATC_THR_MIX_MAX": ("thr_mix_max", 1.0),
    **{
        f"ATC_RAT_{ax.upper()}_{term.upper()}": (f"atc_rat_{ax}_{field}", 1.0)
        for ax in ("rll", "pit", "yaw")
        for term, field in (("p", "p"), ("i", "i"), ("d", "d"), ("ff", "ff"),
                            ("imax", "imax"), ("fltt", "fltt_hz"), ("flte", "flte_hz"),
                            ("fltd", "fltd_hz"))
    },
    "INS_GYRO_FILTER": ("ins_gyro_filter_hz", 1.0),
    "INS_ACCEL_FILTER": ("ins_accel_filter_hz", 1.0),
    "MOT_THST_EXPO": ("mot_thst_expo", 1.0),
    "MOT_SPIN_ARM": ("mot_spin_arm", 1.0),
    "MOT_SPIN_MIN": ("mot_spin_min", 1.0),
    "MOT_SPIN_MAX": ("mot_spin_max", 1.0),
    "MOT_PWM_MIN": ("mot_pwm_min_us", 1.0),
    "MOT_PWM_MAX": ("mot_pwm_max_us", 1.0),
    "MOT_THST_HOVER": ("mot_thst_hover", 1.0),
    "MOT_YAW_HEADROOM": ("mot_yaw_headroom", 0.001),
}
"""ArduPilot parameter name → (LLFCParams field, scale): field value = ArduPilot value × scale
(cm → m, cdeg → rad, deg → rad, ‰ → fraction)."""


def params_from_ardupilot(base: LLFCParams, values: dict[str, float]) -> LLFCParams:
    """``base`` with ArduPilot-named, ArduPilot-unit ``values`` applied (validated).

    Raises:
        KeyError: an unknown parameter name.
        ParameterError: a value out of its domain.
    """
    updates = {}
    for name, value in values.items():
        field, scale = ARDUPILOT_PARAM_NAMES[name.upper()]
        updates[field] = float(value) * scale
    return base._replace(**updates)


def params_to_ardupilot(params: LLFCParams) -> dict[str, float]:
    """Every mapped parameter of ``params`` in ArduPilot's name and unit."""
    return {name: float(getattr(params, field)) / scale
            for name, (field, scale) in ARDUPILOT_PARAM_NAMES.items()}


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


def _llfc_batch(P, s, mode, vel_cmd, yaw_rate_cmd, pos_cmd, pos, vel, q, gyro, accel,
                dt_s, out_pwm, out_diag):
    n = s.shape[0]
    for i in numba.prange(n):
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
    driver(params, state, arr(mode, (n,), np.int64), arr(vel_cmd_ned_m_s, (n, 3)),
           arr(yaw_rate_cmd_rad_s, (n,)), arr(pos_cmd_ned_m, (n, 3)), arr(pos_ned_m, (n, 3)),
           arr(vel_ned_m_s, (n, 3)), arr(q_ned_frd, (n, 4)), arr(gyro_frd_rad_s, (n, 3)),
           arr(accel_ned_m_s2, (n, 3)), float(dt_s), pwm, diag)
    return pwm, diag
