"""Run the panel with uvicorn inside the caller's event loop."""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import socket
import struct
import sys
from typing import TYPE_CHECKING

import uvicorn

from companion.panel.app import create_app
from companion.panel.settings import PanelSettings

if TYPE_CHECKING:
    from companion.service import CompanionService

__all__ = ["PanelServer", "lan_addresses"]

_ANY = ("0.0.0.0", "::", "")
_SIOCGIFADDR = 0x8915                            # Linux ioctl: an interface's IPv4 address


def lan_addresses() -> list[str]:
    """This machine's non-loopback IPv4 addresses, best effort and offline: every
    interface's address (Linux) and the one a default route would use (no packet sent)."""
    found: set[str] = set()
    if sys.platform == "linux":
        import fcntl

        with contextlib.suppress(OSError), socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for _, name in socket.if_nameindex():
                with contextlib.suppress(OSError):
                    req = struct.pack("256s", name.encode()[:15])
                    found.add(socket.inet_ntoa(fcntl.ioctl(s.fileno(), _SIOCGIFADDR, req)[20:24]))
    with contextlib.suppress(OSError), socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.connect(("192.0.2.1", 9))              # TEST-NET-1: a UDP connect sends nothing
        found.add(s.getsockname()[0])
    usable = [a for a in found if not ipaddress.ip_address(a).is_loopback
              and not ipaddress.ip_address(a).is_unspecified]
    return sorted(usable, key=ipaddress.ip_address)


class _Server(uvicorn.Server):
    """uvicorn without its signal handlers (the program that embeds it owns the signals)."""

    def capture_signals(self) -> contextlib.nullcontext[None]:  # type: ignore[override]
        return contextlib.nullcontext()


class PanelServer:
    """``async with PanelServer(service, settings) as p:`` — serving at ``p.url``."""

    def __init__(self, service: CompanionService, settings: PanelSettings) -> None:
        self.settings = settings.with_token()
        self.app = create_app(service, self.settings)
        config = uvicorn.Config(self.app, host=self.settings.host, port=self.settings.port,
                                log_level="warning", access_log=False, lifespan="off",
                                ws="websockets-sansio")
        self.server = _Server(config)
        self._task: asyncio.Task[None] | None = None

    @property
    def token(self) -> str:
        assert self.settings.token is not None
        return self.settings.token.get_secret_value()

    @property
    def url(self) -> str:
        """A URL this machine reaches the panel at (loopback when bound to any interface)."""
        host = self.settings.host
        shown = "127.0.0.1" if host in _ANY else host
        return f"http://{shown}:{self.port}/"

    def banner(self, addresses: list[str] | None = None) -> str:
        """Where the tablet reaches the panel, for the console: bound to any interface,
        the LAN addresses (``addresses``, default :func:`lan_addresses`) first."""
        host = self.settings.host
        if host not in _ANY:
            return f"panel:  {self.url}"
        lan = lan_addresses() if addresses is None else addresses
        urls = [f"http://{a}:{self.port}/" for a in lan]
        if not urls:
            return (f"panel:  {self.url}  (listening on any interface, {host or '0.0.0.0'}: "
                    f"no LAN address found, use this machine's address, port {self.port})")
        others = " ".join([*urls[1:], self.url])
        return (f"panel:  {urls[0]}  (listening on any interface, {host}; "
                f"also {others})")

    @property
    def port(self) -> int:
        servers = getattr(self.server, "servers", [])
        for s in servers:
            for sock in s.sockets:
                return int(sock.getsockname()[1])
        return self.settings.port

    async def __aenter__(self) -> PanelServer:
        self._task = asyncio.create_task(self.server.serve(), name="panel")
        async with asyncio.timeout(10.0):
            while not self.server.started:
                if self._task.done():
                    self._task.result()
                    raise RuntimeError("the panel server stopped at start")
                await asyncio.sleep(0.02)
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.server.should_exit = True
        if self._task is not None:
            try:
                async with asyncio.timeout(5.0):
                    await self._task
            except TimeoutError:
                self._task.cancel()
