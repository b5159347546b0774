"""``linelander panel``: the companion service and its pilot panel in one process."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import signal
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from companion.config import Settings
    from companion.panel.settings import PanelSettings

__all__ = ["run_from_args"]


def run_from_args(args: argparse.Namespace) -> int:
    """Run the service with the panel until SIGINT/SIGTERM; returns the exit status."""
    from pydantic import ValidationError

    from companion.config import load_settings
    from companion.control.errors import GatingTableError
    from companion.errors import ConfigError
    from companion.logs import configure_logging
    from companion.panel.settings import PanelSettings

    try:
        settings = load_settings(args.config)
        panel = PanelSettings().with_token()
    except (ConfigError, GatingTableError, ValidationError) as exc:
        print(f"linelander panel: {exc}", file=sys.stderr)
        return 2
    configure_logging(settings.logging.format, settings.logging.level)
    failed: list[BaseException] = []
    try:
        asyncio.run(_run(settings, panel))
    except* Exception as group:                   # a task failed: exit 1 (restart)
        failed.extend(group.exceptions)
    for err in failed:
        print(f"linelander panel: {err!r}", file=sys.stderr)
    return 1 if failed else 0


async def _run(settings: Settings, panel: PanelSettings) -> None:
    from companion.panel.server import PanelServer
    from companion.service import CompanionService

    svc = CompanionService(settings)
    task = asyncio.current_task()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, task.cancel if task else lambda: None)
    with contextlib.suppress(asyncio.CancelledError):
        async with PanelServer(svc, panel) as p:
            print(f"{p.banner()}\ntoken:  {p.token}", flush=True)
            await svc.run()
