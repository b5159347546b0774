"""ArduPilot Copter flight modes: numbers and the properties the fake FCU acts on.

One table (``MODE_TABLE``) says, per implemented mode, whether arming is allowed in it,
whether it needs a position estimate, whether the pilot's throttle is manual, and whether
HEARTBEAT's ``MAV_MODE_FLAG_GUIDED_ENABLED`` is set (ArduCopter ``GCS_MAVLINK_Copter::
base_mode``). Mode numbers not in the table are refused as ArduPilot refuses unknown
ones ("No such mode").
"""

from __future__ import annotations

from enum import IntEnum
from typing import NamedTuple

__all__ = ["MODE_TABLE", "CopterMode", "ModeInfo"]


class CopterMode(IntEnum):
    """``HEARTBEAT.custom_mode`` numbers of ArduCopter (``Mode::Number``)."""

    STABILIZE = 0
    ALT_HOLD = 2
    GUIDED = 4
    LOITER = 5
    RTL = 6
    LAND = 9
    BRAKE = 17


class ModeInfo(NamedTuple):
    """What the FCU needs to know about a mode."""

    allows_arming: bool
    requires_position: bool
    manual_throttle: bool
    guided_flag: bool
    """HEARTBEAT base_mode carries MAV_MODE_FLAG_GUIDED_ENABLED in this mode."""


MODE_TABLE: dict[CopterMode, ModeInfo] = {
    CopterMode.STABILIZE: ModeInfo(True, False, True, False),
    CopterMode.ALT_HOLD: ModeInfo(True, False, False, False),
    CopterMode.GUIDED: ModeInfo(True, True, False, True),
    CopterMode.LOITER: ModeInfo(True, True, False, True),
    CopterMode.RTL: ModeInfo(False, True, False, True),
    CopterMode.LAND: ModeInfo(False, False, False, False),
    CopterMode.BRAKE: ModeInfo(False, True, False, True),
}
