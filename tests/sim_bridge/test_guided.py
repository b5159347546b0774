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
ZERO = (0.0, 0.0, 0.0)


def decode(frame: int, mask: int, pos=ZERO, vel=ZERO, yaw=0.0, yaw_rate=0.0, *,
           here=(10.0, 20.0, -5.0), heading=0.0):
    return decode_position_target(frame, mask, pos, vel, ZERO, yaw, yaw_rate,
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


@pytest.mark.parametrize(("frame", "mask", "why"), [
    (0, VEL_ONLY, Rejection.FRAME),
    (12, VEL_ONLY, Rejection.FRAME),
    (FRAME_LOCAL_NED, 0x1FF | 1024, Rejection.MASK),
    (FRAME_LOCAL_NED, 0b0000_0011_1111, Rejection.ACCEL_ONLY),
    (FRAME_LOCAL_NED, VEL_ONLY | 512, Rejection.FORCE),
])
def test_invalid_combinations_refused(frame: int, mask: int, why: Rejection) -> None:
    """Frames and masks ArduPilot does not fly are refused with a reason."""
    assert decode(frame, mask, vel=(1.0, 0.0, 0.0)) is why


def test_stop_semantics_follow_ardupilot() -> None:
    """Bad frame, bad mask and force stop the vehicle; bad numbers are just ignored."""
    assert Rejection.FRAME.stops_vehicle
    assert Rejection.MASK.stops_vehicle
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
