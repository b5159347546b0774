"""Helpers for the panel's tests: an app over a real (not running) service."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from pydantic import SecretStr

from companion.config import load_settings
from companion.panel import PanelSettings, create_app
from companion.panel.app import CSRF_HEADER, CSRF_VALUE
from companion.service import CompanionService

TOKEN = "pilot-secret-1"
HEADERS = {CSRF_HEADER: CSRF_VALUE}
"""What the page sends with every request."""


def panel_settings(**kw: object) -> PanelSettings:
    return PanelSettings(_env_file=None, token=SecretStr(TOKEN), **kw)  # type: ignore[arg-type]


@pytest.fixture
def service(tmp_path: Path) -> CompanionService:
    """A service that is built but not run (idle, no links)."""
    settings = load_settings(environ={}, records={"directory": str(tmp_path / "records")},
                             mqtt={"vehicle": "panel-test"})
    return CompanionService(settings)


@pytest.fixture
def client(service: CompanionService) -> Iterator[TestClient]:
    """A TestClient, not logged in."""
    with TestClient(create_app(service, panel_settings()), headers=HEADERS) as c:
        yield c


@pytest.fixture
def authed(client: TestClient) -> TestClient:
    """The same client, logged in."""
    r = client.post("/api/login", json={"token": TOKEN})
    assert r.status_code == 200, r.text
    return client
