"""Copter flight logic of the fake FCU, without physics (snapshots are made up)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from sim_bridge.fcu.autopilot import Autopilot, MavResult
from sim_bridge.fcu.guided import GuidedTarget, TargetKind
from sim_bridge.fcu.modes import CopterMode
from sim_bridge.fcu.params import ParamStore, copter_param_specs
from sim_bridge.fcu.state import DemandKind, VehicleSnapshot, resting_snapshot


def snap(t: float, **kw: object) -> VehicleSnapshot:
    return dataclasses.replace(resting_snapshot(t), **kw)


def booted(mode: CopterMode = CopterMode.STABILIZE) -> Autopilot:
    ap = Autopilot(ParamStore(copter_param_specs()), boot_mode=mode)
    ap.update(snap(0.0))
    ap.update(snap(3.0))  # GPS locked (SIM_GPS_LOCKTIME 2 s)
    assert ap.gps_locked
    ap.outbox.clear()
    return ap


def texts(ap: Autopilot) -> list[str]:
    return [t for _, t in ap.outbox]


def test_prearm_needs_position_for_guided() -> None:
    """Before the GPS fix, arming in GUIDED is refused with ArduPilot's reason."""
    ap = Autopilot(ParamStore(copter_param_specs()), boot_mode=CopterMode.GUIDED)
    assert ap.request_arm(snap(0.5)) == MavResult.FAILED
    assert "PreArm: Need Position Estimate" in texts(ap)
    assert not ap.armed


@pytest.mark.parametrize("mode", [CopterMode.LAND, CopterMode.RTL, CopterMode.BRAKE])
def test_mode_not_armable(mode: CopterMode) -> None:
    """LAND, RTL and BRAKE do not allow arming, even forced."""
    ap = booted()
    assert ap.request_mode(mode, snap(3.0))
    assert ap.request_arm(snap(3.0), force=True) == MavResult.FAILED
    assert "Arm: Mode not armable" in texts(ap)


def test_throttle_too_high_refuses_pilot_mode_arming() -> None:
    """In STABILIZE the throttle stick must be down; GUIDED from the GCS ignores it."""
    ap = booted()
    ap.rc.set_override(3, 1600, 3.0)
    assert ap.request_arm(snap(3.0)) == MavResult.FAILED
    assert "Arm: Throttle too high" in texts(ap)
    assert ap.request_mode(CopterMode.GUIDED, snap(3.0))
    assert ap.request_arm(snap(3.0)) == MavResult.ACCEPTED


def test_arming_check_zero_and_force_skip_prearm() -> None:
    """ARMING_CHECK=0 or the 21196 force skip the pre-arm checks."""
    ap = Autopilot(ParamStore(copter_param_specs()), boot_mode=CopterMode.GUIDED)
    assert ap.request_arm(snap(0.1), force=True) == MavResult.ACCEPTED
    ap2 = Autopilot(ParamStore(copter_param_specs(), {"ARMING_CHECK": 0}),
                    boot_mode=CopterMode.GUIDED)
    assert ap2.request_arm(snap(0.1)) == MavResult.ACCEPTED


def test_unknown_mode_refused() -> None:
    """A mode number Copter does not have is refused with 'No such mode'."""
    ap = booted()
    assert not ap.request_mode(15, snap(3.0))
    assert "No such mode 15" in texts(ap)
    assert ap.mode is CopterMode.STABILIZE


def test_refuse_mode_fault_injection() -> None:
    """``--refuse-mode GUIDED``: a MAVLink request for GUIDED is refused with a STATUSTEXT
    reason (the mode stays); other modes and the pilot's RC switch still work."""
    ap = Autopilot(ParamStore(copter_param_specs()), boot_mode=CopterMode.LOITER,
                   refuse_modes=frozenset({CopterMode.GUIDED}))
    ap.update(snap(0.0))
    ap.update(snap(3.0))
    assert not ap.request_mode(CopterMode.GUIDED, snap(3.0))
    assert ap.mode is CopterMode.LOITER
    assert "Mode change to GUIDED failed: fault injection" in texts(ap)
    assert ap.request_mode(CopterMode.BRAKE, snap(3.1))
    assert ap.request_mode(CopterMode.GUIDED, snap(3.2), reason="rc")
    assert ap.mode is CopterMode.GUIDED


def test_disarm_refused_in_flight_unless_forced() -> None:
    """The GCS cannot disarm a flying vehicle without the force magic."""
    ap = booted(CopterMode.GUIDED)
    ap.request_arm(snap(3.0))
    assert ap.request_takeoff(5.0, snap(3.0)) == MavResult.ACCEPTED
    assert ap.request_disarm(snap(3.1)) == MavResult.FAILED
    assert ap.armed
    assert ap.request_disarm(snap(3.1), force=True) == MavResult.ACCEPTED
    assert not ap.armed


def test_takeoff_needs_guided_armed_and_landed() -> None:
    """NAV_TAKEOFF fails outside GUIDED, disarmed, or in the air; it climbs at SPEED_UP."""
    ap = booted()
    assert ap.request_takeoff(5.0, snap(3.0)) == MavResult.FAILED
    ap.request_mode(CopterMode.GUIDED, snap(3.0))
    assert ap.request_takeoff(5.0, snap(3.0)) == MavResult.FAILED
    ap.request_arm(snap(3.0))
    assert ap.request_takeoff(math.nan, snap(3.0)) == MavResult.DENIED
    assert ap.request_takeoff(5.0, snap(3.0)) == MavResult.ACCEPTED
    assert ap.landed_state == 3
    d = ap.update(snap(4.0))
    assert d.kind is DemandKind.POSITION
    assert d.pos_ned_m[2] == pytest.approx(-2.5)  # WPNAV_SPEED_UP 2.5 m/s for 1 s
    assert ap.request_takeoff(5.0, snap(4.0)) == MavResult.FAILED


def flying_guided() -> Autopilot:
    ap = booted(CopterMode.GUIDED)
    ap.request_arm(snap(3.0))
    ap.request_takeoff(2.0, snap(3.0))
    ap.update(snap(5.0, pos_ned_m=(0.0, 0.0, -2.0), on_ground=False))
    assert not ap.taking_off
    return ap


def test_guided_velocity_times_out() -> None:
    """A velocity setpoint is flown until GUID_TIMEOUT, then zeroed (yaw rate too)."""
    ap = flying_guided()
    ap.guided_setpoint(GuidedTarget(TargetKind.VELOCITY, None, (1.0, 0.0, 0.0), None, 0.3),
                       5.0)
    air = {"pos_ned_m": (0.0, 0.0, -2.0), "on_ground": False}
    d = ap.update(snap(7.9, **air))
    assert d.kind is DemandKind.VELOCITY
    assert d.vel_ned_m_s == (1.0, 0.0, 0.0)
    assert d.yaw_rate_rad_s == 0.3
    d = ap.update(snap(8.1, **air))
    assert d.vel_ned_m_s == (0.0, 0.0, 0.0)
    assert d.yaw_rate_rad_s == 0.0


def test_yaw_angle_wins_over_a_yaw_rate_given_with_it() -> None:
    """Yaw angle and yaw rate both used: ArduPilot flies the angle (AutoYaw ANGLE_RATE),
    the rate only moving the angle target; not the rate alone."""
    ap = flying_guided()
    air = {"pos_ned_m": (0.0, 0.0, -2.0), "on_ground": False}
    ap.guided_setpoint(GuidedTarget(TargetKind.VELOCITY, None, (0.0, 0.0, 0.0), -1.0, 0.3),
                       5.0)
    d = ap.update(snap(5.0, yaw_rad=0.0, **air))
    assert d.yaw_rate_rad_s < 0.0  # towards −1 rad, against the +0.3 rad/s rate
    # at the (moving) angle target the demand is the rate itself, as a feed-forward
    d = ap.update(snap(7.0, yaw_rad=-1.0 + 0.3 * 2.0, **air))
    assert d.yaw_rate_rad_s == pytest.approx(0.3)
    # GUID_TIMEOUT: stop rotating (mode_guided.cpp sets ANGLE_RATE to HOLD)
    d = ap.update(snap(8.1, yaw_rad=-0.1, **air))
    assert d.yaw_rate_rad_s == 0.0


def test_position_targets_do_not_time_out() -> None:
    """A position target is held long after GUID_TIMEOUT (ArduPilot)."""
    ap = flying_guided()
    ap.guided_setpoint(GuidedTarget(TargetKind.POSITION, (5.0, 0.0, -3.0), None, None, None),
                       5.0)
    d = ap.update(snap(60.0, pos_ned_m=(5.0, 0.0, -3.0), on_ground=False))
    assert d.kind is DemandKind.POSITION
    assert d.pos_ned_m == (5.0, 0.0, -3.0)


def test_default_yaw_faces_travel() -> None:
    """With yaw and yaw rate both ignored, WP_YAW_BEHAVIOR turns the nose to the travel."""
    ap = flying_guided()
    ap.guided_setpoint(GuidedTarget(TargetKind.VELOCITY, None, (0.0, 2.0, 0.0), None, None),
                       5.0)
    d = ap.update(snap(5.1, pos_ned_m=(0.0, 0.0, -2.0), on_ground=False))
    assert d.yaw_rate_rad_s > 0.0  # turning right, towards east
    ap.p.set("WP_YAW_BEHAVIOR", 0)
    d = ap.update(snap(5.2, pos_ned_m=(0.0, 0.0, -2.0), on_ground=False))
    assert d.yaw_rate_rad_s == 0.0


def test_pilot_yaw_overrides_in_guided_unless_ignored() -> None:
    """The yaw stick beats the setpoint's yaw rate unless GUID_OPTIONS bit 2."""
    ap = flying_guided()
    ap.guided_setpoint(GuidedTarget(TargetKind.VELOCITY, None, (0.0, 0.0, 0.0), None, 0.1),
                       5.0)
    ap.rc.set_override(4, 1900, 5.0)
    d = ap.update(snap(5.1, pos_ned_m=(0.0, 0.0, -2.0), on_ground=False))
    assert d.yaw_rate_rad_s == pytest.approx(math.radians(202.5))
    ap.p.set("GUID_OPTIONS", 4)
    ap.guided_setpoint(GuidedTarget(TargetKind.VELOCITY, None, (0.0, 0.0, 0.0), None, 0.1),
                       5.2)
    d = ap.update(snap(5.3, pos_ned_m=(0.0, 0.0, -2.0), on_ground=False))
    assert d.yaw_rate_rad_s == 0.1


def test_land_detector_and_auto_disarm_in_land() -> None:
    """In LAND, resting for 1 s on something with the speed near zero lands and disarms."""
    ap = flying_guided()
    ap.request_mode(CopterMode.LAND, snap(6.0))
    assert ap.update(snap(6.0, on_ground=False)).kind is DemandKind.LAND
    assert ap.landed_state == 4
    ap.update(snap(7.0, on_ground=True))
    assert ap.armed
    ap.update(snap(8.1, on_ground=True))
    assert ap.land_complete
    assert not ap.armed
    assert "Disarming motors" in texts(ap)


def test_auto_disarm_after_delay_when_not_taking_off() -> None:
    """Armed on the ground with the throttle low: disarmed after DISARM_DELAY."""
    ap = booted(CopterMode.GUIDED)
    ap.request_arm(snap(3.0))
    assert ap.update(snap(4.0)).kind is DemandKind.GROUND_IDLE
    ap.update(snap(12.9))
    assert ap.armed
    ap.update(snap(13.1))
    assert not ap.armed


def test_pilot_takeoff_in_loiter_and_stick_velocity() -> None:
    """In LOITER, throttle above mid takes off; sticks map to heading-frame velocity."""
    ap = booted(CopterMode.LOITER)
    ap.request_arm(snap(3.0))
    ap.rc.set_override(3, 1900, 3.0)  # full throttle
    ap.rc.set_override(2, 1100, 3.0)  # pitch forward
    d = ap.update(snap(3.1, yaw_rad=math.pi / 2))
    assert not ap.land_complete
    assert d.kind is DemandKind.VELOCITY
    assert d.vel_ned_m_s[0] == pytest.approx(0.0, abs=1e-9)
    assert d.vel_ned_m_s[1] == pytest.approx(12.5)  # forward = east at yaw 90°
    assert d.vel_ned_m_s[2] == pytest.approx(-2.5)


def test_crash_check_disarms() -> None:
    """Tilted past 60° for 2 s in flight: 'Crash: Disarming'."""
    ap = flying_guided()
    tilted = {"roll_rad": 1.3, "on_ground": False, "pos_ned_m": (0.0, 0.0, -2.0)}
    ap.update(snap(6.0, **tilted))
    ap.update(snap(8.1, **tilted))
    assert not ap.armed
    assert any(t.startswith("Crash: Disarming") for t in texts(ap))


def test_mode_switch_channel() -> None:
    """A debounced change of the FLTMODE_CH switch selects FLTMODEn."""
    ap = booted()
    ap.rc.set_override(5, 1300, 3.0)  # position 2: FLTMODE2 = ALT_HOLD
    ap.update(snap(3.1))
    assert ap.mode is CopterMode.STABILIZE  # debounce
    ap.update(snap(3.4))
    assert ap.mode is CopterMode.ALT_HOLD


def test_gcs_failsafe_when_enabled() -> None:
    """FS_GCS_ENABLE=5: losing the GCS heartbeat in GUIDED flight switches to LAND."""
    ap = flying_guided()
    ap.p.set("FS_GCS_ENABLE", 5)
    ap.gcs_heartbeat(5.0)
    air = {"pos_ned_m": (0.0, 0.0, -2.0), "on_ground": False}
    ap.update(snap(9.0, **air))
    assert ap.mode is CopterMode.GUIDED
    ap.update(snap(10.5, **air))
    assert ap.mode is CopterMode.LAND
