"""Fault injection against the full stack: ``linelander sim`` (own process) + a private
Mosquitto + the companion, with a MAVLink proxy on the wire. Each fault is injected from
outside mid-landing; each test asserts the safe outcome, that nothing was commanded after
the fault that forbids it (read on the wire, not from the companion's own account), and
that the record written before the fault is still on disk, unchanged."""

from __future__ import annotations

import asyncio
import contextlib
import os
import time
from collections.abc import AsyncIterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from companion.api import Activity
from companion.service import CompanionService
from tests.companion.conftest import PrivateBroker, broker_up, running, vehicle_name
from tests.reliability.stack import (
    GUIDED,
    HANDBACK_MODES,
    MavProxy,
    PoseRelay,
    Wire,
    record_lines,
    relaying,
    settings_for,
    simulator,
    start_landing,
    until_descending,
    wait_until,
)

pytestmark = [pytest.mark.network, pytest.mark.slow, pytest.mark.asyncio]


def abort_t(result: dict[str, Any]) -> float:
    return next(p["t_s"] for p in result["phases"] if p["phase"] == "ABORT")


async def ended(svc: CompanionService, timeout_s: float = 15.0) -> dict[str, Any]:
    await wait_until(lambda: svc.last_result is not None and svc.activity is Activity.IDLE,
                     timeout_s, "the attempt to end with the companion idle", poll_s=0.05)
    assert svc.last_result is not None
    return svc.last_result


def assert_safe_wire(wire: Wire, *, abort_t_s: float, fault_t_s: float) -> None:
    """After the abort only zero-lateral, non-descending, zero-yaw-rate setpoints; none
    after the handback mode request; never a request for GUIDED after the fault; the
    autopilot shows a handback mode."""
    for t, vel, yaw_rate in wire.setpoints_after(abort_t_s + 0.05):
        assert vel[:2] == (0.0, 0.0), (t, vel)
        assert vel[2] <= 0.0, (t, vel)
        assert yaw_rate == 0.0, (t, yaw_rate)
    requested = wire.modes_after(fault_t_s)
    assert GUIDED not in requested, requested
    assert requested, "no handback mode requested"
    assert set(requested) <= HANDBACK_MODES, requested
    t_handback = next(t for t, m in wire.modes if t > fault_t_s)
    assert not wire.setpoints_after(t_handback + 0.05), "setpoints after the handback"
    assert wire.fcu_mode in HANDBACK_MODES, wire.fcu_mode


def assert_record_kept(before: list[str], svc: CompanionService) -> None:
    """Every record line on disk at the fault is still there, in order, unchanged."""
    svc.recorder.flush_sync()
    after = record_lines(svc)
    assert len(before) > 50, "nothing recorded before the fault"
    assert after[:len(before)] == before
    rec = svc.recorder.records()[0]
    assert (Path(rec.path) / "result.json").exists()


async def _flushed_lines(svc: CompanionService) -> list[str]:
    svc.recorder.flush_sync()
    return record_lines(svc)


@dataclass
class Descent:
    """A landing in its descent over the full stack, the fault not yet injected."""

    proxy: MavProxy
    svc: CompanionService
    relay: PoseRelay | None
    before: list[str]
    """Record lines on disk just before the fault."""


@contextlib.asynccontextmanager
async def descending(tmp_path: Path, broker: PrivateBroker, *, relay: bool = False,
                     **sections: dict[str, Any]) -> AsyncIterator[Descent]:
    """Simulator + MAVLink proxy (+ a LiDAR relay the test can corrupt) + the companion,
    a TSLS landing started and descending."""
    vehicle = vehicle_name()
    source = vehicle_name() if relay else vehicle
    async with contextlib.AsyncExitStack() as stack:
        sim_port = await stack.enter_async_context(
            simulator(tmp_path / "sim.log", mqtt=f"127.0.0.1:{broker.port}", vehicle=source))
        proxy = await stack.enter_async_context(MavProxy(sim_port))
        pose_relay = (await stack.enter_async_context(
            relaying(PoseRelay(broker.port, source, vehicle))) if relay else None)
        svc = CompanionService(settings_for(tmp_path, port=proxy.port, vehicle=vehicle,
                                            mqtt_port=broker.port, **sections))
        await stack.enter_async_context(running(svc))
        await start_landing(svc)
        await until_descending(svc)
        yield Descent(proxy, svc, pose_relay, await _flushed_lines(svc))


async def test_mavlink_link_cut_mid_descent(tmp_path: Path,
                                            private_broker: PrivateBroker) -> None:
    """The MAVLink link is cut mid-descent: the companion declares the heartbeat lost,
    ends the attempt; when the link returns it reconnects idle and sends no setpoint and
    no GUIDED request; the autopilot stopped descending on its GUIDED timeout."""
    async with descending(tmp_path, private_broker) as d:
        proxy, svc, before = d.proxy, d.svc, d.before
        t_cut = proxy.cut()
        await wait_until(lambda: svc.last_result is not None, 15.0, "the attempt's end")
        res = svc.last_result
        assert res is not None
        assert res["outcome"].startswith("heartbeat_lost"), res["outcome"]
        assert svc.activity is Activity.HANDING_BACK     # still asking for the mode
        await asyncio.sleep(max(0.0, 3.5 - (time.monotonic() - t_cut)))  # GUID_TIMEOUT
        await proxy.restore()
        t_back = time.monotonic()
        await wait_until(lambda: svc.activity is Activity.IDLE, 15.0,
                         "the handback once the link is back")
        await wait_until(lambda: (p := svc.store.local_position) is not None
                         and p.t_s > t_back + 1.0, 15.0, "telemetry after the link cut")
        # Only the safety reaction on the wire once the link is back: a zero setpoint
        # and the handback mode, never a velocity, never GUIDED.
        for ts, vel, yaw_rate in proxy.wire.setpoints_after(t_cut):
            assert vel == (0.0, 0.0, 0.0), (ts, vel)
            assert yaw_rate == 0.0, (ts, yaw_rate)
        requested = proxy.wire.modes_after(t_cut)
        assert requested, "no handback mode requested"
        assert set(requested) <= HANDBACK_MODES, requested
        assert proxy.wire.fcu_mode in HANDBACK_MODES
        assert proxy.wire.vd_m_s is not None
        assert abs(proxy.wire.vd_m_s) < 0.3, "still descending after GUID_TIMEOUT"
        assert_record_kept(before, svc)


@pytest.mark.parametrize("back_after_s", [None, 0.3], ids=["after-the-abort", "at-once"])
async def test_broker_restarted_mid_landing(tmp_path: Path, private_broker: PrivateBroker,
                                            back_after_s: float | None) -> None:
    """The broker is killed mid-landing and restarted, once the abort has run its course or
    0.3 s later (a supervisor restarting it at once): either way the companion aborts
    (MQTT lost), climbs out and hands back — a broker that comes straight back does not
    resume the landing — then reconnects to the new broker and stays idle."""
    async with descending(tmp_path, private_broker) as d:
        proxy, svc, before = d.proxy, d.svc, d.before
        t_fault = time.monotonic()
        private_broker.kill()
        if back_after_s is not None:
            await asyncio.sleep(back_after_s)    # the supervisor's delay: the fault's shape
            private_broker.start()
        res = await ended(svc)
        assert res["outcome"] == "aborted"
        assert res["abort_cause"] == "mqtt_disconnected"
        if back_after_s is None:
            private_broker.start()
        assert broker_up(private_broker.port)
        await wait_until(lambda: svc.feed.connected, 15.0, "the MQTT reconnection")
        await wait_until(lambda: svc.snapshot().pose.valid, 20.0, "the feed back")
        await asyncio.sleep(1.0)
        assert svc.activity is Activity.IDLE
        assert_safe_wire(proxy.wire, abort_t_s=abort_t(res), fault_t_s=t_fault)
        assert_record_kept(before, svc)


@pytest.mark.parametrize(("fault", "causes"), [
    ("frozen", {"cable_frozen", "cable_lost", "cable_stale"}),
    ("nan", {"cable_stale", "cable_lost", "cable_invalid"}),
    ("jump", {"lateral_limit", "cable_implausible", "cable_lost", "conductor_lost"}),
    ("jump_small", {"cable_implausible", "cable_lost", "conductor_lost", "lateral_limit"}),
    ("wrong", {"conductor_lost", "cable_lost"}),
])
async def test_cable_feed_fault_mid_descent(tmp_path: Path, private_broker: PrivateBroker,
                                            fault: str, causes: set[str]) -> None:
    """The cable feed goes frozen, NaN, jumping or reports another conductor mid-descent:
    the companion aborts, climbs out blind and hands back; nothing lateral is commanded
    on the corrupt feed. (Should the simulator then stall for the heartbeat timeout — a
    loaded CI machine has done it for 1.8 s — the climb-out ends in the heartbeat handback
    instead: the attempt's outcome says so, its abort cause stays the feed's.)"""
    async with descending(tmp_path, private_broker, relay=True) as d:
        proxy, svc, relay, before = d.proxy, d.svc, d.relay, d.before
        assert relay is not None
        t_fault = time.monotonic()
        relay.fault = fault
        res = await ended(svc)
        assert res["outcome"] in ("aborted", "heartbeat_lost"), res["outcome"]
        cause = res["abort_cause"] or str(res["core_abort_reason"]).lower()
        assert cause in causes, (res["abort_cause"], res["core_abort_reason"])
        assert abort_t(res) - t_fault < 1.5, "slow to notice the feed fault"
        assert_safe_wire(proxy.wire, abort_t_s=abort_t(res), fault_t_s=t_fault)
        assert_record_kept(before, svc)


@pytest.fixture
def small_disk(tmp_path: Path) -> Any:
    """A 2 MiB tmpfs for the records (root only; skipped where mounting is not allowed)."""
    import subprocess

    mnt = tmp_path / "records-disk"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mnt)],
                       capture_output=True, timeout=10, check=False)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs: {r.stderr.decode().strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True, timeout=10,
                       check=False)


async def test_records_disk_full_mid_descent(tmp_path: Path, private_broker: PrivateBroker,
                                             small_disk: Path) -> None:
    """The records disk fills up mid-descent: the landing goes on undisturbed (a record
    write error is logged and counted, never an abort or a crash), the control loop keeps
    its rate, and what was written before is intact."""
    async with descending(tmp_path, private_broker, records={"directory": str(small_disk)}) as d:
        proxy, svc, before = d.proxy, d.svc, d.before
        def fill() -> None:                           # to the last byte
            fd = os.open(small_disk / "filler", os.O_WRONLY | os.O_CREAT)
            try:
                for size in (65536, 1):
                    with contextlib.suppress(OSError):
                        while os.write(fd, b"\0" * size):
                            pass
            finally:
                os.close(fd)
        await asyncio.to_thread(fill)             # off the loop the service runs on
        ticks0, t0 = svc.ticks, time.monotonic()
        await wait_until(lambda: svc.recorder.write_errors > 0, 5.0, "a record write error")
        res = await ended(svc, 40.0)
        rate = (svc.ticks - ticks0) / (time.monotonic() - t0)
        assert res["outcome"] == "landed", res["outcome"]
        assert rate > 40.0, rate
        assert not [s for s in proxy.wire.setpoints if s[1][2] < -5.0]
        on_disk = record_lines(svc)
        assert on_disk[:len(before)] == before


async def test_guided_rejected_by_the_autopilot(tmp_path: Path,
                                                private_broker: PrivateBroker) -> None:
    """The pilot flies LOITER in the ready zone and asks for a landing; the autopilot
    refuses GUIDED (COMMAND_ACK DENIED): the attempt ends as engage_failed, the companion
    is idle, no setpoint was ever sent and the vehicle stays in the pilot's LOITER."""
    from sim_bridge.gcs import GroundStation as Gcs
    from tests.reliability.stack import LOITER

    vehicle = vehicle_name()
    async with (simulator(tmp_path / "sim.log", mqtt=f"127.0.0.1:{private_broker.port}",
                          vehicle=vehicle) as sim_port, MavProxy(sim_port) as proxy,
                Gcs(sim_port) as gcs):
        await wait_until(lambda: gcs.mode() is not None, 10.0, "the autopilot heartbeat")
        gcs.set_mode(LOITER)
        await wait_until(lambda: gcs.mode() == LOITER, 5.0, "LOITER")
        proxy.deny_modes = {GUIDED}
        svc = CompanionService(settings_for(tmp_path, port=proxy.port, vehicle=vehicle,
                                             mqtt_port=private_broker.port))
        async with running(svc):
            await wait_until(lambda: all(i.passed for i in svc.snapshot().checklist), 30.0,
                             "the start checklist", poll_s=0.05)
            t_start = time.monotonic()
            r = svc.request_start("TSLS")
            assert r.accepted, r.reasons
            res = await ended(svc, 10.0)
            assert res["outcome"] == "engage_failed", res["outcome"]
            assert proxy.denied >= 1
            await asyncio.sleep(1.0)
            assert not proxy.wire.setpoints_after(t_start), "setpoints without GUIDED"
            assert gcs.mode() == LOITER
            assert svc.activity is Activity.IDLE
            assert set(proxy.wire.modes_after(t_start)) <= {GUIDED}, proxy.wire.modes
