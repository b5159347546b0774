"""Latest autopilot telemetry, as immutable snapshots that carry their receive time.

``TelemetryStore.apply(events)`` is all the MAVLink link's callback does: it keeps the
newest event of each kind, counts arrivals per message for the rate watch, notes mode
changes, and keeps the last COMMAND_ACKs and STATUSTEXTs. Decisions are made elsewhere
(the control loop reads the store); ages are ``now − event.t_s``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from companion.links.endpoint import (
    Attitude,
    CommandAck,
    EkfStatus,
    Event,
    ExtendedSysState,
    Heartbeat,
    LocalPosition,
    RcChannels,
    StatusText,
    SysStatus,
    Wind,
)

__all__ = ["RateMeter", "TelemetryStore", "age_s"]

_TRACKED = {Heartbeat: "HEARTBEAT", Attitude: "ATTITUDE", LocalPosition: "LOCAL_POSITION_NED",
            RcChannels: "RC_CHANNELS", Wind: "WIND", SysStatus: "SYS_STATUS",
            EkfStatus: "EKF_STATUS_REPORT", ExtendedSysState: "EXTENDED_SYS_STATE"}


def age_s(event: object | None, now_s: float) -> float:
    """Age of a snapshot (inf when there is none)."""
    t = getattr(event, "t_s", None)
    return math.inf if t is None else now_s - t


class RateMeter:
    """Arrival rate over a sliding window."""

    def __init__(self, window_s: float = 2.0) -> None:
        self.window_s = window_s
        self._times: deque[float] = deque()

    def add(self, t_s: float) -> None:
        self._times.append(t_s)
        self._trim(t_s)

    def _trim(self, now_s: float) -> None:
        while self._times and self._times[0] < now_s - self.window_s:
            self._times.popleft()

    def rate_hz(self, now_s: float) -> float:
        """Messages per second over the window ending now (0 with fewer than two)."""
        self._trim(now_s)
        if len(self._times) < 2:
            return 0.0
        span = max(now_s - self._times[0], self._times[-1] - self._times[0])
        return (len(self._times) - 1) / span if span > 0 else 0.0


@dataclass
class TelemetryStore:
    """Newest telemetry of each kind (None until the first)."""

    heartbeat: Heartbeat | None = None
    attitude: Attitude | None = None
    local_position: LocalPosition | None = None
    rc: RcChannels | None = None
    wind: Wind | None = None
    sys_status: SysStatus | None = None
    ekf: EkfStatus | None = None
    ext_state: ExtendedSysState | None = None
    mode_changed_t_s: float = -math.inf
    acks: deque[CommandAck] = field(default_factory=lambda: deque(maxlen=32))
    statustexts: deque[StatusText] = field(default_factory=lambda: deque(maxlen=32))
    statustext_total: int = 0
    rates: dict[str, RateMeter] = field(default_factory=dict)

    def apply(self, events: list[Event]) -> None:
        """Store a chunk's events (called by the MAVLink link)."""
        for ev in events:
            name = _TRACKED.get(type(ev))
            if name is not None:
                meter = self.rates.get(name)
                if meter is None:
                    meter = self.rates[name] = RateMeter()
                meter.add(ev.t_s)
            match ev:
                case Heartbeat():
                    prev = self.heartbeat
                    if prev is None or prev.custom_mode != ev.custom_mode:
                        self.mode_changed_t_s = ev.t_s
                    self.heartbeat = ev
                case Attitude():
                    self.attitude = ev
                case LocalPosition():
                    self.local_position = ev
                case RcChannels():
                    self.rc = ev
                case Wind():
                    self.wind = ev
                case SysStatus():
                    self.sys_status = ev
                case EkfStatus():
                    self.ekf = ev
                case ExtendedSysState():
                    self.ext_state = ev
                case CommandAck():
                    self.acks.append(ev)
                case StatusText():
                    self.statustexts.append(ev)
                    self.statustext_total += 1

    def rate_hz(self, name: str, now_s: float) -> float:
        """Measured rate of a message, Hz."""
        meter = self.rates.get(name)
        return 0.0 if meter is None else meter.rate_hz(now_s)

    def last_ack(self, command: int, since_s: float) -> CommandAck | None:
        """Newest ACK of ``command`` received at or after ``since_s``."""
        for ack in reversed(self.acks):
            if ack.t_s < since_s:
                break
            if ack.command == command:
                return ack
        return None
