"""Logging: JSON lines in production, a readable console in a terminal, one stream for
structlog and the standard library's loggers."""

from __future__ import annotations

import io
import json
import logging
from collections.abc import Iterator

import pytest
import structlog

from companion.logs import configure_logging


@pytest.fixture
def restore_logging() -> Iterator[None]:
    root = logging.getLogger()
    handlers, level = root.handlers[:], root.level
    try:
        yield
    finally:
        structlog.reset_defaults()
        root.handlers[:] = handlers
        root.setLevel(level)


def test_json_lines_in_production(restore_logging: None) -> None:
    """``json`` (and ``auto`` off a terminal): every line, structlog's and the standard
    library's (aiomqtt/asyncio), is a JSON object with event, level and a UTC timestamp;
    the decision's fields are kept as fields; below the level nothing is written."""
    out = io.StringIO()
    configure_logging("auto", "info", stream=out)
    log = structlog.get_logger("companion.test")
    log.info("watchdog.fired", cause="cable_stale", phase="DESCEND")
    log.debug("not.shown")
    logging.getLogger("aiomqtt").warning("broker went away")
    try:
        raise RuntimeError("injected")
    except RuntimeError:
        log.exception("loop.tick_failed")
    lines = [json.loads(line) for line in out.getvalue().splitlines()]
    assert [d["event"] for d in lines] == ["watchdog.fired", "broker went away",
                                           "loop.tick_failed"]
    first = lines[0]
    assert (first["cause"], first["phase"], first["level"]) == ("cable_stale", "DESCEND",
                                                                 "info")
    assert first["timestamp"].endswith("Z")
    assert lines[1]["level"] == "warning"
    assert "RuntimeError: injected" in lines[2]["exception"]


def test_readable_console(restore_logging: None) -> None:
    """``console``: human lines with the event and its fields, not JSON."""
    out = io.StringIO()
    configure_logging("console", "info", stream=out)
    structlog.get_logger("companion.test").info("landing.transition", to_phase="GATE")
    (line,) = out.getvalue().splitlines()
    with pytest.raises(json.JSONDecodeError):
        json.loads(line)
    assert "landing.transition" in line
    assert "to_phase=GATE" in line
