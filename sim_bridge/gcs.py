"""A minimal MAVLink ground station: a TCP client of the fake FCU (sysid 255, compid 190)
that arms, takes off and flies the vehicle the way a pilot's GCS would. The demo flies the
drone to the landing start with it; the end-to-end and fault tests use it as the pilot."""

from __future__ import annotations

import asyncio
import contextlib
import time
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink


class GroundStation:
    """``async with GroundStation(port) as g:`` — send commands, read the autopilot's state."""

    def __init__(self, port: int, host: str = "127.0.0.1",
                 sticks_us: tuple[int, int, int, int] | None = None) -> None:
        self.host, self.port = host, port
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True
        self.last: dict[str, Any] = {}
        self.acks: list[tuple[int, int]] = []
        self.texts: list[str] = []
        self._writer: asyncio.StreamWriter | None = None
        self._tasks: list[asyncio.Task[None]] = []
        self.sticks_us: tuple[int, int, int, int] | None = sticks_us
        """RC override of roll, pitch, throttle, yaw, µs, at 5 Hz (None: none sent)."""

    async def __aenter__(self) -> GroundStation:
        async with asyncio.timeout(5):
            reader, self._writer = await asyncio.open_connection(self.host, self.port)
        loop = asyncio.get_running_loop()
        self._tasks = [loop.create_task(self._read(reader)), loop.create_task(self._beat())]
        return self

    async def __aexit__(self, *exc: object) -> None:
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await t
        if self._writer is not None:
            self._writer.close()

    async def _read(self, reader: asyncio.StreamReader) -> None:
        while data := await reader.read(65536):
            for m in self.mav.parse_buffer(data) or []:
                if m.get_srcSystem() != 1 or m.get_srcComponent() != 1:
                    continue
                self.last[m.get_type()] = m
                if m.get_type() == "COMMAND_ACK":
                    self.acks.append((m.command, m.result))
                elif m.get_type() == "STATUSTEXT":
                    self.texts.append(m.text)

    async def _beat(self) -> None:
        k = 0
        while True:
            if k % 5 == 0:
                self.send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS,
                                                    mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0))
            if self.sticks_us is not None:            # the pilot's sticks, 5 Hz
                self.send(self.mav.rc_channels_override_encode(
                    1, 1, *self.sticks_us, *([65535] * 4), *([0] * 10)))
            k += 1
            await asyncio.sleep(0.2)

    def send(self, msg: Any) -> None:
        if self._writer is not None:
            self._writer.write(bytes(msg.pack(self.mav)))

    def command(self, cmd: int, *p: float) -> None:
        params = [float(x) for x in p] + [0.0] * (7 - len(p))
        self.send(self.mav.command_long_encode(1, 1, cmd, 0, *params))

    def set_mode(self, mode: int) -> None:
        self.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)

    def interval(self, msg_id: int, hz: float) -> None:
        self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)

    def goto_local(self, north_m: float, east_m: float, down_m: float) -> None:
        """A GUIDED position target in the EKF frame (type_mask: position only)."""
        self.send(self.mav.set_position_target_local_ned_encode(
            0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 3576, north_m, east_m, down_m,
            0, 0, 0, 0, 0, 0, 0, 0))

    def mode(self) -> int | None:
        hb = self.last.get("HEARTBEAT")
        return None if hb is None else int(hb.custom_mode)

    def armed(self) -> bool:
        hb = self.last.get("HEARTBEAT")
        return bool(hb and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def position(self) -> tuple[float, float, float] | None:
        lp = self.last.get("LOCAL_POSITION_NED")
        return None if lp is None else (float(lp.x), float(lp.y), float(lp.z))

    async def until(self, cond: Any, timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while not cond():
            if time.monotonic() > deadline:
                raise TimeoutError(f"GCS: timed out waiting for {what}")
            await asyncio.sleep(0.05)
