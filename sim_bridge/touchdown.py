"""What the drone looked like when a conductor first touched it, and the landing verdict.

``touchdown_state`` turns the physics core's latched first-contact snapshot (the rigid
body at the tick of first cable contact) into the quantities the study's success
function is defined on (DESIGN.md "Success function"): the part that touched, roll and
roll rate, speed, the velocity's angle from the direction of the cable, yaw error from the
conductor and yaw rate. ``score`` asks the companion's success function
(``companion.control.success``) for the verdict when it is installed: the sim never keeps
its own copy of the criteria (DESIGN.md: one control implementation). Without it the
verdict is ``None`` ("unscored") and the quantities are still reported.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sim_bridge.physics.cable import CableParams, ContactPart, conductor_poses_body
from sim_bridge.physics.quat import rotate_inv_t, to_euler_t

__all__ = ["TouchdownState", "load_scorer", "touchdown_state"]


@dataclass(frozen=True, slots=True)
class TouchdownState:
    """The vehicle at first cable contact (SI; body FRD for the cable pose)."""

    part: ContactPart
    conductor: int
    t_s: float
    roll_rad: float
    roll_rate_rad_s: float
    speed_m_s: float
    velocity_to_cable_rad: float
    """Angle between the velocity and the direction from the CoM to the cable (0: straight
    at it); NaN at zero speed."""
    yaw_error_rad: float
    """Conductor yaw in the body frame (0: aligned), (−π/2, π/2]."""
    yaw_rate_rad_s: float
    cable_y_m: float
    cable_z_m: float
    cross_speed_m_s: float
    """Speed in the body's cross-section (y, z: across and down onto the conductor), m/s;
    the velocity direction is judged on it (motion along the conductor says nothing)."""

    def summary(self) -> str:
        """One line for the log and a STATUSTEXT (≤ 50 characters)."""
        return (f"TD v{self.speed_m_s:.2f} r{self.roll_rad:+.2f} "
                f"rr{self.roll_rate_rad_s:+.2f} y{self.yaw_error_rad:+.2f} "
                f"yr{self.yaw_rate_rad_s:+.2f}")[:50]


def touchdown_state(cable: CableParams, rb: np.ndarray, part: int, conductor: int,
                    t_s: float) -> TouchdownState:
    """Quantities of the 13-state rigid-body snapshot ``rb`` at first contact."""
    qw, qx, qy, qz = (float(v) for v in rb[6:10])
    roll, _, _ = to_euler_t(qw, qx, qy, qz)
    p, _, r = (float(v) for v in rb[10:13])
    vel = np.asarray(rb[3:6], dtype=np.float64)
    speed = float(np.linalg.norm(vel))
    poses = conductor_poses_body(cable, np.asarray(rb[0:3])[None, :],
                                 np.asarray(rb[6:10])[None, :])
    j = conductor if conductor >= 0 else 0
    y_b, z_b, yaw_b = (float(v) for v in poses[0, j, :3])
    vb = rotate_inv_t(qw, qx, qy, qz, float(vel[0]), float(vel[1]), float(vel[2]))
    to_cable = math.nan
    if speed > 1e-6 and math.isfinite(y_b) and math.hypot(y_b, z_b) > 1e-6:
        cos_a = (vb[1] * y_b + vb[2] * z_b) / (math.hypot(vb[1], vb[2]) * math.hypot(y_b, z_b)
                                               + 1e-12)
        to_cable = math.acos(max(-1.0, min(1.0, cos_a)))
    return TouchdownState(ContactPart(int(part)), int(conductor), t_s, roll, p, speed,
                          to_cable, yaw_b, r, y_b, z_b, math.hypot(vb[1], vb[2]))


Scorer = Callable[[TouchdownState], tuple[bool, str]]


def load_scorer() -> Scorer | None:
    """The companion's success function adapted to ``TouchdownState``, if installed.

    Looks for ``companion.control.success.score_touchdown(state) -> (ok, reason)``
    (a thin adapter the control package is expected to offer); None when absent.
    """
    try:
        mod = importlib.import_module("companion.control.success")
    except ImportError:
        return None
    fn = getattr(mod, "score_touchdown", None)
    return fn if callable(fn) else None
