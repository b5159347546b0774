"""Is the cable feed telling the truth? Motion consistency between scans and velocity.

A cable feed can fail by freezing (fresh stamps, repeated or slowly drifting values)
rather than by stopping. The validator catches bit-identical repeats; this check catches
the rest: over a sliding window the measured displacement of the conductor in the
cable frame must match what the autopilot's own velocity says the drone moved. The
check only judges when the drone moved at least ``min_motion_m`` (a hovering drone
proves nothing), and allows ``tolerance_m + tolerance_fraction · motion``. It fails
after ``consecutive`` inconsistent scans in a row. Pure: times are passed in.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple

__all__ = ["MotionCheck", "MotionConsistency", "MotionParams"]


@dataclass(frozen=True, slots=True)
class MotionParams:
    """Window and tolerances."""

    window_s: float = 1.0
    min_motion_m: float = 0.15
    tolerance_m: float = 0.1
    tolerance_fraction: float = 0.5
    consecutive: int = 3


class MotionCheck(NamedTuple):
    """Latest verdict: measured and velocity-integrated displacement over the window."""

    ok: bool
    measured_m: float
    predicted_m: float
    judged: bool


class _Sample(NamedTuple):
    t_s: float
    y_m: float
    h_m: float
    int_y_m: float
    int_h_m: float


class MotionConsistency:
    """Feed it each tick's cable-frame rates and each new scan's levelled position."""

    def __init__(self, params: MotionParams | None = None) -> None:
        self.params = params or MotionParams()
        self.reset()

    def reset(self) -> None:
        """Forget the window (new conductor, new attempt)."""
        self._int_y = 0.0
        self._int_h = 0.0
        self._t_s: float | None = None
        self._scans: deque[_Sample] = deque()
        self._bad = 0
        self.last = MotionCheck(True, 0.0, 0.0, False)

    @property
    def ok(self) -> bool:
        """Not (yet) declared inconsistent."""
        return self._bad < self.params.consecutive

    def integrate(self, t_s: float, y_rate_m_s: float, h_rate_m_s: float) -> None:
        """Integrate the velocity-derived cable-frame rates up to ``t_s``."""
        if not (math.isfinite(y_rate_m_s) and math.isfinite(h_rate_m_s)):
            return
        if self._t_s is not None:
            dt = min(max(t_s - self._t_s, 0.0), 0.5)
            self._int_y += y_rate_m_s * dt
            self._int_h += h_rate_m_s * dt
        self._t_s = t_s

    def scan(self, t_s: float, y_m: float, h_m: float) -> MotionCheck:
        """A new scan measured at ``t_s`` (levelled, cable frame); returns the verdict."""
        if not (math.isfinite(y_m) and math.isfinite(h_m)):
            return self.last
        p = self.params
        self._scans.append(_Sample(t_s, y_m, h_m, self._int_y, self._int_h))
        while self._scans and self._scans[0].t_s < t_s - p.window_s:
            self._scans.popleft()
        first, last = self._scans[0], self._scans[-1]
        if last.t_s - first.t_s < 0.5 * p.window_s:
            self.last = MotionCheck(self.ok, 0.0, 0.0, False)
            return self.last
        meas = math.hypot(last.y_m - first.y_m, last.h_m - first.h_m)
        pred_y, pred_h = last.int_y_m - first.int_y_m, last.int_h_m - first.int_h_m
        pred = math.hypot(pred_y, pred_h)
        if pred < p.min_motion_m:
            self._bad = 0
            self.last = MotionCheck(True, meas, pred, False)
            return self.last
        err = math.hypot((last.y_m - first.y_m) - pred_y, (last.h_m - first.h_m) - pred_h)
        if err > p.tolerance_m + p.tolerance_fraction * pred:
            self._bad += 1
        else:
            self._bad = 0
        self.last = MotionCheck(self.ok, meas, pred, True)
        return self.last
