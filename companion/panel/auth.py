"""Sessions (opaque random ids, in memory) and the login rate limiter. No I/O."""

from __future__ import annotations

import hmac
import math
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
    """Session id → expiry (monotonic s). A session lasts ``ttl_s`` from its last
    :meth:`refresh` (the state WebSocket refreshes it while open, ``GET /api/session``
    too), so an open panel is never logged out mid-flight."""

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

    def refresh(self, sid: str | None) -> bool:
        """Extend a valid session to ``ttl_s`` from now; False (nothing done) if it ended."""
        if not self.valid(sid):
            return False
        assert sid is not None
        self._expiry[sid] = self.clock() + self.ttl_s
        return True

    def close(self, sid: str | None) -> None:
        if sid:
            self._expiry.pop(sid, None)


@dataclass
class LoginLimiter:
    """At most ``max_failures`` failed logins per client, and ``max_total`` from all
    clients together, in any ``window_s``. Stamps older than the window are dropped, and so
    are clients left with none, so memory stays bounded by ``max_total`` clients (a client
    is only counted while the limiter lets it try). An address that logged in with the
    right token within ``trusted_s`` (the pilot's tablet) is exempt from the global cap —
    still not from its own limit — so failures sprayed from elsewhere cannot lock the pilot
    out of the panel (and out of ABORT)."""

    max_failures: int
    window_s: float
    clock: Callable[[], float]
    max_total: int = 50
    trusted_s: float = 86_400.0
    _fails: dict[str, deque[float]] = field(default_factory=dict)
    _trusted: dict[str, float] = field(default_factory=dict)
    _all: deque[float] = field(default_factory=deque)

    def _prune(self, now: float) -> None:
        horizon = now - self.window_s
        while self._all and self._all[0] <= horizon:
            self._all.popleft()
        for client in list(self._fails):
            q = self._fails[client]
            while q and q[0] <= horizon:
                q.popleft()
            if not q:
                del self._fails[client]

    def blocked_for_s(self, client: str) -> float:
        """0 if the client may try; else seconds until it may."""
        now = self.clock()
        self._prune(now)
        wait_s = 0.0
        q = self._fails.get(client)
        if q is not None and len(q) >= self.max_failures:
            wait_s = q[len(q) - self.max_failures] + self.window_s - now
        trusted = now - self._trusted.get(client, -math.inf) <= self.trusted_s
        if len(self._all) >= self.max_total and not trusted:
            wait_s = max(wait_s, self._all[len(self._all) - self.max_total] + self.window_s - now)
        return max(0.0, wait_s)

    def failed(self, client: str) -> int:
        """Count a wrong token; returns the client's failures within the window."""
        now = self.clock()
        self._prune(now)
        q = self._fails.setdefault(client, deque())
        q.append(now)
        self._all.append(now)
        return len(q)

    def succeeded(self, client: str) -> None:
        self._fails.pop(client, None)
        self._trusted[client] = self.clock()

    @property
    def clients(self) -> int:
        """Clients with a failure within the window (after the last prune)."""
        return len(self._fails)
