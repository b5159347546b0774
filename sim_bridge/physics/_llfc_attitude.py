"""AC_AttitudeControl's quaternion thrust-vector controller, as numba kernels.

Ports of ``attitude_from_thrust_vector``, ``thrust_vector_rotation_angles``,
``input_shaping_angle`` / ``input_shaping_ang_vel``, ``ang_vel_limit`` and the yaw-error
limit of ``thrust_heading_rotation_angles`` (ArduPilot 4.x AC_AttitudeControl.cpp), on
scalar quaternions ``(w, x, y, z)`` that map a body (or target) frame to NED.
"""

from __future__ import annotations

import math

from sim_bridge.physics._jit import jit
from sim_bridge.physics._llfc_math import clamp_t, sqrt_controller_t
from sim_bridge.physics.quat import (
    from_rotvec_t,
    quat_mul_t,
    rotate_inv_t,
    rotate_t,
    to_rotvec_t,
)

THRUST_ERROR_ANGLE_RAD = math.radians(30.0)
"""AC_ATTITUDE_THRUST_ERROR_ANGLE: above this thrust-vector error yaw feed-forward fades out."""

YAW_MAX_ERROR_ANGLE_RAD = math.radians(45.0)
"""AC_ATTITUDE_YAW_MAX_ERROR_ANGLE: cap on the heading error the yaw loop sees."""

ACCEL_RP_CONTROLLER_MIN_RAD_S2 = math.radians(40.0)
ACCEL_RP_CONTROLLER_MAX_RAD_S2 = math.radians(720.0)
ACCEL_Y_CONTROLLER_MIN_RAD_S2 = math.radians(10.0)
ACCEL_Y_CONTROLLER_MAX_RAD_S2 = math.radians(120.0)


@jit
def attitude_from_thrust_vector_t(tn, te, td, heading):
    """The attitude whose thrust axis (body −z) points along (tn, te, td) NED, then yawed by
    ``heading`` about its own z axis. A zero vector means straight up."""
    n = math.sqrt(tn * tn + te * te + td * td)
    if not n > 0.0:
        tn, te, td = 0.0, 0.0, -1.0
    else:
        tn, te, td = tn / n, te / n, td / n
    # up = (0, 0, -1); axis = up × t, angle = acos(up · t)
    cx, cy, cz = te, -tn, 0.0
    angle = math.acos(clamp_t(-td, -1.0, 1.0))
    cl = math.sqrt(cx * cx + cy * cy + cz * cz)
    if not (cl > 0.0 and angle != 0.0):
        cx, cy, cz = 0.0, 0.0, -1.0
    else:
        cx, cy, cz = cx / cl, cy / cl, cz / cl
    aw, ax, ay, az = from_rotvec_t(cx * angle, cy * angle, cz * angle)
    bw, bx, by, bz = from_rotvec_t(0.0, 0.0, heading)
    return quat_mul_t(aw, ax, ay, az, bw, bx, by, bz)


@jit
def thrust_vector_rotation_angles_t(tw, tx, ty, tz, bw, bx, by, bz):
    """Split the rotation from attitude b to attitude t into a thrust-vector tilt and a heading.

    Returns ``(ex, ey, ez, cw, cx, cy, cz, thrust_angle, thrust_error_angle)``: the tilt as a
    rotation vector in b's frame (x, y), the remaining heading rotation (z), the tilt
    correction quaternion c (in b's frame), b's tilt from vertical and the angle between
    the two thrust vectors (rad).
    """
    # thrust vectors in NED: R(q) (0, 0, -1)
    tvn, tve, tvd = rotate_t(tw, tx, ty, tz, 0.0, 0.0, -1.0)
    bvn, bve, bvd = rotate_t(bw, bx, by, bz, 0.0, 0.0, -1.0)
    thrust_angle = math.acos(clamp_t(-bvd, -1.0, 1.0))
    # axis = b × t
    ax = bve * tvd - bvd * tve
    ay = bvd * tvn - bvn * tvd
    az = bvn * tve - bve * tvn
    err_angle = math.acos(clamp_t(bvn * tvn + bve * tve + bvd * tvd, -1.0, 1.0))
    al = math.sqrt(ax * ax + ay * ay + az * az)
    if not (al > 0.0 and err_angle != 0.0):
        ax, ay, az = 0.0, 0.0, -1.0
    else:
        ax, ay, az = ax / al, ay / al, az / al
    ax, ay, az = rotate_inv_t(bw, bx, by, bz, ax, ay, az)
    cw, cx, cy, cz = from_rotvec_t(ax * err_angle, ay * err_angle, az * err_angle)
    rx, ry, _rz = to_rotvec_t(cw, cx, cy, cz)
    # heading = c⁻¹ ⊗ b⁻¹ ⊗ t
    hw, hx, hy, hz = quat_mul_t(bw, -bx, -by, -bz, tw, tx, ty, tz)
    hw, hx, hy, hz = quat_mul_t(cw, -cx, -cy, -cz, hw, hx, hy, hz)
    _hx, _hy, ez = to_rotvec_t(hw, hx, hy, hz)
    return rx, ry, ez, cw, cx, cy, cz, thrust_angle, err_angle


@jit
def input_shaping_angle_t(error_angle, input_tc, accel_max, target_ang_vel, dt):
    """Rate that stops smoothly at the angle (sqrt law, p = 1/tc), slewed at accel_max."""
    desired = sqrt_controller_t(error_angle, 1.0 / max(input_tc, 0.01), accel_max, dt)
    return input_shaping_ang_vel_t(target_ang_vel, desired, accel_max, dt)


@jit
def input_shaping_ang_vel_t(target_ang_vel, desired_ang_vel, accel_max, dt):
    """Slew ``target_ang_vel`` toward ``desired_ang_vel`` by at most accel_max·dt."""
    if accel_max > 0.0:
        d = accel_max * dt
        return clamp_t(desired_ang_vel, target_ang_vel - d, target_ang_vel + d)
    return desired_ang_vel


@jit
def ang_vel_limit_t(x, y, z, roll_max, pitch_max, yaw_max):
    """AC_AttitudeControl::ang_vel_limit (0 = no limit); roll/pitch as an ellipse."""
    if roll_max == 0.0 or pitch_max == 0.0:
        if roll_max != 0.0:
            x = clamp_t(x, -roll_max, roll_max)
        if pitch_max != 0.0:
            y = clamp_t(y, -pitch_max, pitch_max)
    else:
        nx, ny = x / roll_max, y / pitch_max
        n = math.sqrt(nx * nx + ny * ny)
        if n > 1.0:
            x = nx * roll_max / n
            y = ny * pitch_max / n
    if yaw_max != 0.0:
        z = clamp_t(z, -yaw_max, yaw_max)
    return x, y, z
