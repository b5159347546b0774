"""Sessions (opaque random ids, in memory) and the login rate limiter. No I/O."""

from __future__ import annotations

import hmac
import secrets
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

__all__ = ["COOKIE", "LoginLimiter", "Sessions", "token_matches"]

COOKIE = "linelander_session"


def token_matches(given: str, expected: str) -> bool:
    """Constant-time comparison."""
    return hmac.compare_digest(given.encode(), expected.encode())


@dataclass
class Sessions:
    """Session id → expiry (monotonic s)."""

    ttl_s: float
    clock: Callable[[], float]
    _expiry: dict[str, float] = field(default_factory=dict)

    def open(self) -> str:
        now = self.clock()
        self._expiry = {k: t for k, t in self._expiry.items() if t > now}
        sid = secrets.token_urlsafe(32)
        self._expiry[sid] = now + self.ttl_s
        return sid

    def valid(self, sid: str | None) -> bool:
        if not sid:
            return False
        t = self._expiry.get(sid)
        if t is None:
            return False
        if t <= self.clock():
            del self._expiry[sid]
            return False
        return True

    def close(self, sid: str | None) -> None:
        if sid:
            self._expiry.pop(sid, None)


@dataclass
class LoginLimiter:
    """At most ``max_failures`` failed logins per client in ``window_s``."""

    max_failures: int
    window_s: float
    clock: Callable[[], float]
    _fails: dict[str, deque[float]] = field(default_factory=dict)

    def _recent(self, client: str) -> deque[float]:
        q = self._fails.setdefault(client, deque())
        now = self.clock()
        while q and q[0] <= now - self.window_s:
            q.popleft()
        return q

    def blocked_for_s(self, client: str) -> float:
        """0 if the client may try; else seconds until it may."""
        q = self._recent(client)
        if len(q) < self.max_failures:
            return 0.0
        return max(0.0, q[0] + self.window_s - self.clock())

    def failed(self, client: str) -> None:
        self._recent(client).append(self.clock())
        if len(self._fails) > 10_000:          # bound memory under a flood of addresses
            self._fails = {k: v for k, v in self._fails.items() if v}

    def succeeded(self, client: str) -> None:
        self._fails.pop(client, None)
