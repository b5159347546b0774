"""Run the panel with uvicorn inside the caller's event loop."""

from __future__ import annotations

import asyncio
import contextlib
from typing import TYPE_CHECKING

import uvicorn

from companion.panel.app import create_app
from companion.panel.settings import PanelSettings

if TYPE_CHECKING:
    from companion.service import CompanionService

__all__ = ["PanelServer"]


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
        host = self.settings.host
        shown = "127.0.0.1" if host in ("0.0.0.0", "::", "") else host
        return f"http://{shown}:{self.port}/"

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
