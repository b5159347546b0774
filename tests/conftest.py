"""Shared fixtures for every test."""

from __future__ import annotations

import pytest


@pytest.fixture(autouse=True)
def _no_systemd_notify(monkeypatch: pytest.MonkeyPatch) -> None:
    """No test talks to a real systemd: a service built without a notifier stays a no-op."""
    for name in ("NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID"):
        monkeypatch.delenv(name, raising=False)
