"""LLFC parameters: ArduPilot Copter's names (lower-case, SI where the suffix says so),
their validation, and the mapping to ArduPilot's own names and units (for the MAVLink
parameter protocol). Re-exported by ``sim_bridge.physics.llfc``."""

from __future__ import annotations

import math
from typing import Any, NamedTuple

from sim_bridge.physics import _validate
from sim_bridge.physics.errors import ParameterError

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
