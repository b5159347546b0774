"""The MAVLink link over each transport: TCP (the fake FCU tests), UDP in/out, serial
(a pseudo-terminal), with the endpoint decoding what arrives and reconnecting."""

from __future__ import annotations

import asyncio
import os
import socket

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.errors import LinkError
from companion.links.endpoint import Event, Heartbeat, MavlinkEndpoint
from companion.links.mavlink import MavlinkLink
from companion.links.transport import open_transport
from companion.links.url import parse_mavlink_url
from tests.companion.conftest import free_port, wait_for

pytestmark = [pytest.mark.network, pytest.mark.asyncio]


def autopilot_heartbeat() -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    return bytes(mav.heartbeat_encode(mavlink.MAV_TYPE_OCTOROTOR,
                                      mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 129, 5, 4).pack(mav))


def make_link(url: str, events: list[Event]) -> MavlinkLink:
    return MavlinkLink(url=parse_mavlink_url(url), endpoint=MavlinkEndpoint(),
                       on_events=events.extend, reconnect_min_s=0.05, reconnect_max_s=0.2)


async def test_udpout_sends_and_reads_replies() -> None:
    """udpout: our heartbeat reaches the autopilot's port; its answer is decoded."""
    ap = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ap.bind(("127.0.0.1", 0))
    ap.setblocking(False)
    events: list[Event] = []
    link = make_link(f"udpout:127.0.0.1:{ap.getsockname()[1]}", events)
    task = asyncio.create_task(link.run())
    loop = asyncio.get_running_loop()
    try:
        await wait_for(lambda: link.connected, 2.0, "the UDP socket")
        assert link.send(link.endpoint.heartbeat())
        async with asyncio.timeout(2):
            data, addr = await loop.sock_recvfrom(ap, 1024)
        assert mavlink.MAVLink(None).parse_buffer(data)[0].type == 18
        await loop.sock_sendto(ap, autopilot_heartbeat(), addr)
        await wait_for(lambda: events, 2.0, "the reply")
        assert isinstance(events[0], Heartbeat)
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        ap.close()


async def test_udpin_answers_the_last_sender() -> None:
    """udpin: nothing can be sent before a peer is heard; then replies go to it."""
    port = free_port()
    events: list[Event] = []
    link = make_link(f"udpin:127.0.0.1:{port}", events)
    task = asyncio.create_task(link.run())
    ap = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ap.bind(("127.0.0.1", 0))
    ap.setblocking(False)
    loop = asyncio.get_running_loop()
    try:
        await wait_for(lambda: link.connected, 2.0, "the UDP socket")
        assert not link.send(link.endpoint.heartbeat())       # no peer yet
        await loop.sock_sendto(ap, autopilot_heartbeat(), ("127.0.0.1", port))
        await wait_for(lambda: events, 2.0, "the autopilot's heartbeat")
        assert link.send(link.endpoint.heartbeat())
        async with asyncio.timeout(2):
            data, _ = await loop.sock_recvfrom(ap, 1024)
        assert data
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        ap.close()


async def test_serial_over_a_pty() -> None:
    """serial:DEVICE:BAUD through pyserial on a pseudo-terminal, both directions."""
    pytest.importorskip("serial")
    master, slave = os.openpty()
    url = f"serial:{os.ttyname(slave)}:921600"
    events: list[Event] = []
    link = make_link(url, events)
    task = asyncio.create_task(link.run())
    try:
        await wait_for(lambda: link.connected, 2.0, "the serial port")
        os.write(master, autopilot_heartbeat())
        await wait_for(lambda: events, 2.0, "the heartbeat over serial")
        assert link.send(link.endpoint.heartbeat())
        loop = asyncio.get_running_loop()
        data = await asyncio.wait_for(loop.run_in_executor(None, os.read, master, 256), 2.0)
        assert data[:1] == b"\xfd"
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        os.close(master)
        os.close(slave)


async def test_open_failure_is_a_link_error() -> None:
    """Nothing listening or no such device: LinkError, and the link keeps retrying."""
    with pytest.raises(LinkError):
        await open_transport(parse_mavlink_url(f"tcp:127.0.0.1:{free_port()}"))
    with pytest.raises(LinkError):
        await open_transport(parse_mavlink_url("serial:/dev/nonexistent-tty:57600"))
    link = make_link(f"tcp:127.0.0.1:{free_port()}", [])
    task = asyncio.create_task(link.run())
    try:
        await wait_for(lambda: link.counters["open_failed"] >= 3, 3.0, "retries")
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)


async def test_a_peer_that_accepts_then_closes_is_retried_with_backoff() -> None:
    """A TCP peer that accepts and hangs up at once is not hammered: the reconnect delay
    grows (it resets only after a connection that stayed up), so ~1.5 s sees few tries."""
    accepted = 0

    async def slam(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        nonlocal accepted
        accepted += 1
        writer.close()

    server = await asyncio.start_server(slam, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    link = MavlinkLink(url=parse_mavlink_url(f"tcp:127.0.0.1:{port}"),
                       endpoint=MavlinkEndpoint(), on_events=lambda _e: None,
                       reconnect_min_s=0.05, reconnect_max_s=1.0)
    task = asyncio.create_task(link.run())
    try:
        await wait_for(lambda: accepted >= 3, 3.0, "three connections")
        start = accepted
        await asyncio.sleep(1.5)  # an observation window for counting retries, not a wait
        # with a 0.05 s floor and no backoff it would be ~30 more; doubling keeps it few
        assert accepted - start <= 6
    finally:
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        server.close()
        await server.wait_closed()
