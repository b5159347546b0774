"""Which conductor the companion follows, and its latest measurement in the body frame.

The pilot selects a conductor id, or leaves the choice to the tracker ("auto": the nearest
tracked conductor, kept until it is lost, so the estimate never jumps between
conductors). A landing locks the choice. Conductors below ``min_quality`` are not
tracked. A scan without the followed conductor keeps its last measurement (with a
growing age, the state machine's staleness rule applies) and counts a miss; after
``lost_after_scans`` misses in a row it is lost. The LiDAR's mounting offset is removed
here: the conductor is moved from the sensor origin to the body origin, along its own
direction (``y_body = y + offset_y − offset_x tan(yaw)``, ``z_body = z + offset_z``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.links.cable_pose import CablePose, Conductor

__all__ = ["CableTracker", "TrackedMeasurement"]


@dataclass(frozen=True, slots=True)
class TrackedMeasurement:
    """The followed conductor in the body frame (body origin), with its measurement time."""

    conductor_id: int
    y_frd_m: float
    z_frd_m: float
    yaw_frd_rad: float
    quality: float
    t_meas_s: float
    seq: int
    timeline: int


class CableTracker:
    """Conductor selection and the followed conductor's last measurement."""

    def __init__(self, *, min_quality: float = 0.3, lost_after_scans: int = 3,
                 lidar_offset_frd_m: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        self.min_quality = min_quality
        self.lost_after_scans = lost_after_scans
        self.offset = lidar_offset_frd_m
        self.selected_id: int | None = None
        """The pilot's choice (None: auto)."""
        self.following_id: int | None = None
        self.locked = False
        self.last: TrackedMeasurement | None = None
        self.misses = 0
        self.seen_ids: tuple[int, ...] = ()
        self._last_seq: tuple[int, int] | None = None
        self.switches = 0

    @property
    def lost(self) -> bool:
        """The followed conductor is missing from the last ``lost_after_scans`` scans."""
        return self.last is None or self.misses >= self.lost_after_scans

    def select(self, conductor_id: int | None) -> None:
        """The pilot's selection (None: auto). Forgets the current measurement."""
        self.selected_id = conductor_id
        self._follow(conductor_id)

    def lock(self) -> None:
        """Keep following the current conductor whatever happens (a landing runs)."""
        self.locked = True

    def unlock(self) -> None:
        """End of a landing: the selection rules apply again."""
        self.locked = False

    def _follow(self, conductor_id: int | None) -> None:
        if conductor_id != self.following_id:
            self.following_id = conductor_id
            self.last = None
            self.misses = 0
            self.switches += 1

    def _usable(self, c: Conductor) -> bool:
        return c.quality >= self.min_quality

    def update(self, pose: CablePose | None) -> bool:
        """Take the newest accepted scan into account; True if the conductor changed."""
        if pose is None or (pose.seq, pose.timeline) == self._last_seq:
            return False
        self._last_seq = (pose.seq, pose.timeline)
        usable = [c for c in pose.conductors if self._usable(c)]
        self.seen_ids = tuple(c.id for c in usable)
        before = self.following_id
        if not self.locked:
            if self.selected_id is not None:
                self._follow(self.selected_id)
            elif self.following_id is None or self.lost:
                best = min(usable, key=lambda c: math.hypot(c.y_frd_m, c.z_frd_m), default=None)
                self._follow(best.id if best is not None else None)
        target = next((c for c in usable if c.id == self.following_id), None)
        if target is None:
            self.misses += 1
        else:
            self.misses = 0
            ox, oy, oz = self.offset
            y = target.y_frd_m + oy - ox * math.tan(target.yaw_frd_rad)
            self.last = TrackedMeasurement(target.id, y, target.z_frd_m + oz,
                                           target.yaw_frd_rad, target.quality, pose.t_meas_s,
                                           pose.seq, pose.timeline)
        return self.following_id != before
