"""Angle helpers shared by the estimator and the HLPC (numpy, any shape).

* :func:`wrap_pi` maps a *direction* difference to [−π, π). The HLPC uses it on
  ``yaw_err − yaw_target`` so its command is 2π-periodic in its input.
* :func:`abs_wrap_pi_` folds a non-negative angle magnitude to [0, π] in place, exactly
  (the landing gate's yaw check: values already within π are left bit-for-bit).
* :func:`fold_half_pi` maps a *line* orientation difference to [−π/2, π/2). A conductor has
  no direction, so the estimator folds the yaw error with it: the cable frame's x axis is
  always the one of the two conductor directions nearest the drone's heading.
"""

from __future__ import annotations

import math

import numpy as np

TWO_PI = 2.0 * math.pi
HALF_PI = 0.5 * math.pi


def wrap_pi(angle_rad: np.ndarray | float) -> np.ndarray:
    """Wrap to [−π, π) (NaN stays NaN)."""
    return np.remainder(np.add(angle_rad, math.pi), TWO_PI) - math.pi


def fold_half_pi(angle_rad: np.ndarray | float) -> np.ndarray:
    """Fold a line orientation to [−π/2, π/2): ``a`` and ``a + π`` give the same value."""
    return np.remainder(np.add(angle_rad, HALF_PI), math.pi) - HALF_PI


_ABS_CLAMP = (2 * 2**20 + 1) * math.pi
"""Magnitudes beyond this (inf included) are clamped to an odd multiple of π first, so
``fmod`` stays exact and an infinity folds to π (failing any window) without a warning."""


def abs_wrap_pi_(magnitude_rad: np.ndarray) -> np.ndarray:
    """In place: |angle| (≥ 0 or NaN) → its distance from 0 on the circle, in [0, π]; NaN
    stays NaN. ``fmod`` is exact, so a value within π comes back unchanged."""
    d = magnitude_rad
    np.minimum(d, _ABS_CLAMP, out=d)
    np.fmod(d, TWO_PI, out=d)
    np.fmin(d, TWO_PI - d, out=d)
    return d
