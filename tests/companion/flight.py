"""Shared flight scaffolding for the service tests: a fake FCU and a running service."""

from __future__ import annotations

import contextlib
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

from companion.api import Activity
from companion.sdnotify import SystemdNotifier
from companion.service import CompanionService
from tests.companion.conftest import make_settings, running, vehicle_name, wait_for
from tests.companion.fake_fcu import GUIDED, FakeFcu, Setpoint


@contextlib.asynccontextmanager
async def serving(fcu: FakeFcu, tmp_path: Path, *, mqtt_port: int = 1883,
                  notifier: SystemdNotifier | None = None, **sections: dict[str, Any]
                  ) -> AsyncIterator[CompanionService]:
    """A service connected to ``fcu`` and running for the block (the FCU outlives it)."""
    svc = CompanionService(make_settings(tmp_path, port=fcu.port, vehicle=fcu.vehicle,
                                         mqtt_port=mqtt_port, **sections),
                           notifier=notifier)
    async with running(svc):
        yield svc


@contextlib.asynccontextmanager
async def flying(tmp_path: Path, *, mqtt_port: int = 1883, fcu: dict[str, Any] | None = None,
                 notifier: SystemdNotifier | None = None, **sections: dict[str, Any]
                 ) -> AsyncIterator[tuple[FakeFcu, CompanionService]]:
    """A fake FCU hovering in the ready zone and a service connected to it, ready to start."""
    async with FakeFcu(mqtt_port=mqtt_port, vehicle=vehicle_name(), **(fcu or {})) as f, \
            serving(f, tmp_path, mqtt_port=mqtt_port, notifier=notifier, **sections) as svc:
        yield f, svc


async def ready(svc: CompanionService, timeout_s: float = 8.0) -> None:
    """Wait until every start check passes."""
    def ok() -> bool:
        return all(i.passed for i in svc.snapshot().checklist)
    try:
        await wait_for(ok, timeout_s, "the start checklist to pass", poll_s=0.05)
    except TimeoutError as exc:
        failing = [i.text for i in svc.snapshot().checklist if not i.passed]
        raise TimeoutError(f"{exc}: still failing {failing}") from exc


async def landing(svc: CompanionService, strategy: str = "TSLS") -> None:
    """Start a landing and wait until the state machine runs in GUIDED."""
    await ready(svc)
    r = svc.request_start(strategy)
    assert r.accepted, r.reasons
    await wait_for(lambda: svc.activity is Activity.LANDING, 3.0, "the landing to engage")


def after(fcu: FakeFcu, t_s: float) -> list[Setpoint]:
    """Setpoints the FCU received after ``t_s``."""
    return [s for s in fcu.setpoints if s.t_s > t_s]


def last_mode_change(fcu: FakeFcu) -> tuple[float, int, str]:
    return fcu.mode_changes[-1]


def assert_safe_end(fcu: FakeFcu, svc: CompanionService, *, abort_t_s: float) -> None:
    """After the abort: only zero/climb setpoints, none after the handback mode change,
    the vehicle out of GUIDED and the companion idle."""
    assert svc.activity is Activity.IDLE
    assert fcu.state.mode != GUIDED
    t_change = last_mode_change(fcu)[0]
    assert not after(fcu, t_change + 0.05), "setpoints after the handback"
    for sp in after(fcu, abort_t_s + 0.05):
        assert sp.vel[:2] == (0.0, 0.0), sp
        assert sp.vel[2] <= 0.0, sp
        assert sp.yaw_rate == 0.0
