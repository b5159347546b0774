"""Flood the pilot panel from another process: ``python -m tests.reliability.flood_panel
BASE_URL COOKIE SECONDS THREADS`` hammers GET /api/state, /healthz and /api/records as
fast as the panel answers; prints {"requests": n, "ok": n (200 answers), "errors": n
(transport errors), "status": {code: n}} at the end."""

from __future__ import annotations

import json
import sys
import threading
import time

import httpx2 as httpx


def main(base: str, cookie: str, seconds: float, threads: int) -> None:
    counts = {"requests": 0, "ok": 0, "errors": 0}
    status: dict[int, int] = {}
    lock = threading.Lock()
    stop = time.monotonic() + seconds

    def worker(k: int) -> None:
        paths = ["/api/state", "/healthz", "/api/records"]
        with httpx.Client(base_url=base, cookies={"linelander_session": cookie},
                          timeout=2.0) as c:
            i = k
            while time.monotonic() < stop:
                code: int | None
                try:
                    code = c.get(paths[i % len(paths)]).status_code
                except httpx.HTTPError:
                    code = None
                i += 1
                with lock:
                    counts["requests"] += 1
                    counts["ok"] += code == 200
                    counts["errors"] += code is None
                    if code is not None:
                        status[code] = status.get(code, 0) + 1
    ts = [threading.Thread(target=worker, args=(k,)) for k in range(threads)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    print(json.dumps({**counts, "status": status}), flush=True)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], float(sys.argv[3]), int(sys.argv[4]))
