"""Column layout of the LLFC per-trajectory state row (see ``llfc.py`` for the meaning).

Vertical quantities of the position controller are kept *up*-positive (NEU), as in
AC_PosControl; everything else is NED / FRD as named.
"""

from __future__ import annotations

# kinematic shaper / position controller targets (NE + U, m, m/s, m/s²)
POS_TARGET_N, POS_TARGET_E, POS_TARGET_U = 0, 1, 2
VEL_DESIRED_N, VEL_DESIRED_E, VEL_DESIRED_U = 3, 4, 5
ACCEL_DESIRED_N, ACCEL_DESIRED_E, ACCEL_DESIRED_U = 6, 7, 8
ACCEL_TARGET_N, ACCEL_TARGET_E, ACCEL_TARGET_U = 9, 10, 11
LIMIT_N, LIMIT_E, LIMIT_U = 12, 13, 14
POS_ERROR_N, POS_ERROR_E, POS_ERROR_U = 15, 16, 17
# horizontal velocity PID (AC_PID_2D): filtered error, derivative, integrator (x = N, y = E)
VELXY_ERROR_N, VELXY_ERROR_E = 18, 19
VELXY_DERIV_N, VELXY_DERIV_E = 20, 21
VELXY_INTEG_N, VELXY_INTEG_E = 22, 23
# vertical velocity PID (AC_PID_Basic) and acceleration PID (AC_PID, throttle units)
VELZ_ERROR, VELZ_DERIV, VELZ_INTEG = 24, 25, 26
ACCZ_TARGET, ACCZ_ERROR, ACCZ_DERIV, ACCZ_INTEG = 27, 28, 29, 30
# throttle path
THROTTLE_IN = 31
THROTTLE_FILT = 32
ALTHOLD_LEAN_MAX = 33
# attitude target (quaternion target→NED) and target-frame angular velocity (rad/s)
ATT_TARGET_W, ATT_TARGET_X, ATT_TARGET_Y, ATT_TARGET_Z = 34, 35, 36, 37
ANG_VEL_TARGET_X, ANG_VEL_TARGET_Y, ANG_VEL_TARGET_Z = 38, 39, 40
# rate PIDs (AC_PID): filtered target, filtered error, derivative, integrator per axis
RATE_ROLL = 41
RATE_PITCH = 45
RATE_YAW = 49
# sensor filters
GYRO_FILT_X, GYRO_FILT_Y, GYRO_FILT_Z = 53, 54, 55
ACCEL_FILT_N, ACCEL_FILT_E, ACCEL_FILT_D = 56, 57, 58
# motor limit flags of the last mixer output (0/1)
LIMIT_ROLL, LIMIT_PITCH, LIMIT_YAW, LIMIT_THR_LOWER, LIMIT_THR_UPPER = 59, 60, 61, 62, 63
# bookkeeping
LAST_MODE = 64
RESET_POS = 65
RESET_RATE = 66
HOLD_POS_N, HOLD_POS_E, HOLD_POS_D = 67, 68, 69

STATE_SIZE = 70
