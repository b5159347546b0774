"""AP_MotorsMatrix for the coaxial X8 (OctaQuad X), and thrust linearisation to PWM.

Factors (AP_MotorsMatrix::add_motor, normalise_rpy_factors): for a motor at angle θ from
the nose, roll = cos(θ + 90°), pitch = cos(θ), yaw = spin (+1 CCW), each axis scaled so
its largest magnitude is 0.5. Motor index k is ArduPilot M(k+1) (CONTRACT.md).

``mix_t`` is ``output_armed_stabilizing`` (4.x): yaw headroom, roll/pitch/yaw scaling when
the spread exceeds the range, collective chosen to keep attitude authority (attitude
priority), and the limit flags that freeze the integrators. ``thrust_to_actuator_t`` is
AP_Motors_Thrust_Linearization (expo curve, MOT_SPIN_MIN/MAX), without battery
compensation.
"""

from __future__ import annotations

import math

import numpy as np

from sim_bridge.physics import geometry
from sim_bridge.physics._jit import jit
from sim_bridge.physics._llfc_math import clamp_t


def _factors() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    angle = geometry.PAIR_ANGLES_RAD[geometry.MOTOR_PAIR]
    roll = np.cos(angle + 0.5 * np.pi)
    pitch = np.cos(angle)
    yaw = geometry.MOTOR_SPIN.astype(np.float64)
    out = []
    for f in (roll, pitch, yaw):
        g = 0.5 * f / np.max(np.abs(f))
        g[np.abs(g) < 1e-12] = 0.0
        g.setflags(write=False)
        out.append(g)
    return out[0], out[1], out[2]


ROLL_FACTOR, PITCH_FACTOR, YAW_FACTOR = _factors()
"""(8,) normalised mixer factors (±0.5) in motor index order."""


@jit
def mix_t(roll, pitch, yaw, throttle, throttle_avg_max, yaw_headroom, out):
    """Normalised motor thrusts in [0, 1] written to ``out`` (8,).

    Args:
        roll, pitch, yaw: rate-controller outputs (±1 nominal).
        throttle: collective demand after the motors' throttle filter, 0..1.
        throttle_avg_max: highest collective the mixer may use to keep attitude authority.
        yaw_headroom: MOT_YAW_HEADROOM as a fraction (0.2 = 200).

    Returns:
        (limit_roll, limit_pitch, limit_yaw, limit_throttle_lower, limit_throttle_upper,
        collective) where collective is the throttle actually delivered.
    """
    lim_rp = False
    lim_yaw = False
    lim_lower = False
    lim_upper = False
    thr = throttle
    if thr <= 0.0:
        thr = 0.0
        lim_lower = True
    if thr >= 1.0:
        thr = 1.0
        lim_upper = True
    avg_max = clamp_t(throttle_avg_max, thr, 1.0)
    best_rpy = min(0.5, avg_max)
    yaw_allowed = 1.0
    for i in range(8):
        rp = roll * ROLL_FACTOR[i] + pitch * PITCH_FACTOR[i]
        out[i] = rp
        yf = YAW_FACTOR[i]
        if yf != 0.0:
            if yaw * yf > 0.0:
                room = max(1.0 - (best_rpy + rp), 0.0) / abs(yf)
            else:
                room = max(best_rpy + rp, 0.0) / abs(yf)
            yaw_allowed = min(yaw_allowed, room)
    yaw_allowed = max(yaw_allowed, yaw_headroom)
    if abs(yaw) > yaw_allowed:
        yaw = clamp_t(yaw, -yaw_allowed, yaw_allowed)
        lim_yaw = True
    rpy_low = 1.0
    rpy_high = -1.0
    for i in range(8):
        v = out[i] + yaw * YAW_FACTOR[i]
        out[i] = v
        rpy_low = min(rpy_low, v)
        rpy_high = max(rpy_high, v)
    scale = 1.0
    if rpy_high - rpy_low > 1.0:
        scale = 1.0 / (rpy_high - rpy_low)
    if avg_max + rpy_low < 0.0:
        scale = min(scale, -avg_max / rpy_low)
    rpy_high *= scale
    rpy_low *= scale
    best_rpy = -rpy_low
    thr_adj = thr - best_rpy
    if scale < 1.0:
        lim_rp = True
        lim_yaw = True
        if thr_adj > 0.0:
            lim_upper = True
        thr_adj = 0.0
    elif thr_adj < 0.0:
        thr_adj = 0.0
        lim_lower = True
    elif thr_adj > 1.0 - (best_rpy + rpy_high):
        thr_adj = 1.0 - (best_rpy + rpy_high)
        lim_upper = True
    collective = best_rpy + thr_adj
    for i in range(8):
        out[i] = collective + scale * out[i]
    return lim_rp, lim_rp, lim_yaw, lim_lower, lim_upper, collective


@jit
def thrust_to_actuator_t(thrust, expo, spin_min, spin_max):
    """Thrust fraction → actuator (0..1 of the PWM range): invert t = (1−e)x + e x², then
    map x onto [MOT_SPIN_MIN, MOT_SPIN_MAX]."""
    t = clamp_t(thrust, 0.0, 1.0)
    if abs(expo) < 1e-6:
        x = t
    else:
        x = ((expo - 1.0) + math.sqrt(max((1.0 - expo) * (1.0 - expo) + 4.0 * expo * t, 0.0))
             ) / (2.0 * expo)
    x = clamp_t(x, 0.0, 1.0)
    return spin_min + (spin_max - spin_min) * x


@jit
def actuator_to_thrust_t(actuator, expo, spin_min, spin_max):
    """Inverse of thrust_to_actuator_t (for trims): actuator → thrust fraction."""
    x = clamp_t((actuator - spin_min) / (spin_max - spin_min), 0.0, 1.0)
    return (1.0 - expo) * x + expo * x * x
