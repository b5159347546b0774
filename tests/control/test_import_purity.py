"""The control core imports no I/O library (checked in a fresh interpreter)."""

from __future__ import annotations

import json
import subprocess
import sys

FORBIDDEN = ("asyncio", "socket", "pymavlink", "aiomqtt", "fastapi", "sim_bridge", "envelope",
             "yaml", "structlog", "paho")
_PROBE = """
import json, sys
import companion.control
import companion.control.estimator, companion.control.hlpc, companion.control.landing
import companion.control.panel, companion.control.success, companion.control.transitions
print(json.dumps(sorted(sys.modules)))
"""


def _modules(code: str) -> set[str]:
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=60)
    return {m.split(".")[0] for m in json.loads(res.stdout)}


def test_control_core_imports_no_io_library():
    """import companion.control (and its pure modules) loads none of the I/O libraries."""
    loaded = _modules(_PROBE)
    assert not loaded & set(FORBIDDEN)
    assert "pydantic" not in loaded


def test_gating_module_imports_only_pydantic_extra():
    """The gating-table module adds pydantic (whose stdlib imports include socket), no more."""
    loaded = _modules(_PROBE.replace("print(", "import companion.control.gating\nprint("))
    assert "pydantic" in loaded
    assert not loaded & (set(FORBIDDEN) - {"socket"})
