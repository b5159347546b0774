"""GUIDED setpoints: ``SET_POSITION_TARGET_LOCAL_NED`` → a validated target in the EKF frame.

ArduCopter's rules (``GCS_MAVLINK_Copter::handle_message_set_position_target_local_ned``):

* Frames: ``LOCAL_NED`` (1, position from the EKF origin), ``LOCAL_OFFSET_NED`` (7,
  position from the current position), ``BODY_NED`` (8) and ``BODY_OFFSET_NED`` (9):
  positions relative to the current position, and positions and velocities rotated by the
  current *heading only* (no roll or pitch); the yaw angle is relative in the body frames.
  Any other frame stops the vehicle.
* ``type_mask`` bits say what to IGNORE; a group (position bits 0-2, velocity 3-5,
  acceleration 6-8) counts as ignored if ANY of its bits is set. Force (bit 9) stops the
  vehicle only when the acceleration is used (force inputs are not supported); with the
  acceleration ignored the bit is meaningless and the message is flown as usual.
  Yaw (bit 10) and yaw rate (bit 11): with both ignored the vehicle falls back to its
  default yaw (``WP_YAW_BEHAVIOR``); with both used the angle wins (the autopilot's
  ``guided_setpoint``); in the body frames a yaw angle is relative and any yaw rate given
  with it is dropped (``ModeGuided::set_yaw_state_rad`` → ``set_fixed_yaw_rad``). Mask
  1479 = velocity + yaw rate.
* Position + velocity (acceleration optional), velocity (+ acceleration), position only
  are flown; position + acceleration without velocity, yaw only or nothing stop the
  vehicle (the final ``else`` → ``mode_guided.init(true)``).

Boundary validation here: every used field finite, velocity components within ±1000 m/s
(ArduPilot's own limit), positions within ±100 km, yaw rate within ±20 rad/s. A rejected
message leaves the current target untouched, except the cases where ArduPilot stops.
Acceleration-only targets are not flown (the low-level controller takes no acceleration
input) and are refused like invalid values; an acceleration given with a velocity is
dropped (it is only a feed-forward).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

__all__ = [
    "FRAME_BODY_NED",
    "FRAME_BODY_OFFSET_NED",
    "FRAME_LOCAL_NED",
    "FRAME_LOCAL_OFFSET_NED",
    "GuidedTarget",
    "Rejection",
    "TargetKind",
    "decode_position_target",
]

FRAME_LOCAL_NED = 1
FRAME_LOCAL_OFFSET_NED = 7
FRAME_BODY_NED = 8
FRAME_BODY_OFFSET_NED = 9

MASK_POS = 0b111
MASK_VEL = 0b111 << 3
MASK_ACC = 0b111 << 6
MASK_FORCE = 1 << 9
MASK_YAW = 1 << 10
MASK_YAW_RATE = 1 << 11

MAX_VEL_M_S = 1000.0
MAX_POS_M = 100_000.0
MAX_YAW_RATE_RAD_S = 20.0


class TargetKind(Enum):
    """What a GUIDED target commands."""

    POSITION = "position"
    VELOCITY = "velocity"
    POSVEL = "posvel"


@dataclass(frozen=True, slots=True)
class GuidedTarget:
    """A validated GUIDED target, EKF-frame NED (m, m/s, rad, rad/s)."""

    kind: TargetKind
    pos_ned_m: tuple[float, float, float] | None
    vel_ned_m_s: tuple[float, float, float] | None
    yaw_rad: float | None
    """Absolute heading target (already made absolute for body frames), or None."""
    yaw_rate_rad_s: float | None
    """Yaw-rate command (clockwise positive), or None."""


class Rejection(Enum):
    """Why a setpoint message was not flown (the counter name is the value)."""

    FRAME = "setpoint_bad_frame"
    MASK = "setpoint_bad_mask"
    FORCE = "setpoint_force"
    ACCEL_ONLY = "setpoint_accel_only"
    NOT_FINITE = "setpoint_not_finite"
    OUT_OF_RANGE = "setpoint_out_of_range"

    @property
    def stops_vehicle(self) -> bool:
        """ArduPilot re-initialises GUIDED (holds position) for these."""
        return self in (Rejection.FRAME, Rejection.MASK, Rejection.FORCE)


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def decode_position_target(frame: int, type_mask: int, pos: tuple[float, float, float],
                           vel: tuple[float, float, float],
                           acc: tuple[float, float, float], yaw: float, yaw_rate: float,
                           *, pos_now_ned_m: tuple[float, float, float], yaw_now_rad: float
                           ) -> GuidedTarget | Rejection:
    """Turn the message's fields into a target (module docstring for the rules)."""
    if frame not in (FRAME_LOCAL_NED, FRAME_LOCAL_OFFSET_NED, FRAME_BODY_NED,
                     FRAME_BODY_OFFSET_NED):
        return Rejection.FRAME
    pos_ignore = bool(type_mask & MASK_POS)
    vel_ignore = bool(type_mask & MASK_VEL)
    acc_ignore = bool(type_mask & MASK_ACC)
    if type_mask & MASK_FORCE and not acc_ignore:
        return Rejection.FORCE
    yaw_ignore = bool(type_mask & MASK_YAW)
    yaw_rate_ignore = bool(type_mask & MASK_YAW_RATE)
    if pos_ignore and vel_ignore:
        return Rejection.ACCEL_ONLY if not acc_ignore else Rejection.MASK
    if not pos_ignore and vel_ignore and not acc_ignore:
        return Rejection.MASK  # position + acceleration: no ArduPilot branch flies it
    body = frame in (FRAME_BODY_NED, FRAME_BODY_OFFSET_NED)
    c, s = math.cos(yaw_now_rad), math.sin(yaw_now_rad)

    pos_ned = None
    if not pos_ignore:
        if not _finite(*pos):
            return Rejection.NOT_FINITE
        if max(abs(v) for v in pos) > MAX_POS_M:
            return Rejection.OUT_OF_RANGE
        x, y, z = pos
        if body:
            x, y = c * x - s * y, s * x + c * y
        if frame != FRAME_LOCAL_NED:
            x, y, z = x + pos_now_ned_m[0], y + pos_now_ned_m[1], z + pos_now_ned_m[2]
        pos_ned = (x, y, z)

    vel_ned = None
    if not vel_ignore:
        if not _finite(*vel):
            return Rejection.NOT_FINITE
        if max(abs(v) for v in vel) > MAX_VEL_M_S:
            return Rejection.OUT_OF_RANGE
        vx, vy, vz = vel
        if body:
            vx, vy = c * vx - s * vy, s * vx + c * vy
        vel_ned = (vx, vy, vz)

    yaw_abs = None
    if not yaw_ignore:
        if not math.isfinite(yaw):
            return Rejection.NOT_FINITE
        if abs(yaw) > 4.0 * math.pi:
            return Rejection.OUT_OF_RANGE
        yaw_abs = yaw + yaw_now_rad if body else yaw
        yaw_abs = math.remainder(yaw_abs, 2.0 * math.pi)
    rate = None
    if not yaw_rate_ignore and not (body and yaw_abs is not None):
        if not math.isfinite(yaw_rate):
            return Rejection.NOT_FINITE
        if abs(yaw_rate) > MAX_YAW_RATE_RAD_S:
            return Rejection.OUT_OF_RANGE
        rate = yaw_rate
    if not acc_ignore and not _finite(*acc):
        return Rejection.NOT_FINITE

    if pos_ned is not None and vel_ned is not None:
        kind = TargetKind.POSVEL
    elif vel_ned is not None:
        kind = TargetKind.VELOCITY
    else:
        kind = TargetKind.POSITION
    return GuidedTarget(kind, pos_ned, vel_ned, yaw_abs, rate)
