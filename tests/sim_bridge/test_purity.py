"""The protocol core and the world are sans-IO: no sockets, event loop, MQTT, clock or log."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import sim_bridge

ROOT = Path(sim_bridge.__file__).parent
PURE = sorted((ROOT / "fcu").glob("*.py")) + [ROOT / n for n in (
    "world.py", "touchdown.py", "battery.py")]
FORBIDDEN = {"asyncio", "socket", "selectors", "aiomqtt", "paho", "time", "structlog",
             "logging", "threading", "subprocess"}


def _imports(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


@pytest.mark.parametrize("path", PURE, ids=lambda p: p.name)
def test_core_module_imports_no_io(path: Path) -> None:
    """Each core module imports none of the I/O, clock or logging libraries."""
    assert not (_imports(path) & FORBIDDEN)
