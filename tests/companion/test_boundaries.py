"""The flight code's boundaries: no simulator or study imports; the CLI stays lazy."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FLIGHT_MODULES = ["companion.app", "companion.service", "companion.config", "companion.records",
                  "companion.links.mqtt", "companion.links.mavlink", "companion.links.transport",
                  "companion.gating", "companion.__main__"]


def _modules_after(code: str) -> set[str]:
    out = subprocess.run([sys.executable, "-c", code + "\nimport sys, json\n"
                          "print(json.dumps(sorted(sys.modules)))"],
                         cwd=ROOT, capture_output=True, text=True, timeout=60, check=True)
    return set(json.loads(out.stdout.strip().splitlines()[-1]))


def test_companion_never_imports_the_simulator_or_the_study() -> None:
    """Importing every companion module pulls in neither sim_bridge nor envelope (nor
    matplotlib: the replay plot is optional)."""
    mods = _modules_after("\n".join(f"import {m}" for m in FLIGHT_MODULES))
    assert not {m for m in mods if m.split(".")[0] in ("sim_bridge", "envelope")}
    assert "matplotlib" not in mods


def test_cli_builds_without_importing_the_companion() -> None:
    """Building the ``linelander`` parser imports none of the flight code."""
    mods = _modules_after("import linelander_cli\nlinelander_cli.build_parser()")
    assert not {m for m in mods if m == "companion" or m.startswith("companion.")}


def test_check_config_cli(tmp_path: Path) -> None:
    """``linelander companion --check-config`` validates and prints; a bad value exits 2
    naming the key."""
    ok = subprocess.run([sys.executable, "-m", "linelander_cli", "companion", "--check-config"],
                        cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0, ok.stderr
    assert json.loads(ok.stdout)["settings"]["mavlink"]["component_id"] == 191
    bad = tmp_path / "bad.yaml"
    bad.write_text("control:\n  rate_hz: 1000\n")
    res = subprocess.run([sys.executable, "-m", "companion", "--config", str(bad),
                          "--check-config"], cwd=ROOT, capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 2
    assert "control.rate_hz" in res.stderr


@pytest.mark.parametrize("module", FLIGHT_MODULES)
def test_modules_import(module: str) -> None:
    """Every flight module imports cleanly."""
    __import__(module)


def test_replay_cli(tmp_path: Path) -> None:
    """``linelander replay RECORD`` writes the PNG next to the record; a folder without
    ticks is an error (exit 2)."""
    pytest.importorskip("matplotlib")
    from companion.records import FlightRecorder

    rec = FlightRecorder(tmp_path)
    rid = rec.start("DLS", {})
    for k in range(50):
        rec.tick({"t_s": k * 0.02, "phase": "APPROACH", "y_m": 0.5 - 0.01 * k,
                  "h_m": 2.0 - 0.03 * k, "yaw_err_rad": 0.0})
    rec.finish({"outcome": "aborted", "success": False})
    rec.flush_sync()
    folder = tmp_path / str(rid)
    ok = subprocess.run([sys.executable, "-m", "linelander_cli", "replay", str(folder)],
                        cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert ok.returncode == 0, ok.stderr
    assert (folder / "replay.png").stat().st_size > 10_000
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "decisions.jsonl").write_text("")
    bad = subprocess.run([sys.executable, "-m", "linelander_cli", "replay", str(empty)],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2
