"""systemd notification: READY once the control loop ticks, WATCHDOG pings only while it
keeps ticking, STOPPING on the way out; nothing without NOTIFY_SOCKET."""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import os
import socket
import time
from pathlib import Path

import pytest

from companion.sdnotify import SystemdNotifier
from tests.companion.conftest import wait_for
from tests.companion.flight import flying


class RecordingNotifier(SystemdNotifier):
    """Sends for real, and stamps each state when it is sent (not when it is read)."""

    def __init__(self, environ: dict[str, str]) -> None:
        super().__init__(environ=environ)
        self.log: list[tuple[float, str]] = []

    def notify(self, state: str) -> bool:
        self.log.append((time.monotonic(), state))
        return super().notify(state)

    def states(self) -> list[str]:
        return [m for _, m in self.log]


def test_without_notify_socket_nothing_is_sent() -> None:
    """No NOTIFY_SOCKET: disabled, notify() sends nothing and raises nothing."""
    n = SystemdNotifier(environ={})
    assert not n.enabled
    assert n.notify("READY=1") is False
    assert n.sent == 0


def test_environment_is_taken_and_a_foreign_watchdog_pid_ignored(monkeypatch) -> None:
    """Built from os.environ the notifier removes NOTIFY_SOCKET and the WATCHDOG_*
    variables (no child inherits them); WATCHDOG_PID of another process disables pings."""
    monkeypatch.setenv("NOTIFY_SOCKET", "/run/x/notify")
    monkeypatch.setenv("WATCHDOG_USEC", "5000000")
    monkeypatch.setenv("WATCHDOG_PID", str(os.getpid()))
    n = SystemdNotifier()
    assert n.enabled
    assert n.watchdog_s == 5.0
    assert not {"NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID"} & set(os.environ)
    other = SystemdNotifier(environ={"NOTIFY_SOCKET": "/x", "WATCHDOG_USEC": "5000000",
                                     "WATCHDOG_PID": str(os.getpid() + 1)})
    assert other.enabled
    assert other.watchdog_s is None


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
    """Against the fake FCU: READY=1 first (sent after the first control tick), then WATCHDOG=1
    about every period while it ticks; when the control task dies (the rest of the service
    still running) the pings stop — systemd's WatchdogSec= would restart the process;
    STOPPING=1 when the service stops. Datagrams really reach the socket."""
    path = tmp_path / "notify"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(path))
    sock.setblocking(False)
    notifier = RecordingNotifier({"NOTIFY_SOCKET": str(path),
                                  "WATCHDOG_USEC": "400000"})      # ping every 0.2 s
    try:
        async with flying(tmp_path, notifier=notifier) as (_fcu, svc):
            def pings() -> list[float]:
                return [t for t, m in notifier.log if m == "WATCHDOG=1"]
            await wait_for(lambda: len(pings()) >= 6, 10.0, "six pings")
            assert notifier.states()[0] == "READY=1"
            assert svc.ticks > 0
            gaps = [b - a for a, b in itertools.pairwise(pings())]
            assert min(gaps) > 0.15                          # paced, not a busy loop
            assert sorted(gaps)[len(gaps) // 2] < 0.5        # about every 0.2 s
            (control,) = [t for t in asyncio.all_tasks() if t.get_name() == "control"]
            control.cancel()
            t_dead = time.monotonic()
            await wait_for(lambda: time.monotonic() - t_dead > 2.5, 5.0, "2.5 s", poll_s=0.05)
            # alive means a tick within 0.5 s; one more ping may already be on its way
            late = [t for t in pings() if t > t_dead + 0.5 + 0.2 + 0.3]
            assert late == []
        assert notifier.states()[-1] == "STOPPING=1"
        got = []
        with contextlib.suppress(BlockingIOError):
            while True:
                got.append(sock.recv(256).decode())
        assert got[0] == "READY=1"
        assert "WATCHDOG=1" in got
        assert got[-1] == "STOPPING=1"
    finally:
        sock.close()
