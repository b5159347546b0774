"""Sessions and the login limiter (pure, with a fake clock)."""

from __future__ import annotations

import pytest
from pydantic import SecretStr, ValidationError

from companion.panel import PanelSettings
from companion.panel.auth import LoginLimiter, Sessions, token_matches


def test_sessions_expire() -> None:
    """A session is valid until its TTL, then gone; closing ends it at once."""
    now = [0.0]
    s = Sessions(10.0, lambda: now[0])
    a, b = s.open(), s.open()
    assert a != b
    assert s.valid(a)
    s.close(b)
    assert not s.valid(b)
    now[0] = 10.5
    assert not s.valid(a)
    assert not s.valid(None)


def test_limiter_counts_per_client() -> None:
    """Failures of one address do not block another; success clears the count."""
    now = [0.0]
    lim = LoginLimiter(3, 60.0, lambda: now[0])
    for _ in range(3):
        lim.failed("10.0.0.1")
    assert lim.blocked_for_s("10.0.0.1") == pytest.approx(60.0)
    assert lim.blocked_for_s("10.0.0.2") == 0.0
    now[0] = 30.0
    assert lim.blocked_for_s("10.0.0.1") == pytest.approx(30.0)
    lim.succeeded("10.0.0.1")
    assert lim.blocked_for_s("10.0.0.1") == 0.0


def test_token_compare() -> None:
    assert token_matches("abcd", "abcd")
    assert not token_matches("abce", "abcd")


def test_settings_from_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    """LINELANDER_PANEL_* configure the bind address, port and token; short tokens and
    WebSocket rates outside 10–20 Hz are refused."""
    monkeypatch.setenv("LINELANDER_PANEL_HOST", "0.0.0.0")
    monkeypatch.setenv("LINELANDER_PANEL_PORT", "9000")
    monkeypatch.setenv("LINELANDER_PANEL_TOKEN", "field-pin-77")
    s = PanelSettings()
    assert (s.host, s.port) == ("0.0.0.0", 9000)
    assert s.with_token().token == SecretStr("field-pin-77")
    monkeypatch.setenv("LINELANDER_PANEL_TOKEN", "123")
    with pytest.raises(ValidationError):
        PanelSettings()
    monkeypatch.delenv("LINELANDER_PANEL_TOKEN")
    with pytest.raises(ValidationError):
        PanelSettings(ws_rate_hz=50.0)
    generated = PanelSettings().with_token().token
    assert generated is not None
    assert len(generated.get_secret_value()) >= 12


def test_refresh_extends_a_session_but_not_an_ended_one() -> None:
    """refresh() moves the expiry to ttl from now; an expired or closed session stays gone."""
    now = [0.0]
    s = Sessions(10.0, lambda: now[0])
    a, b = s.open(), s.open()
    now[0] = 8.0
    assert s.refresh(a)
    now[0] = 15.0
    assert s.valid(a)
    assert not s.refresh(b)
    assert not s.valid(b)
    s.close(a)
    assert not s.refresh(a)
    assert not s.refresh(None)


def test_limiter_prunes_clients_whose_failures_expired() -> None:
    """Addresses whose failures all left the window are forgotten, not kept as empty
    deques (memory stays bounded under a flood of addresses)."""
    now = [0.0]
    lim = LoginLimiter(3, 10.0, lambda: now[0], max_total=10_000)
    for k in range(500):
        lim.failed(f"10.0.{k // 256}.{k % 256}")
    assert lim.clients == 500
    now[0] = 11.0
    lim.failed("10.9.9.9")
    assert lim.clients == 1
    now[0] = 30.0
    assert lim.blocked_for_s("10.9.9.9") == 0.0
    assert lim.clients == 0


def test_limiter_caps_failures_from_all_clients() -> None:
    """Past max_total failures in the window, every address is blocked until the oldest
    of them leaves the window; one failure per address cannot get around it."""
    now = [0.0]
    lim = LoginLimiter(5, 60.0, lambda: now[0], max_total=20)
    for k in range(20):
        now[0] = float(k)
        assert lim.blocked_for_s(f"10.0.0.{k}") == 0.0
        lim.failed(f"10.0.0.{k}")
    assert lim.blocked_for_s("10.0.0.200") == pytest.approx(60.0 - 19.0)
    assert lim.clients <= 20
    now[0] = 60.5                           # the first failure has left the window
    assert lim.blocked_for_s("10.0.0.200") == 0.0


def test_the_pilots_tablet_is_not_locked_out_by_sprayed_failures() -> None:
    """Failures sprayed from many addresses reach the global cap: a stranger is blocked, but
    the address that logged in with the right token earlier may still try (its own
    per-client limit still applies)."""
    now = [0.0]
    lim = LoginLimiter(3, 60.0, lambda: now[0], max_total=10)
    lim.succeeded("10.0.0.5")                            # the pilot's tablet, this morning
    now[0] = 3600.0
    for k in range(10):
        lim.failed(f"10.0.1.{k}")
    assert lim.blocked_for_s("10.0.2.1") > 0.0
    assert lim.blocked_for_s("10.0.0.5") == 0.0
    for _ in range(3):
        lim.failed("10.0.0.5")
    assert lim.blocked_for_s("10.0.0.5") > 0.0
