"""LLFC parameters: ArduPilot Copter's names (lower-case, SI where the suffix says so),
their validation, and the mapping to ArduPilot's own names and units (for the MAVLink
parameter protocol). Re-exported by ``sim_bridge.physics.llfc``."""

from __future__ import annotations

import math
from collections.abc import Iterable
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
    Defaults are tuned for the 20 kg coaxial X8 of DESIGN.md (inertia 3.52/3.31/3.84 kg·m²,
    pairs at ±0.47 m, τ_motor 0.07 s), starting from PHYSICS.md 3.9 (Callisto, Mission
    Planner 30 in) and checked in closed loop with ``sim_bridge.physics.vehicle``. Linear
    design (roll, from the mixer and the plant: 21 rad/s² per unit roll output at hover):
    rate loop crossover 10.6 rad/s, phase margin 75°, gain margin 23 dB; attitude loop
    crossover 5.7 rad/s, PM 57°, GM 15 dB (still PM ≥ 44° for ±60 % plant gain or
    τ_motor 0.1 s); velocity loop crossover 2.1 rad/s, PM 80°; position loop 1 rad/s, PM 60°.

    Attributes:
        psc_posxy_p: PSC_POSXY_P, 1/s — 1.0 (ArduPilot).
        psc_velxy_p, psc_velxy_i, psc_velxy_d, psc_velxy_ff: PSC_VELXY_P/I/D/FF (1/s, 1/s²,
            -, 1/s) — ArduPilot's 2.0 / 1.0 / 0.5 / 0: with the attitude loop below they give
            the margins above, so nothing had to be detuned.
        psc_velxy_imax_m_s2: PSC_VELXY_IMAX, m/s² — 10 (1000 cm/s²).
        psc_velxy_flte_hz, psc_velxy_fltd_hz: PSC_VELXY_FLTE/FLTD, Hz — 5 / 5.
        wpnav_speed_m_s, wpnav_accel_m_s2: WPNAV_SPEED / WPNAV_ACCEL — 10 m/s, 2.5 m/s²: the
            shaper's limits in GUIDED and the position-correction limits.
        psc_jerk_xy_m_s3: PSC_JERK_XY — 5 m/s³; further capped by 0.5·sqrt(accel·snap) with
            snap = ATC_ACCEL_R/P_MAX·g (5.2 m/s³ with the defaults) and ATC_RATE_R/P_MAX·g.
        angle_max_rad: ANGLE_MAX (= PSC_ANGLE_MAX) — 30°, in (0, 80°); limits the commanded
            lean (the horizontal acceleration target is length-limited to g·tan).
        psc_posz_p, psc_velz_p: PSC_POSZ_P, PSC_VELZ_P, 1/s — 1.0 / 5.0 (ArduPilot; the
            Callisto 0.5 / 2.5 halves the altitude stiffness in gusts for nothing).
        psc_velz_i, psc_velz_d, psc_velz_imax_m_s2, psc_velz_flte_hz, psc_velz_fltd_hz:
            PSC_VELZ_I/D/IMAX/FLTE/FLTD — 0 / 0 / 10 m/s² / 5 Hz / 5 Hz.
        psc_accz_p, psc_accz_i, psc_accz_d: PSC_ACCZ_P/I/D in ArduPilot's unit (0.001
            throttle per cm/s², i.e. 0.1 throttle per m/s² per unit gain) — 0.5 / 1.0 / 0:
            ArduPilot's defaults, which are also Mission Planner's rule P = MOT_THST_HOVER,
            I = 2 P for this vehicle's hover throttle (≈ 0.48).
        psc_accz_imax: PSC_ACCZ_IMAX as a throttle fraction (800 → 0.8); raised to
            mot_thst_hover at run time as ArduPilot does.
        psc_accz_fltt_hz, psc_accz_flte_hz, psc_accz_fltd_hz: PSC_ACCZ_FLTT/FLTE/FLTD, Hz —
            0 / 10 / 0 (Mission Planner's 10 Hz for 30 in props).
        wpnav_speed_up_m_s, wpnav_speed_dn_m_s, wpnav_accel_z_m_s2: WPNAV_SPEED_UP/DN,
            WPNAV_ACCEL_Z — 2.5 m/s, 1.5 m/s, 1 m/s². psc_jerk_z_m_s3: PSC_JERK_Z — 5 m/s³.
        land_speed_m_s: LAND_SPEED — 0.5 m/s.
        throttle_cutoff_hz: POSCONTROL_THROTTLE_CUTOFF_FREQ_HZ, the motors' collective
            filter — 2 Hz (a compile-time constant in ArduPilot; no MAVLink name).
        atc_input_tc_s: ATC_INPUT_TC — 0.2 s (between ArduPilot's 0.15 and Callisto's 0.25:
            0.15 made the velocity step slower, 0.3 overshoots 6 %).
        atc_ang_rll_p, atc_ang_pit_p, atc_ang_yaw_p: ATC_ANG_*_P, 1/s — 6 / 6 / 4.5 (Callisto
            7 leaves PM 27° with the motor lag; ArduPilot's yaw 4.5).
        atc_accel_r_max_rad_s2, atc_accel_p_max_rad_s2, atc_accel_y_max_rad_s2:
            ATC_ACCEL_R/P/Y_MAX — 250 / 250 / 60 °/s² (between Mission Planner's 218 and
            Callisto's 300; yaw as Callisto); must be > 0.
        atc_rate_r_max_rad_s, atc_rate_p_max_rad_s, atc_rate_y_max_rad_s: ATC_RATE_*_MAX —
            0 (no limit).
        atc_slew_yaw_rad_s: ATC_SLEW_YAW — 30 °/s (Callisto), caps the yaw-rate command.
        atc_ang_lim_tc_s: ATC_ANG_LIM_TC — 1 s. thr_mix_max: ATC_THR_MIX_MAX — 0.5.
        atc_rat_rll_*/atc_rat_pit_* (p, i, d, ff, imax, fltt_hz, flte_hz, fltd_hz):
            ATC_RAT_RLL/PIT_* — 0.5, 0.25, 0.03, 0, 0.5, 10 Hz, 0, 10 Hz. P above Callisto's
            0.455 and a D eight times larger buy the phase the 0.07 s motor lag takes; I = P/2
            (I = P overshoots 25 % after a rate disturbance, 16 % here).
        atc_rat_yaw_* (same fields): ATC_RAT_YAW_* — 1.0, 0.1, 0, 0, 0.5, 10 Hz, 2.5 Hz, 0.
            Large for ArduPilot because the coaxial yaw authority is weak (1.5 rad/s² per
            unit output, sustained; the rotor spin-up reaction adds a lead); a 0.3 rad/s
            step reaches 90 % in 0.4 s with 6 % overshoot.
        ins_gyro_filter_hz, ins_accel_filter_hz: INS_GYRO_FILTER / INS_ACCEL_FILTER — 20 / 10
            Hz (Mission Planner for 30 in props); applied here to the gyro and acceleration
            the vehicle passes.
        mot_thst_expo: MOT_THST_EXPO in [−1, 1] — 0.65, the plant's (CONTRACT.md).
        mot_spin_arm, mot_spin_min, mot_spin_max: MOT_SPIN_ARM/MIN/MAX — 0.10 / 0.15 / 0.95
            (ArduPilot) as fractions of the PWM range; spin_arm <= spin_min < spin_max <= 1.
            (With 0 / 1 the linearisation is the plant's exact inverse.)
        mot_pwm_min_us, mot_pwm_max_us: MOT_PWM_MIN/MAX — 1200 / 1700 µs (DESIGN.md).
        mot_thst_hover: MOT_THST_HOVER in (0, 1) — 0.35 (ArduPilot); ``SimParams`` replaces
            it by the plant's trim (``hover_throttle_from_pwm``), as MOT_HOVER_LEARN would.
        mot_yaw_headroom: MOT_YAW_HEADROOM as a fraction (200 → 0.2) — 0.2, in [0, 0.5].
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

    # mypy's synthesized NamedTuple._make admits no override (see cable.CableParams._make)
    @classmethod
    def _make(cls, iterable: Iterable[Any]) -> LLFCParams:  # type: ignore[override]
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
