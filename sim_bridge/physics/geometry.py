"""Rotor layout of the coaxial X8 (ArduPilot OctaQuad X); see CONTRACT.md's table.

Motor index k = 0..7 is ArduPilot motor M(k+1). Spin +1 = CCW seen from above.
"""

from __future__ import annotations

import numpy as np

ARM_XY_M = 0.47
"""Distance of each coaxial pair from the centre of mass along body x and y, m (1.33 m
motor diagonal, PHYSICS.md 4.1)."""

ROTOR_Z_OFFSET_M = 0.10
"""Upper rotor hub this far above (−z FRD) the pair reference point, lower this far below, m."""

PAIR_ANGLES_RAD = np.deg2rad(np.array([45.0, -45.0, -135.0, 135.0]))
"""Angle of each pair from the nose, clockwise seen from above, rad."""

_r = ARM_XY_M * np.sqrt(2.0)
PAIR_POS_FRD_M = np.stack(
    [_r * np.cos(PAIR_ANGLES_RAD), _r * np.sin(PAIR_ANGLES_RAD), np.zeros(4)], axis=1
)
"""(4, 3) reference point of each pair, body FRD, m."""

UPPER_MOTOR = np.array([0, 1, 2, 3], dtype=np.int64)
"""Motor index of the upper rotor of each pair."""

LOWER_MOTOR = np.array([5, 4, 7, 6], dtype=np.int64)
"""Motor index of the lower rotor of each pair."""

MOTOR_SPIN = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0])
"""(8,) spin of each motor: +1 CCW seen from above (ArduPilot yaw factor), −1 CW."""

MOTOR_PAIR = np.array([0, 1, 2, 3, 1, 0, 3, 2], dtype=np.int64)
"""(8,) pair index of each motor."""

MOTOR_IS_UPPER = np.array([True, True, True, True, False, False, False, False])
"""(8,) True for M1–M4 (upper rotors)."""

MOTOR_POS_FRD_M = PAIR_POS_FRD_M[MOTOR_PAIR] + np.where(
    MOTOR_IS_UPPER, -ROTOR_Z_OFFSET_M, ROTOR_Z_OFFSET_M
)[:, None] * np.array([0.0, 0.0, 1.0])
"""(8, 3) hub position of each rotor, body FRD, m."""

PWM_MIN_US = 1200.0
"""Lowest motor command, µs (DESIGN.md: motor commands 1200–1700 µs)."""

PWM_MAX_US = 1700.0
"""Highest motor command, µs."""

for _a in (PAIR_ANGLES_RAD, PAIR_POS_FRD_M, UPPER_MOTOR, LOWER_MOTOR, MOTOR_SPIN, MOTOR_PAIR,
           MOTOR_IS_UPPER, MOTOR_POS_FRD_M):
    _a.setflags(write=False)
