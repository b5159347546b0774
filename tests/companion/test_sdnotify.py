"""systemd notification: READY once the control loop ticks, WATCHDOG pings only while it
keeps ticking, STOPPING on the way out; nothing without NOTIFY_SOCKET."""

from __future__ import annotations

import asyncio
import itertools
import socket
import time
from pathlib import Path

import pytest

from companion.sdnotify import SystemdNotifier
from tests.companion.conftest import wait_for
from tests.companion.flight import flying


class NotifySocket:
    """A unix datagram socket standing in for systemd's."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(str(path))
        self.sock.setblocking(False)
        self.got: list[tuple[float, str]] = []

    def drain(self) -> list[str]:
        while True:
            try:
                self.got.append((time.monotonic(), self.sock.recv(4096).decode()))
            except BlockingIOError:
                return [m for _, m in self.got]

    def close(self) -> None:
        self.sock.close()


def test_without_notify_socket_nothing_is_sent() -> None:
    """No NOTIFY_SOCKET: disabled, notify() sends nothing and raises nothing."""
    n = SystemdNotifier(environ={})
    assert not n.enabled
    assert n.notify("READY=1") is False
    assert n.sent == 0


def test_watchdog_period_and_abstract_socket() -> None:
    """WATCHDOG_USEC=4 s: ping every 1 s (at most); WATCHDOG_USEC=1 s: every 0.5 s; an
    '@' socket is the abstract namespace; a dead socket counts an error, never raises."""
    assert SystemdNotifier(environ={"NOTIFY_SOCKET": "/x", "WATCHDOG_USEC": "4000000"}
                           ).ping_period_s == 1.0
    assert SystemdNotifier(environ={"NOTIFY_SOCKET": "/x", "WATCHDOG_USEC": "1000000"}
                           ).ping_period_s == 0.5
    assert SystemdNotifier(environ={"NOTIFY_SOCKET": "@sd"}).address == "\0sd"
    n = SystemdNotifier(environ={"NOTIFY_SOCKET": "/nonexistent/notify"})
    assert n.notify("WATCHDOG=1") is False
    assert n.errors == 1


@pytest.mark.network
@pytest.mark.asyncio
async def test_ready_then_pings_while_ticking_then_silence(tmp_path: Path,
                                                          broker: int) -> None:
    """Against the fake FCU: READY=1 after the first tick, WATCHDOG=1 at the period while
    the loop ticks; a blocked event loop (the hang the watchdog exists for) sends none;
    STOPPING=1 when the service stops."""
    ns = NotifySocket(tmp_path / "notify")
    notifier = SystemdNotifier(environ={"NOTIFY_SOCKET": str(ns.path),
                                        "WATCHDOG_USEC": "400000"})     # ping every 0.2 s
    try:
        async with flying(tmp_path, notifier=notifier) as (_fcu, svc):
            await wait_for(lambda: "READY=1" in ns.drain(), 5.0, "READY=1")
            assert svc.ticks > 0
            await wait_for(lambda: ns.drain().count("WATCHDOG=1") >= 5, 5.0, "pings")
            t_pings = [t for t, m in ns.got if m == "WATCHDOG=1"]
            gaps = [b - a for a, b in itertools.pairwise(t_pings)]
            assert max(gaps) < 0.6
            # the control loop dies while everything else runs: the pings stop
            (control,) = [t for t in asyncio.all_tasks() if t.get_name() == "control"]
            control.cancel()
            t_dead = time.monotonic()
            await wait_for(lambda: (ns.drain(), time.monotonic() - t_dead > 1.5)[1], 3.0,
                           "1.5 s (stamping each datagram as it comes)", poll_s=0.02)
            late = [t for t, m in ns.got if m == "WATCHDOG=1" and t > t_dead + 0.6]
            assert late == []                    # systemd would restart the process now
        assert ns.drain()[-1] == "STOPPING=1"
    finally:
        ns.close()
