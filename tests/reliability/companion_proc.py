"""The companion as its own process for the kill/restart test (no pilot panel needed).

    python -m tests.reliability.companion_proc SETTINGS_JSON CONTROL_DIR

Runs :class:`CompanionService` with the settings in SETTINGS_JSON (load_settings
overrides). Every 50 ms it appends its state to CONTROL_DIR/status.jsonl; a file
CONTROL_DIR/start (its text: the strategy) is a pilot's start request, answered in
CONTROL_DIR/start.result. A stand-in for the panel's POST /landing/start.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import signal
import sys
from pathlib import Path

from companion.config import load_settings
from companion.service import CompanionService


async def _control(svc: CompanionService, ctl: Path) -> None:
    status = (ctl / "status.jsonl").open("a", encoding="utf-8")
    while True:
        start = ctl / "start"
        if start.exists():
            strategy = start.read_text().strip() or "TSLS"
            start.unlink()
            r = svc.request_start(strategy)
            (ctl / "start.result").write_text(r.model_dump_json())
        snap = svc.snapshot()
        status.write(json.dumps({
            "activity": svc.activity.value, "phase": svc._phase().name,
            "ready": all(i.passed for i in snap.checklist),
            "failing": [i.name for i in snap.checklist if not i.passed],
            "records": len(svc.recorder.records())}) + "\n")
        status.flush()
        await asyncio.sleep(0.05)


async def _main(settings_json: str, ctl: Path) -> None:
    svc = CompanionService(load_settings(environ={}, **json.loads(settings_json)))
    task = asyncio.current_task()
    loop = asyncio.get_running_loop()
    if task is not None:
        loop.add_signal_handler(signal.SIGTERM, task.cancel)
    async with asyncio.TaskGroup() as tg:
        tg.create_task(svc.run(), name="service")
        tg.create_task(_control(svc, ctl), name="control-file")


if __name__ == "__main__":
    with contextlib.suppress(asyncio.CancelledError, KeyboardInterrupt):
        asyncio.run(_main(sys.argv[1], Path(sys.argv[2])))
