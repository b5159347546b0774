"""Container / systemd health probe of the companion: exit 0 only when it is truly alive.

Asks the companion's ``/healthz`` (the pilot panel's liveness route: autopilot heartbeat
age, MQTT connected, control-loop tick age) and exits 0 only for an HTTP 200 whose JSON
says ``"ok": true``. Anything else — refused, timed out, 5xx, ``ok: false``, not JSON —
exits 1 with one line saying why. Standard library only, so it runs in the slim image.

    python healthcheck.py [URL]     (default $LINELANDER_HEALTH_URL or
                                     http://127.0.0.1:8080/healthz)
"""

from __future__ import annotations

import json
import os
import sys
import urllib.error
import urllib.request

DEFAULT_URL = "http://127.0.0.1:8080/healthz"


def probe(url: str, timeout_s: float = 2.0) -> tuple[bool, str]:
    """(healthy, one-line reason)."""
    try:
        with urllib.request.urlopen(url, timeout=timeout_s) as resp:
            status, body = resp.status, resp.read(65536)
    except urllib.error.HTTPError as exc:
        return False, f"unhealthy: HTTP {exc.code} from {url}"
    except (urllib.error.URLError, OSError) as exc:
        return False, f"unhealthy: no answer from {url}: {exc}"
    try:
        doc = json.loads(body)
    except ValueError:
        return False, f"unhealthy: {url} answered {status} without JSON"
    if status != 200 or not isinstance(doc, dict) or doc.get("ok") is not True:
        return False, f"unhealthy: {url} answered {status}: {json.dumps(doc)[:300]}"
    return True, f"healthy: {json.dumps(doc)[:300]}"


def main(argv: list[str]) -> int:
    url = argv[1] if len(argv) > 1 else os.environ.get("LINELANDER_HEALTH_URL", DEFAULT_URL)
    ok, text = probe(url)
    print(text)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv))
