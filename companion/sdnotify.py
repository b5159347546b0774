"""systemd's service notification protocol (sd_notify(3)), without a dependency.

Under a ``Type=notify`` unit systemd passes ``NOTIFY_SOCKET`` (a unix datagram socket; a
leading ``@`` is the abstract namespace) and, with ``WatchdogSec=``, ``WATCHDOG_USEC``.
The service says ``READY=1`` once its control loop ticks, ``WATCHDOG=1`` while it keeps
ticking, and ``STOPPING=1`` on the way out; a hung control loop stops the pings and
systemd restarts the process (which comes up idle and never resumes a landing).

Without ``NOTIFY_SOCKET`` every call is a no-op. A send that fails is logged and counted,
never raised: notification must not take the flight-side service down.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Mapping

import structlog

__all__ = ["SystemdNotifier"]


_VARIABLES = ("NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID")


class SystemdNotifier:
    """Sends sd_notify states to ``NOTIFY_SOCKET`` (no-op when unset).

    Built from ``os.environ`` (the default) it removes the three variables from the
    environment, as ``sd_notify(unset_environment=1)`` does, so that no child process (the
    demo's simulator, a test's second service) talks to this unit's systemd.
    ``WATCHDOG_PID`` naming another process disables the watchdog pings for this one.
    """

    def __init__(self, environ: Mapping[str, str] | None = None) -> None:
        if environ is None:
            env: Mapping[str, str] = {k: os.environ.pop(k) for k in _VARIABLES
                                      if k in os.environ}
        else:
            env = environ
        addr = env.get("NOTIFY_SOCKET", "")
        self.address: str | None = None
        if addr.startswith("@"):
            self.address = "\0" + addr[1:]
        elif addr.startswith("/"):
            self.address = addr
        usec = env.get("WATCHDOG_USEC", "")
        pid = env.get("WATCHDOG_PID", "")
        self.watchdog_s: float | None = None
        if usec.isdigit() and int(usec) > 0 and (not pid or pid == str(os.getpid())):
            self.watchdog_s = int(usec) / 1e6
        self.sent = 0
        self.errors = 0
        self._log = structlog.get_logger("companion.sdnotify")
        if addr and self.address is None:
            self._log.warning("sdnotify.bad_socket", notify_socket=addr)

    @property
    def enabled(self) -> bool:
        """A notification socket is configured."""
        return self.address is not None

    @property
    def ping_period_s(self) -> float:
        """How often to send WATCHDOG=1: half the watchdog timeout, at most 1 s."""
        return 1.0 if self.watchdog_s is None else min(1.0, self.watchdog_s / 2.0)

    def notify(self, state: str) -> bool:
        """Send ``state`` (e.g. ``"READY=1"``); True if it was sent."""
        if self.address is None:
            return False
        try:
            with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as s:
                s.setblocking(False)
                s.sendto(state.encode(), self.address)
        except OSError as exc:
            self.errors += 1
            if self.errors == 1 or self.errors % 100 == 0:
                self._log.warning("sdnotify.failed", state=state.split("=")[0],
                                  error=str(exc), errors=self.errors)
            return False
        self.sent += 1
        return True
