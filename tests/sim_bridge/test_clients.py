"""Real third-party clients fly the sim over TCP: MAVSDK (native and gRPC), MAVProxy,
pymavlink's mavutil.

The sim runs in real time (× a speed-up) in this process; the clients run their own
threads or processes, as they would against ArduPilot SITL on tcp:5760. MAVSDK's health
needs SYS_STATUS streaming, which MAVSDK never requests from ArduPilot: the sim starts with
``SR0_*`` stream rates set (``--stream-rate-hz``), as a SITL defaults file would.
"""

from __future__ import annotations

import asyncio
import contextlib
import importlib.resources
import os
import re
import sys
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import pytest

from sim_bridge.fcu.modes import CopterMode
from sim_bridge.fcu.params import SR_GROUPS
from sim_bridge.fcu.wire import mavlink as mav
from tests.companion.conftest import free_port as _free_port
from tests.sim_bridge.conftest import running_sim

pytestmark = [pytest.mark.network, pytest.mark.slow, pytest.mark.asyncio]

SPEEDUP = 4.0
STREAMS = {f"SR0_{g}": 4 for g in SR_GROUPS}


async def _first(gen: AsyncIterator[Any], pred: Any = None, timeout: float = 15.0) -> Any:
    async with asyncio.timeout(timeout):
        async for item in gen:
            if pred is None or pred(item):
                return item
    raise AssertionError("stream ended")


async def test_mavsdk_native_connects_arms_takes_off_and_lands() -> None:
    """mavsdk 4.x (native binding, asyncio API): position, attitude, health, arm,
    take-off to 4 m, land, disarm on the ground."""
    mavsdk = pytest.importorskip("mavsdk.asyncio")
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    async with running_sim(lockstep=False, speedup=SPEEDUP, gps_lock_s=1.0,
                           params=STREAMS) as sim:
        cfg = mavsdk.Configuration.create_with_component_type(
            mavsdk.ComponentType.GROUND_STATION)
        async with mavsdk.Mavsdk(cfg) as drone:
            await drone.add_any_connection(f"tcpout://127.0.0.1:{sim.tcp_ports[0]}")
            system = await drone.first_autopilot(timeout_s=10.0)
            assert system is not None
            tel, act = TelemetryAsync(system), ActionAsync(system)
            await _first(tel.subscribe_health_all_ok(), bool)
            health = await _first(tel.subscribe_health())
            assert health.is_global_position_ok
            assert health.is_home_position_ok
            assert health.is_armable
            pos = await _first(tel.subscribe_position())
            assert pos.latitude_deg == pytest.approx(-35.363261, abs=1e-4)
            att = await _first(tel.subscribe_attitude_euler())
            assert abs(att.roll_deg) < 1.0
            await act.set_takeoff_altitude(4.0)
            await act.arm()
            assert await _first(tel.subscribe_armed(), bool)
            await act.takeoff()
            up = await _first(tel.subscribe_position(), lambda p: p.relative_altitude_m > 3.6,
                              timeout=20.0)
            assert up.relative_altitude_m < 4.6
            assert await _first(tel.subscribe_in_air(), bool)
            await act.land()
            await _first(tel.subscribe_armed(), lambda a: not a, timeout=30.0)
        assert sim.world.snapshot().on_ground
        assert sim.world.fcu.autopilot.mode is CopterMode.LAND


@contextlib.asynccontextmanager
async def _mavsdk_server(address: str) -> AsyncIterator[int]:
    """The mavsdk_server binary shipped in the mavsdk-grpc wheel, on a free gRPC port."""
    binary = importlib.resources.files("mavsdk_grpc.bin") / "mavsdk_server"
    port = _free_port()
    proc = await asyncio.create_subprocess_exec(
        os.fspath(binary), "-p", str(port), address, stdout=asyncio.subprocess.DEVNULL,
        stderr=asyncio.subprocess.DEVNULL)
    try:
        yield port
    finally:
        if proc.returncode is None:
            proc.kill()
        async with asyncio.timeout(10):
            await proc.wait()


async def test_mavsdk_grpc_with_its_mavsdk_server() -> None:
    """mavsdk-grpc through the mavsdk_server its wheel ships: the same flight."""
    mavsdk_grpc = pytest.importorskip("mavsdk_grpc")
    async with running_sim(lockstep=False, speedup=SPEEDUP, gps_lock_s=1.0,
                           params=STREAMS) as sim:
        async with _mavsdk_server(f"tcpout://127.0.0.1:{sim.tcp_ports[0]}") as grpc_port:
            drone = mavsdk_grpc.System(mavsdk_server_address="127.0.0.1", port=grpc_port)
            await drone.connect()
            await _first(drone.core.connection_state(), lambda s: s.is_connected)
            await _first(drone.telemetry.health(),
                         lambda h: h.is_global_position_ok and h.is_home_position_ok)
            pos = await _first(drone.telemetry.position())
            assert pos.longitude_deg == pytest.approx(149.165230, abs=1e-4)
            att = await _first(drone.telemetry.attitude_euler())
            assert abs(att.pitch_deg) < 1.0
            await drone.action.set_takeoff_altitude(3.0)
            await drone.action.arm()
            await drone.action.takeoff()
            await _first(drone.telemetry.position(), lambda p: p.relative_altitude_m > 2.7,
                         timeout=20.0)
            await drone.action.land()
            await _first(drone.telemetry.armed(), lambda a: not a, timeout=30.0)
        assert sim.world.snapshot().on_ground


async def _read_all(stream: asyncio.StreamReader, patterns: list[str], lines: list[str],
                    timeout: float) -> dict[str, re.Match[str]]:
    """Read lines until every pattern has matched one (any order)."""
    found: dict[str, re.Match[str]] = {}
    async with asyncio.timeout(timeout):
        while len(found) < len(patterns):
            raw = await stream.readline()
            if not raw:
                raise AssertionError(f"MAVProxy exited; output: {lines[-20:]}")
            line = raw.decode(errors="replace").rstrip()
            lines.append(line)
            for pattern in patterns:
                if pattern not in found and (m := re.search(pattern, line)):
                    found[pattern] = m
    return found


async def test_mavproxy_non_interactive_changes_mode(tmp_path: Path) -> None:
    """MAVProxy --non-interactive connects, downloads the parameters and changes mode."""
    script = Path(sys.executable).with_name("mavproxy.py")
    if not script.exists():
        pytest.skip("MAVProxy is not installed")
    async with running_sim(lockstep=False, speedup=1.0, gps_lock_s=0.0) as sim:
        await sim.wait_until(lambda: sim.world.fcu.autopilot.gps_locked, timeout_s=5.0)
        proc = await asyncio.create_subprocess_exec(
            sys.executable, os.fspath(script), f"--master=tcp:127.0.0.1:{sim.tcp_ports[0]}",
            "--non-interactive", "--cmd=mode 4", f"--state-basedir={tmp_path}",
            stdin=asyncio.subprocess.DEVNULL, stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.STDOUT, cwd=tmp_path)
        lines: list[str] = []
        try:
            assert proc.stdout is not None
            found = await _read_all(proc.stdout, [
                r"Got COMMAND_ACK: DO_SET_MODE: ACCEPTED", r"Mode GUIDED",
                r"Received (\d+) parameters"], lines, timeout=30.0)
            assert int(found[r"Received (\d+) parameters"].group(1)) == len(sim.world.params)
            assert not any("fence breach" in line for line in lines)
        finally:
            if proc.returncode is None:
                proc.kill()
            async with asyncio.timeout(10):
                await proc.wait()
        assert sim.world.fcu.autopilot.mode is CopterMode.GUIDED


async def test_pymavlink_downloads_all_parameters(monkeypatch: pytest.MonkeyPatch) -> None:
    """pymavlink's mavutil (MAVLink 2) fetches every parameter with its value and type."""
    monkeypatch.setenv("MAVLINK20", "1")
    from pymavlink import mavutil

    async with running_sim(lockstep=False) as sim:
        port = sim.tcp_ports[0]

        def fetch() -> dict[str, tuple[float, int]]:
            conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255,
                                              dialect="ardupilotmega")
            try:
                if conn.wait_heartbeat(timeout=10) is None:
                    raise AssertionError("no heartbeat")
                conn.param_fetch_all()
                got: dict[str, tuple[float, int]] = {}
                count = None
                while count is None or len(got) < count:
                    msg = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=5)
                    if msg is None:
                        raise AssertionError(f"parameter download stalled at {len(got)}")
                    got[msg.param_id] = (msg.param_value, msg.param_type)
                    count = msg.param_count
                return got
            finally:
                conn.close()

        params = await asyncio.wait_for(asyncio.to_thread(fetch), timeout=30)
        store = sim.world.params
        assert set(params) == set(store.names)
        for name, (value, param_type) in params.items():
            assert value == pytest.approx(store[name], rel=1e-6, abs=1e-6), name
            assert param_type == int(store.spec(name).type), name
        assert {t for _, t in params.values()} > {mav.MAV_PARAM_TYPE_REAL32}  # not all one
