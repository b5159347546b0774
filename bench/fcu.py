"""Benchmark of the fake FCU: real-time 400 Hz physics plus telemetry to two clients.

Runs ``python -m sim_bridge`` as its own process (hovering armed in GUIDED above the
conductor, the LiDAR publishing if ``--mqtt`` is given), connects two MAVLink clients over
TCP like the field setup — a companion (sysid 1, compid 191: ATTITUDE and
LOCAL_POSITION_NED at 50 Hz, RC_CHANNELS 10 Hz, WIND/SYS_STATUS/EKF_STATUS_REPORT
2-5 Hz, velocity setpoints at 20 Hz) and a ground station (sysid 255:
REQUEST_DATA_STREAM ALL at 10 Hz) — and measures, over the measurement window:

* the sim process's CPU share of one core (``psutil``: user + system time / wall);
* the world loop's period p50/p99 (the sim's own ``sim.loop_stats`` log event);
* the message rates the clients actually receive;
* for comparison, the period p50/p99 of a bare ``asyncio.sleep`` loop at the same rate on
  this machine (the platform's own timer jitter, which the sim's loop cannot beat).

The last line is ``{"bench": "fcu", "figures": {...}}``. Target: ≤ 25 % of one core.

    .venv/bin/python bench/fcu.py [--seconds 20] [--loop-hz 100] [--mqtt 127.0.0.1:1883]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import socket
import sys
import time
from collections import Counter
from typing import Any

import psutil

from sim_bridge.fcu.wire import Codec
from sim_bridge.fcu.wire import mavlink as mav

COMPANION_RATES_HZ = {
    mav.MAVLINK_MSG_ID_ATTITUDE: 50, mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 50,
    mav.MAVLINK_MSG_ID_RC_CHANNELS: 10, mav.MAVLINK_MSG_ID_WIND: 5,
    mav.MAVLINK_MSG_ID_SYS_STATUS: 2, mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 2,
    mav.MAVLINK_MSG_ID_BATTERY_STATUS: 1, mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2,
}


class Client:
    """A TCP MAVLink client that counts what it receives."""

    def __init__(self, sysid: int, compid: int) -> None:
        self.codec = Codec(sysid, compid)
        self.f = self.codec.mav
        self.counts: Counter[str] = Counter()
        self.writer: asyncio.StreamWriter | None = None

    async def connect(self, port: int) -> asyncio.Task[None]:
        async with asyncio.timeout(30):
            while True:
                try:
                    reader, self.writer = await asyncio.open_connection("127.0.0.1", port)
                    break
                except OSError:
                    await asyncio.sleep(0.2)  # the sim process is still starting
        return asyncio.get_running_loop().create_task(self._read(reader))

    async def _read(self, reader: asyncio.StreamReader) -> None:
        with contextlib.suppress(ConnectionError):  # the sim goes away at the end
            while data := await reader.read(65536):
                for msg in self.codec.decode(data):
                    self.counts[msg.get_type()] += 1

    def send(self, msg: Any) -> None:
        assert self.writer is not None
        self.writer.write(self.codec.encode(msg))

    def command(self, cmd: int, *p: float) -> None:
        params = [float(v) for v in p] + [0.0] * (7 - len(p))
        self.send(self.f.command_long_encode(1, 1, cmd, 0, *params))


async def _companion_loop(c: Client, stop: asyncio.Event) -> None:
    hb = c.f.heartbeat_encode(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0,
                              mav.MAV_STATE_ACTIVE)
    k = 0
    while not stop.is_set():
        if k % 20 == 0:
            c.send(hb)
        if k % 100 == 0:  # re-assert the intervals every 5 s, as DESIGN.md asks
            for msg_id, hz in COMPANION_RATES_HZ.items():
                c.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)
        c.send(c.f.set_position_target_local_ned_encode(
            0, 1, 1, mav.MAV_FRAME_BODY_OFFSET_NED, 1479, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0))
        k += 1
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(0.05):
                await stop.wait()


async def _gcs_loop(c: Client, stop: asyncio.Event) -> None:
    hb = c.f.heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    c.send(c.f.request_data_stream_encode(1, 1, mav.MAV_DATA_STREAM_ALL, 10, 1))
    while not stop.is_set():
        c.send(hb)
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(1.0):
                await stop.wait()


async def _baseline(loop_hz: int, seconds: float = 5.0) -> tuple[float, float]:
    """p50, p99 (ms) of a deadline-paced bare asyncio.sleep loop at ``loop_hz``."""
    period = 1.0 / loop_hz
    deadline = last = time.monotonic()
    periods = []
    for _ in range(round(seconds * loop_hz)):
        deadline += period
        await asyncio.sleep(max(deadline - time.monotonic(), 0.0))
        now = time.monotonic()
        periods.append(now - last)
        last = now
    periods.sort()
    return (periods[len(periods) // 2] * 1e3, periods[int(0.99 * len(periods))] * 1e3)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def run(seconds: float, loop_hz: int, mqtt: str | None) -> dict[str, float]:
    base_p50, base_p99 = await _baseline(loop_hz)
    port = _free_port()
    cmd = [sys.executable, "-m", "sim_bridge", "--tcp", f"127.0.0.1:{port}", "--udp-out",
           "none", "--mqtt", mqtt or "none", "--loop-hz", str(loop_hz),
           "--start-above-cable", "1.0,2.0", "--wind-kmh", "15", "--sigma-kmh", "3.6",
           "--log-json", "--stats-interval-s", str(seconds), "--vehicle", "bench"]
    proc = await asyncio.create_subprocess_exec(
        *cmd, stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.PIPE,
        env={**os.environ, "PYTHONUNBUFFERED": "1"})
    stats: list[dict[str, Any]] = []

    async def read_log() -> None:
        assert proc.stderr is not None
        while line := await proc.stderr.readline():
            with contextlib.suppress(ValueError):
                event = json.loads(line)
                if event.get("event") == "sim.loop_stats":
                    stats.append(event)

    log_task = asyncio.get_running_loop().create_task(read_log())
    companion, gcs = Client(1, 191), Client(255, 190)
    stop = asyncio.Event()
    readers = [await companion.connect(port), await gcs.connect(port)]
    loops = [asyncio.get_running_loop().create_task(_companion_loop(companion, stop)),
             asyncio.get_running_loop().create_task(_gcs_loop(gcs, stop))]
    ps = psutil.Process(proc.pid)
    async def next_stats(n: int) -> None:
        async with asyncio.timeout(seconds * 2 + 60):
            while len(stats) < n:
                await asyncio.sleep(0.05)  # polling the log reader's list, with a deadline

    try:
        await next_stats(1)  # the first window is the warm-up (start-up, clients joining)
        for c in (companion, gcs):
            c.counts.clear()
        cpu0, t0 = ps.cpu_times(), time.monotonic()
        await next_stats(2)  # the measured window: same span as the sim's own stats
        cpu1, t1 = ps.cpu_times(), time.monotonic()
    finally:
        stop.set()
        for task in loops:
            with contextlib.suppress(asyncio.CancelledError):
                await task
        proc.terminate()
        async with asyncio.timeout(10):
            await proc.wait()
        for task in (*readers, log_task):
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
    wall = t1 - t0
    cpu = (cpu1.user - cpu0.user) + (cpu1.system - cpu0.system)
    window = stats[-1]
    figures = {
        "cpu_share_pct": round(100.0 * cpu / wall, 2),
        "period_p50_ms": window["period_p50_ms"],
        "period_p99_ms": window["period_p99_ms"],
        "period_max_ms": window["period_max_ms"],
        "loop_hz": loop_hz,
        "physics_hz": 400,
        "wall_s": round(wall, 2),
        "overruns": window["overruns"],
        "companion_msgs_per_s": round(sum(companion.counts.values()) / wall, 1),
        "gcs_msgs_per_s": round(sum(gcs.counts.values()) / wall, 1),
        "companion_attitude_hz": round(companion.counts["ATTITUDE"] / wall, 1),
        "companion_local_position_hz": round(companion.counts["LOCAL_POSITION_NED"] / wall, 1),
        "baseline_sleep_period_p50_ms": round(base_p50, 3),
        "baseline_sleep_period_p99_ms": round(base_p99, 3),
    }
    return figures


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=20.0, help="measurement window, s")
    p.add_argument("--loop-hz", type=int, default=100, choices=(50, 100, 200, 400))
    p.add_argument("--mqtt", default=None, help="broker HOST:PORT to publish the LiDAR to")
    args = p.parse_args()
    figures = asyncio.run(run(args.seconds, args.loop_hz, args.mqtt))
    for key, value in figures.items():
        print(f"{key:>30}: {value}")
    ok = figures["cpu_share_pct"] <= 25.0
    print(f"{'target (<= 25 % of one core)':>30}: {'met' if ok else 'NOT met'}")
    print(json.dumps({"bench": "fcu", "figures": figures}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
