"""Landing success function (DESIGN.md, "The study"), batched, evaluated at contact.

A landing succeeds when, at the moment the conductor first meets the drone, every check of
:class:`SuccessCheck` passes. Each check is returned separately (value, limit, pass) so a
study can say why a landing failed, not only that it did.

"Velocity pointing at the cable" is judged in the conductor's cross-section (the along-
conductor component is the pilot's and is covered by the speed check): the angle between
the cross-section velocity (ẏ, ḣ) and the direction from the drone's body origin to the
conductor (−y, −h). Below ``direction_min_speed_m_s`` the direction is undefined and the
check passes (a hovering touchdown points nowhere in particular).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum
from typing import NamedTuple

import numpy as np

from companion.control import _validate as chk

__all__ = ["SuccessCheck", "SuccessResult", "Tolerances", "describe_result", "failed_checks",
           "judge", "landing_success", "score_touchdown"]


class SuccessCheck(IntEnum):
    """Conditions of the success function (column order of :class:`SuccessResult`)."""

    LEGS_ZONE = 0
    """The conductor is inside the legs zone (not the cage, arms or body)."""
    ROLL = 1
    ROLL_RATE = 2
    SPEED = 3
    """|v| (3-D) below the tolerance."""
    VEL_DIRECTION = 4
    """Cross-section velocity within the tolerance of the direction to the conductor."""
    YAW_ERR = 5
    YAW_RATE = 6


@dataclass(frozen=True, slots=True)
class Tolerances:
    """Success tolerances (DESIGN.md defaults; every one configurable).

    Attributes:
        roll_rad: |roll| limit, rad. Default 0.08.
        roll_rate_rad_s: |roll rate| limit, rad/s. Default 0.08.
        speed_m_s: |v| limit, m/s. Default 0.2.
        vel_direction_rad: angle between the cross-section velocity and the direction to
            the conductor, rad. Default 0.5 (DESIGN.md gives no number: to be set by the
            study).
        direction_min_speed_m_s: below this cross-section speed the direction check
            passes, m/s. Default 0.02.
        yaw_err_rad: |yaw error| limit, rad. Default 0.1.
        yaw_rate_rad_s: |yaw rate| limit, rad/s. Default 0.1.
    """

    roll_rad: float = 0.08
    roll_rate_rad_s: float = 0.08
    speed_m_s: float = 0.2
    vel_direction_rad: float = 0.5
    direction_min_speed_m_s: float = 0.02
    yaw_err_rad: float = 0.1
    yaw_rate_rad_s: float = 0.1
    limits: np.ndarray = field(init=False, repr=False, compare=False)
    """(C,) limit per :class:`SuccessCheck` (LEGS_ZONE: 0.5 on a 0/1 "outside" value)."""

    def __post_init__(self) -> None:
        for name in ("roll_rad", "roll_rate_rad_s", "speed_m_s", "yaw_err_rad",
                     "yaw_rate_rad_s"):
            object.__setattr__(self, name, chk.positive(name, getattr(self, name)))
        object.__setattr__(self, "vel_direction_rad",
                           chk.in_range("vel_direction_rad", self.vel_direction_rad, 0.0, np.pi))
        object.__setattr__(self, "direction_min_speed_m_s",
                           chk.non_negative("direction_min_speed_m_s",
                                          self.direction_min_speed_m_s))
        lim = np.array([0.5, self.roll_rad, self.roll_rate_rad_s, self.speed_m_s,
                        self.vel_direction_rad, self.yaw_err_rad, self.yaw_rate_rad_s])
        lim.setflags(write=False)
        object.__setattr__(self, "limits", lim)


class SuccessResult(NamedTuple):
    """Per-trajectory verdict and its reasons.

    Attributes:
        success: (N,) bool, every check passed.
        passed: (N, C) bool per :class:`SuccessCheck`.
        value: (N, C) the judged value (LEGS_ZONE: 1.0 when the conductor is *outside*).
        limit: (C,) the tolerance of each check.
    """

    success: np.ndarray
    passed: np.ndarray
    value: np.ndarray
    limit: np.ndarray


def landing_success(
    tol: Tolerances, *, cable_in_legs_zone: np.ndarray, roll_rad: np.ndarray,
    roll_rate_rad_s: np.ndarray, x_rate_m_s: np.ndarray, y_rate_m_s: np.ndarray,
    h_rate_m_s: np.ndarray, y_m: np.ndarray, h_m: np.ndarray, yaw_err_rad: np.ndarray,
    yaw_rate_rad_s: np.ndarray,
) -> SuccessResult:
    """Score N landings at contact. Every argument has shape (N,) (scalars broadcast).

    Args:
        tol: tolerances.
        cable_in_legs_zone: the conductor is inside the legs zone at contact.
        roll_rad, roll_rate_rad_s: attitude at contact.
        x_rate_m_s, y_rate_m_s, h_rate_m_s: cable-frame velocity (along, lateral, up).
        y_m, h_m: drone position in the cable frame (lateral offset, height above).
        yaw_err_rad, yaw_rate_rad_s: heading − conductor direction and its rate.

    Returns:
        :class:`SuccessResult`. NaN inputs fail the checks they enter.
    """
    legs, roll, p, vx, vy, vh, y, h, yaw, r = np.broadcast_arrays(
        np.asarray(cable_in_legs_zone, dtype=bool), roll_rad, roll_rate_rad_s, x_rate_m_s,
        y_rate_m_s, h_rate_m_s, y_m, h_m, yaw_err_rad, yaw_rate_rad_s)
    # Angle between (ẏ, ḣ) and the direction to the conductor (−y, −h).
    cross = vy * -h - vh * -y
    dot = vy * -y + vh * -h
    angle = np.arctan2(np.abs(cross), dot)
    return judge(tol, legs, roll, p, np.sqrt(vx * vx + vy * vy + vh * vh), angle,
                 np.hypot(vy, vh), yaw, r)


def judge(tol: Tolerances, cable_in_legs_zone: np.ndarray, roll_rad: np.ndarray,
          roll_rate_rad_s: np.ndarray, speed_m_s: np.ndarray, direction_rad: np.ndarray,
          cross_speed_m_s: np.ndarray, yaw_err_rad: np.ndarray, yaw_rate_rad_s: np.ndarray,
          ) -> SuccessResult:
    """The checks on already-derived quantities (shapes broadcast to (N,)).

    ``direction_rad``: angle between the cross-section velocity and the direction to the
    conductor; ignored (passes) when ``cross_speed_m_s`` is below
    ``tol.direction_min_speed_m_s``.
    """
    legs = np.asarray(cable_in_legs_zone, dtype=bool)
    angle = np.where(np.asarray(cross_speed_m_s) < tol.direction_min_speed_m_s, 0.0,
                     direction_rad)
    value = np.stack(np.broadcast_arrays(
        (~legs).astype(np.float64), np.abs(roll_rad), np.abs(roll_rate_rad_s),
        np.abs(speed_m_s), angle, np.abs(yaw_err_rad), np.abs(yaw_rate_rad_s)), axis=-1)
    passed = value < tol.limits
    d = SuccessCheck.VEL_DIRECTION
    passed[..., d] = value[..., d] <= tol.limits[d]
    return SuccessResult(np.asarray(passed.all(-1)), passed, value, tol.limits)


def score_touchdown(td: object, tol: Tolerances | None = None) -> tuple[bool, str]:
    """Adapter for ``sim_bridge.touchdown``: score one duck-typed ``TouchdownState``.

    Reads ``part`` (its ``name`` must be ``"LEGS_ZONE"`` for the legs check), ``roll_rad``,
    ``roll_rate_rad_s``, ``speed_m_s`` (3-D), ``velocity_to_cable_rad`` (angle of the
    cross-section velocity from the direction to the cable; NaN at zero speed),
    ``yaw_error_rad``, ``yaw_rate_rad_s`` and, when present, ``cross_speed_m_s``: the
    speed in the conductor's cross-section (body y, z), which decides, as in
    :func:`landing_success`, whether the direction check applies (below
    ``tol.direction_min_speed_m_s`` it passes: motion along the cable points nowhere in
    the cross-section). Without ``cross_speed_m_s`` the 3-D speed stands in for it, an
    upper bound: the verdict can then only be stricter than :func:`landing_success`'s.
    Returns (success, reason text).
    """
    t = tol if tol is not None else Tolerances()
    speed = float(td.speed_m_s)  # type: ignore[attr-defined]
    cross = float(getattr(td, "cross_speed_m_s", speed))
    res = judge(t, np.array([getattr(td.part, "name", "") == "LEGS_ZONE"]),  # type: ignore[attr-defined]
                np.array([float(td.roll_rad)]),  # type: ignore[attr-defined]
                np.array([float(td.roll_rate_rad_s)]),  # type: ignore[attr-defined]
                np.array([speed]),
                np.array([float(td.velocity_to_cable_rad)]),  # type: ignore[attr-defined]
                np.array([cross]),
                np.array([float(td.yaw_error_rad)]),  # type: ignore[attr-defined]
                np.array([float(td.yaw_rate_rad_s)]))  # type: ignore[attr-defined]
    return bool(res.success[0]), describe_result(res)


def describe_result(result: SuccessResult, index: int = 0) -> str:
    """"success" or "failed: ROLL 0.120 >= 0.080, VEL_DIRECTION 0.600 > 0.500, ..." for
    trajectory ``index`` (each check's comparison as :func:`judge` fails it: ``>=`` for
    the strict tolerances, ``>`` for VEL_DIRECTION, which passes at its limit)."""
    bad = failed_checks(result, index)
    if not bad:
        return "success"
    return "failed: " + ", ".join(
        "LEGS_ZONE (not in the legs zone)" if c == SuccessCheck.LEGS_ZONE
        else f"{c.name} {result.value[index, c]:.3f} "
             f"{'>' if c == SuccessCheck.VEL_DIRECTION else '>='} {result.limit[c]:.3f}"
        for c in bad)


def failed_checks(result: SuccessResult, index: int = 0) -> tuple[SuccessCheck, ...]:
    """The checks trajectory ``index`` failed (empty when it succeeded)."""
    return tuple(c for c in SuccessCheck if not result.passed[index, c])
