"""Per-link message scheduling: SET_MESSAGE_INTERVAL and REQUEST_DATA_STREAM.

Intervals apply per link (as in ArduPilot, where each channel has its own). A fresh link
streams nothing but HEARTBEAT at 1 Hz until someone asks. ``REQUEST_DATA_STREAM`` sets
every message of a Copter stream group (``ArduCopter/GCS_Mavlink.cpp``
``STREAM_*_msgs``, limited to the messages this FCU builds); the latest request for a
message wins, whichever way it came. Times are simulation seconds.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from sim_bridge.fcu.wire import mavlink as mav

__all__ = ["DEFAULT_INTERVALS_S", "MAX_INTERVAL_S", "MAX_RATE_HZ", "STREAM_GROUPS",
           "Scheduler"]

MAX_RATE_HZ = 400.0
"""Fastest stream rate (the 400 Hz loop); the world step may cap it further."""

MAX_INTERVAL_S = 60.0
"""Slowest stream interval (ArduPilot caps SET_MESSAGE_INTERVAL at 60 s)."""

MAX_STREAM_RATE_HZ = 50.0
"""``SRx_*`` stream rates are limited to 50 Hz."""

DEFAULT_INTERVALS_S: dict[int, float] = {mav.MAVLINK_MSG_ID_HEARTBEAT: 1.0}

STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    mav.MAV_DATA_STREAM_RAW_SENSORS: (),
    mav.MAV_DATA_STREAM_EXTENDED_STATUS: (mav.MAVLINK_MSG_ID_SYS_STATUS,
                                          mav.MAVLINK_MSG_ID_GPS_RAW_INT),
    mav.MAV_DATA_STREAM_RC_CHANNELS: (mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,
                                      mav.MAVLINK_MSG_ID_RC_CHANNELS),
    mav.MAV_DATA_STREAM_RAW_CONTROLLER: (),
    mav.MAV_DATA_STREAM_POSITION: (mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                                   mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    mav.MAV_DATA_STREAM_EXTRA1: (mav.MAVLINK_MSG_ID_ATTITUDE,),
    mav.MAV_DATA_STREAM_EXTRA2: (mav.MAVLINK_MSG_ID_VFR_HUD,),
    mav.MAV_DATA_STREAM_EXTRA3: (mav.MAVLINK_MSG_ID_WIND, mav.MAVLINK_MSG_ID_SYSTEM_TIME,
                                 mav.MAVLINK_MSG_ID_BATTERY_STATUS,
                                 mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
                                 mav.MAVLINK_MSG_ID_VIBRATION),
}


SR_STREAM_IDS: dict[str, int] = {
    "RAW_SENS": mav.MAV_DATA_STREAM_RAW_SENSORS,
    "EXT_STAT": mav.MAV_DATA_STREAM_EXTENDED_STATUS,
    "RC_CHAN": mav.MAV_DATA_STREAM_RC_CHANNELS,
    "RAW_CTRL": mav.MAV_DATA_STREAM_RAW_CONTROLLER,
    "POSITION": mav.MAV_DATA_STREAM_POSITION,
    "EXTRA1": mav.MAV_DATA_STREAM_EXTRA1,
    "EXTRA2": mav.MAV_DATA_STREAM_EXTRA2,
    "EXTRA3": mav.MAV_DATA_STREAM_EXTRA3,
}
"""``SRx_<group>`` parameter suffix → REQUEST_DATA_STREAM id (PARAMS and ADSB stream
nothing here)."""


class Scheduler:
    """Which messages are due on one link."""

    def __init__(self, supported: Iterable[int]) -> None:
        self.supported = frozenset(supported)
        self._interval: dict[int, float] = dict(DEFAULT_INTERVALS_S)
        self._next: dict[int, float] = {}

    def interval_s(self, msg_id: int) -> float | None:
        """Current interval of ``msg_id`` (None: not streamed)."""
        return self._interval.get(msg_id)

    def set_interval(self, msg_id: int, interval_s: float | None, t_s: float) -> bool:
        """Stream ``msg_id`` every ``interval_s`` (None stops it); False if unsupported."""
        if msg_id not in self.supported:
            return False
        if interval_s is None:
            self._interval.pop(msg_id, None)
            self._next.pop(msg_id, None)
            return True
        interval = min(max(float(interval_s), 1.0 / MAX_RATE_HZ), MAX_INTERVAL_S)
        self._interval[msg_id] = interval
        self._next[msg_id] = t_s
        return True

    def set_default(self, msg_id: int, t_s: float) -> bool:
        """Restore the default for ``msg_id`` (interval 0 in SET_MESSAGE_INTERVAL)."""
        return self.set_interval(msg_id, DEFAULT_INTERVALS_S.get(msg_id), t_s)

    def set_stream(self, stream_id: int, rate_hz: float, t_s: float) -> None:
        """REQUEST_DATA_STREAM: every message of the group at ``rate_hz`` (0 stops)."""
        groups = (list(STREAM_GROUPS) if stream_id == mav.MAV_DATA_STREAM_ALL
                  else [stream_id] if stream_id in STREAM_GROUPS else [])
        rate = min(rate_hz, MAX_STREAM_RATE_HZ)
        for group in groups:
            for msg_id in STREAM_GROUPS[group]:
                self.set_interval(msg_id, 1.0 / rate if rate > 0 else None, t_s)

    def due(self, t_s: float) -> list[int]:
        """Messages due at ``t_s`` (each advances to its next slot; no bursts after a gap)."""
        out = []
        for msg_id, interval in self._interval.items():
            nxt = self._next.get(msg_id, t_s)
            if t_s + 1e-9 >= nxt:
                out.append(msg_id)
                nxt += interval
                if nxt <= t_s:
                    nxt = t_s + interval
                self._next[msg_id] = nxt
        return out

    def interval_us(self, msg_id: int) -> int:
        """For MESSAGE_INTERVAL: µs, −1 if not streamed, 0 if not supported."""
        if msg_id not in self.supported:
            return 0
        interval = self._interval.get(msg_id)
        return -1 if interval is None else round(interval * 1e6)


def rate_from_interval_us(interval_us: float) -> float | None:
    """SET_MESSAGE_INTERVAL param2 (>0 µs) → seconds; NaN/≤0 → None."""
    if not math.isfinite(interval_us) or interval_us <= 0:
        return None
    return interval_us * 1e-6
