"""The sim's own log: structlog events with stable snake_case names.

``configure(json_output=...)`` sets up structlog once for the ``linelander sim`` process
(key-value lines for a terminal, JSON lines for files and log shippers); library code
only calls ``get_logger()``. Event names: ``sim.started``, ``link.opened``,
``link.closed``, ``mqtt.connected``, ``mqtt.lost``, ``fcu.*`` and ``world.*`` (the
events of ``sim_bridge.fcu.autopilot`` and ``sim_bridge.world``), ``sim.overrun``.
"""

from __future__ import annotations

import logging
import sys
from typing import Any

import structlog

__all__ = ["configure", "get_logger"]


def configure(*, json_output: bool = False, level: str = "info") -> None:
    """Configure structlog for the process (idempotent)."""
    processors: list[Any] = [
        structlog.contextvars.merge_contextvars,
        structlog.processors.add_log_level,
        structlog.processors.TimeStamper(fmt="iso", utc=True),
    ]
    renderer: Any = (structlog.processors.JSONRenderer() if json_output
                     else structlog.dev.ConsoleRenderer(colors=False))
    structlog.configure(
        processors=[*processors, renderer],
        wrapper_class=structlog.make_filtering_bound_logger(
            logging.getLevelNamesMapping()[level.upper()]),
        logger_factory=structlog.PrintLoggerFactory(file=sys.stderr),
        cache_logger_on_first_use=False,
    )


def get_logger(**context: Any) -> Any:
    """A bound logger for the sim (``structlog.get_logger`` with context)."""
    return structlog.get_logger("sim_bridge").bind(**context)
