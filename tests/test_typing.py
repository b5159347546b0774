"""The type checker's verdict: ``mypy`` (configured in pyproject.toml) is clean (STYLE.md)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).parents[1]


@pytest.mark.slow
@pytest.mark.timeout(660)  # above the subprocess's own 600 s limit
def test_mypy_is_clean() -> None:
    """`python -m mypy` in the repo root ([tool.mypy] files) reports no errors."""
    if importlib.util.find_spec("mypy") is None:
        pytest.skip("mypy is not installed (dev extra)")
    proc = subprocess.run([sys.executable, "-m", "mypy"], cwd=REPO_ROOT,
                          capture_output=True, text=True, timeout=600, check=False)
    tail = "\n".join((proc.stdout + proc.stderr).splitlines()[-60:])
    assert proc.returncode == 0, f"mypy failed (rc {proc.returncode}):\n{tail}"
