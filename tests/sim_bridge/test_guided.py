"""SET_POSITION_TARGET_LOCAL_NED decoding: frames, type_mask groups, validation."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from sim_bridge.fcu.guided import (
    FRAME_BODY_NED,
    FRAME_BODY_OFFSET_NED,
    FRAME_LOCAL_NED,
    FRAME_LOCAL_OFFSET_NED,
    GuidedTarget,
    Rejection,
    TargetKind,
    decode_position_target,
)

VEL_YAW_RATE = 1479
VEL_ONLY = 3527
POS_ONLY = 3576
ACC_USED = ~0x1C0
FORCE = 512
VEL_YAW_AND_RATE = 0b0000_0001_1100_0111
ZERO = (0.0, 0.0, 0.0)


def decode(frame: int, mask: int, pos=ZERO, vel=ZERO, yaw=0.0, yaw_rate=0.0, *,
           acc=ZERO, here=(10.0, 20.0, -5.0), heading=0.0):
    return decode_position_target(frame, mask, pos, vel, acc, yaw, yaw_rate,
                                  pos_now_ned_m=here, yaw_now_rad=heading)


def test_mask_1479_is_velocity_plus_yaw_rate() -> None:
    """type_mask 1479 flies velocity and yaw rate, ignoring position, accel and yaw."""
    t = decode(FRAME_LOCAL_NED, VEL_YAW_RATE, pos=(99.0, 99.0, 99.0), vel=(1.0, 2.0, 0.5),
               yaw=3.0, yaw_rate=0.2)
    assert t == GuidedTarget(TargetKind.VELOCITY, None, (1.0, 2.0, 0.5), None, 0.2)


def test_body_offset_velocity_rotated_by_heading_only() -> None:
    """BODY_OFFSET_NED velocity turns with the heading; vz is not rotated."""
    t = decode(FRAME_BODY_OFFSET_NED, VEL_YAW_RATE, vel=(1.0, 0.0, 0.3), heading=math.pi / 2)
    assert isinstance(t, GuidedTarget)
    assert t.vel_ned_m_s == pytest.approx((0.0, 1.0, 0.3), abs=1e-12)
    t = decode(FRAME_BODY_NED, VEL_YAW_RATE, vel=(0.0, 1.0, 0.0), heading=math.pi)
    assert isinstance(t, GuidedTarget)
    assert t.vel_ned_m_s == pytest.approx((0.0, -1.0, 0.0), abs=1e-12)


def test_position_frames() -> None:
    """LOCAL_NED positions are absolute; offset and body frames add the current position."""
    t = decode(FRAME_LOCAL_NED, POS_ONLY, pos=(1.0, 2.0, -3.0))
    assert isinstance(t, GuidedTarget)
    assert t.kind is TargetKind.POSITION
    assert t.pos_ned_m == (1.0, 2.0, -3.0)
    t = decode(FRAME_LOCAL_OFFSET_NED, POS_ONLY, pos=(1.0, 2.0, -3.0))
    assert isinstance(t, GuidedTarget)
    assert t.pos_ned_m == (11.0, 22.0, -8.0)
    t = decode(FRAME_BODY_OFFSET_NED, POS_ONLY, pos=(1.0, 0.0, 0.0), heading=math.pi / 2)
    assert isinstance(t, GuidedTarget)
    assert t.pos_ned_m == pytest.approx((10.0, 21.0, -5.0))


def test_body_frame_yaw_is_relative() -> None:
    """A yaw angle in a body frame is added to the current heading."""
    t = decode(FRAME_BODY_OFFSET_NED, 2503, vel=ZERO, yaw=0.5, heading=1.0)
    assert isinstance(t, GuidedTarget)
    assert t.yaw_rad == pytest.approx(1.5)
    assert t.yaw_rate_rad_s is None


def test_yaw_angle_and_rate_both_kept_in_local_frames() -> None:
    """Yaw and yaw rate both used in LOCAL_NED: both reach the target (the autopilot
    flies the angle, moving at the rate)."""
    t = decode(FRAME_LOCAL_NED, VEL_YAW_AND_RATE, vel=(1.0, 0.0, 0.0), yaw=-1.0,
               yaw_rate=0.3)
    assert isinstance(t, GuidedTarget)
    assert (t.yaw_rad, t.yaw_rate_rad_s) == (-1.0, 0.3)


def test_body_frame_relative_yaw_drops_the_rate() -> None:
    """In a body frame a yaw angle is relative and ArduPilot ignores a rate given with it
    (``set_yaw_state_rad`` → ``set_fixed_yaw_rad``)."""
    t = decode(FRAME_BODY_NED, VEL_YAW_AND_RATE, yaw=0.5, yaw_rate=0.3, heading=1.0)
    assert isinstance(t, GuidedTarget)
    assert t.yaw_rad == pytest.approx(1.5)
    assert t.yaw_rate_rad_s is None


@pytest.mark.parametrize(("frame", "mask", "why"), [
    (0, VEL_ONLY, Rejection.FRAME),
    (12, VEL_ONLY, Rejection.FRAME),
    (FRAME_LOCAL_NED, 0x1FF | 1024, Rejection.MASK),
    (FRAME_LOCAL_NED, 0b0000_0011_1111, Rejection.ACCEL_ONLY),
    (FRAME_LOCAL_NED, VEL_ONLY & ACC_USED | FORCE, Rejection.FORCE),
    (FRAME_LOCAL_NED, POS_ONLY & ACC_USED | FORCE, Rejection.FORCE),
    (FRAME_LOCAL_NED, POS_ONLY & ACC_USED, Rejection.MASK),
])
def test_invalid_combinations_refused(frame: int, mask: int, why: Rejection) -> None:
    """Frames and masks ArduPilot does not fly are refused with a reason: force with the
    acceleration used, and position + acceleration with the velocity ignored (no branch
    of ``handle_message_set_position_target_local_ned`` takes it: ``init(true)``)."""
    assert decode(frame, mask, vel=(1.0, 0.0, 0.0)) is why


@pytest.mark.parametrize("mask", [VEL_ONLY, POS_ONLY, VEL_YAW_RATE, 3520])
def test_force_bit_with_acceleration_ignored_is_flown(mask: int) -> None:
    """ArduPilot refuses the force bit only with the acceleration used; otherwise the
    message is flown exactly as without the bit."""
    args = {"pos": (1.0, 2.0, -3.0), "vel": (1.0, 0.0, 0.0), "yaw_rate": 0.2}
    t = decode(FRAME_LOCAL_NED, mask | FORCE, **args)
    assert isinstance(t, GuidedTarget)
    assert t == decode(FRAME_LOCAL_NED, mask, **args)


def test_velocity_with_acceleration_is_flown_as_velocity() -> None:
    """Velocity + acceleration (and pos + vel + acc) are flown; the acceleration is only a
    feed-forward and is dropped here."""
    t = decode(FRAME_LOCAL_NED, VEL_ONLY & ACC_USED, vel=(1.0, 0.0, 0.0), acc=(0.5, 0, 0))
    assert isinstance(t, GuidedTarget)
    assert t.kind is TargetKind.VELOCITY
    t = decode(FRAME_LOCAL_NED, 3520 & ACC_USED, pos=(1.0, 2.0, -3.0), vel=(1.0, 0.0, 0.0))
    assert isinstance(t, GuidedTarget)
    assert t.kind is TargetKind.POSVEL


def test_stop_semantics_follow_ardupilot() -> None:
    """Bad frame, bad mask and force (with acceleration) stop the vehicle; bad numbers
    are just ignored."""
    assert Rejection.FRAME.stops_vehicle
    assert Rejection.MASK.stops_vehicle
    assert Rejection.FORCE.stops_vehicle
    assert not Rejection.NOT_FINITE.stops_vehicle
    assert not Rejection.OUT_OF_RANGE.stops_vehicle


@given(st.floats(allow_nan=True, allow_infinity=True), st.floats(allow_nan=True,
                                                                  allow_infinity=True))
def test_used_fields_must_be_finite_and_in_range(v: float, rate: float) -> None:
    """Any velocity or yaw rate is either flown as given or refused; never NaN through."""
    t = decode(FRAME_LOCAL_NED, VEL_YAW_RATE, vel=(v, 0.0, 0.0), yaw_rate=rate)
    if isinstance(t, GuidedTarget):
        assert t.vel_ned_m_s is not None
        assert math.isfinite(t.vel_ned_m_s[0])
        assert abs(t.vel_ned_m_s[0]) <= 1000.0
        assert t.yaw_rate_rad_s is not None
        assert abs(t.yaw_rate_rad_s) <= 20.0
    else:
        assert t in (Rejection.NOT_FINITE, Rejection.OUT_OF_RANGE)


def test_ignored_fields_may_hold_anything() -> None:
    """NaN in an ignored group does not matter (MAVSDK sends NaN in unused fields)."""
    t = decode(FRAME_LOCAL_NED, VEL_YAW_RATE, pos=(math.nan,) * 3, vel=(1.0, 0.0, 0.0),
               yaw=math.nan)
    assert isinstance(t, GuidedTarget)
