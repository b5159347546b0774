"""Flood the pilot panel from another process: ``python -m tests.reliability.flood_panel
BASE_URL COOKIE SECONDS THREADS`` hammers GET /api/state, /healthz and /api/records as
fast as the panel answers; prints {"requests": n, "errors": n} at the end."""

from __future__ import annotations

import json
import sys
import threading
import time

import httpx2 as httpx


def main(base: str, cookie: str, seconds: float, threads: int) -> None:
    counts = {"requests": 0, "errors": 0}
    lock = threading.Lock()
    stop = time.monotonic() + seconds

    def worker(k: int) -> None:
        paths = ["/api/state", "/healthz", "/api/records"]
        with httpx.Client(base_url=base, cookies={"linelander_session": cookie},
                          timeout=2.0) as c:
            i = k
            while time.monotonic() < stop:
                try:
                    c.get(paths[i % len(paths)])
                    ok = True
                except httpx.HTTPError:
                    ok = False
                i += 1
                with lock:
                    counts["requests"] += 1
                    counts["errors"] += not ok
    ts = [threading.Thread(target=worker, args=(k,)) for k in range(threads)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    print(json.dumps(counts), flush=True)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], float(sys.argv[3]), int(sys.argv[4]))
