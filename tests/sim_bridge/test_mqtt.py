"""The simulated LiDAR on the real broker (Mosquitto on 127.0.0.1:1883)."""

from __future__ import annotations

import asyncio
import itertools
import json
import math
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import aiomqtt
import pytest

from sim_bridge.physics.cable import CableParams
from sim_bridge.physics.lidar import LidarParams
from tests.companion.conftest import AuthBroker
from tests.sim_bridge.conftest import running_sim

pytestmark = [pytest.mark.network, pytest.mark.asyncio]

BROKER = ("127.0.0.1", 1883)
ROOT = Path(__file__).resolve().parents[2]


async def _collect(client: aiomqtt.Client, seconds: float) -> list[tuple[float, str, bytes]]:
    out: list[tuple[float, str, bytes]] = []
    deadline = time.monotonic() + seconds
    while (left := deadline - time.monotonic()) > 0:
        try:
            async with asyncio.timeout(left):
                async for msg in client.messages:
                    out.append((time.monotonic(), str(msg.topic), bytes(msg.payload)))
                    if time.monotonic() >= deadline:
                        break
        except TimeoutError:
            break
    return out


@pytest.mark.slow
async def test_cable_pose_on_the_broker_at_rate_and_geometry() -> None:
    """Cable poses arrive on linelander/<vehicle>/cable_pose at the set rate, with the
    DESIGN.md schema, and match the conductor's pose in the body frame."""
    vehicle = f"t{uuid.uuid4().hex[:8]}"
    cable = CableParams()
    lidar = LidarParams(rate_hz=20.0, dropout_probability=0.0)
    async with aiomqtt.Client(*BROKER, identifier=f"sub-{vehicle}") as client:
        await client.subscribe(f"linelander/{vehicle}/#", qos=1)
        async with running_sim(lockstep=False, mqtt=BROKER, vehicle=vehicle, lidar=lidar,
                               start_east_m=1.0,
                               start_hover_down_m=-cable.height_m - 2.0) as sim:
            async with asyncio.timeout(10):
                await sim.mqtt_connected.wait()
            got = await _collect(client, 3.0)
        after = await _collect(client, 1.0)
    poses = [(t, json.loads(p)) for t, topic, p in got if topic.endswith("/cable_pose")]
    status = [p for _, topic, p in got + after if topic.endswith("/status")]
    assert status[0] == b"online"
    assert status[-1] == b"offline"  # clean shutdown says so itself
    assert len(poses) >= 40
    span = poses[-1][0] - poses[0][0]
    rate = (len(poses) - 1) / span
    assert rate == pytest.approx(20.0, rel=0.15)
    for _, p in poses:
        assert set(p) == {"v", "stamp", "seq", "cables"}
        assert p["v"] == 1
        (c,) = p["cables"]
        assert set(c) == {"id", "y", "z", "yaw", "quality"}
        assert all(math.isfinite(c[k]) for k in ("y", "z", "yaw", "quality"))
    ys = [p["cables"][0]["y"] for _, p in poses]
    zs = [p["cables"][0]["z"] for _, p in poses]
    assert sum(ys) / len(ys) == pytest.approx(-1.0, abs=0.05)
    assert sum(zs) / len(zs) == pytest.approx(2.0, abs=0.1)
    seqs = [p["seq"] for _, p in poses]
    assert seqs == sorted(seqs)
    stamps = [p["stamp"] for _, p in poses]
    assert all(b > a for a, b in itertools.pairwise(stamps))


async def test_no_broker_does_not_stop_the_sim() -> None:
    """With the broker unreachable the publisher retries with back-off; MAVLink goes on."""
    async with running_sim(lockstep=False, mqtt=("127.0.0.1", 1), speedup=4.0) as sim:
        t0 = sim.world.t_s
        await sim.wait_until(lambda: sim.world.t_s > t0 + 2.0, timeout_s=5.0)
        assert not sim.mqtt_connected.is_set()
        assert sim.counters["mqtt_errors"] >= 1


@pytest.fixture
def auth_broker(tmp_path: Path) -> Iterator[int]:
    """A private Mosquitto with the deploy configuration's authentication and ACL
    (conf.d/linelander.conf, deploy/mosquitto/acl, users from a fresh password file) on an
    ephemeral port."""
    with AuthBroker(tmp_path, {"lidar": "lidar-secret",
                               "companion": "companion-secret"}) as b:
        yield b.port


async def test_lidar_publishes_with_the_deploy_credentials(auth_broker: int) -> None:
    """Against the deploy broker configuration (no anonymous clients, ACL), the simulator
    logs in as the ``lidar`` user and the ``companion`` user receives its poses."""
    vehicle = f"t{uuid.uuid4().hex[:8]}"
    broker = ("127.0.0.1", auth_broker)
    async with aiomqtt.Client(*broker, identifier=f"sub-{vehicle}", username="companion",
                              password="companion-secret") as client:
        await client.subscribe(f"linelander/{vehicle}/#", qos=1)
        async with running_sim(lockstep=False, mqtt=broker, vehicle=vehicle,
                               mqtt_username="lidar", mqtt_password="lidar-secret") as sim:
            async with asyncio.timeout(10):
                await sim.mqtt_connected.wait()
            got = await _collect(client, 1.5)
    topics = {t for _, t, _ in got}
    assert f"linelander/{vehicle}/cable_pose" in topics
    assert f"linelander/{vehicle}/status" in topics


async def test_wrong_credentials_are_refused_and_retried(auth_broker: int) -> None:
    """A wrong password (or none) is refused by the broker: the simulator never counts as
    connected, counts the refusals and keeps retrying; MAVLink goes on."""
    broker = ("127.0.0.1", auth_broker)
    async with running_sim(lockstep=False, mqtt=broker, mqtt_username="lidar",
                           mqtt_password="wrong", speedup=4.0) as sim:
        t0 = sim.world.t_s
        await sim.wait_until(lambda: sim.counters["mqtt_errors"] >= 2, timeout_s=10.0)
        assert not sim.mqtt_connected.is_set()
        assert sim.world.t_s > t0
    async with running_sim(lockstep=False, mqtt=broker, speedup=4.0) as sim:   # anonymous
        await sim.wait_until(lambda: sim.counters["mqtt_errors"] >= 1, timeout_s=10.0)
        assert not sim.mqtt_connected.is_set()
