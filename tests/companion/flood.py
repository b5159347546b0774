"""Publish malformed cable-pose messages at a given rate (run as a separate process so
the flood does not share the service's event loop).

Usage: python -m tests.companion.flood PORT TOPIC RATE_HZ SECONDS
Prints the number of messages published.
"""

from __future__ import annotations

import json
import sys
import time

import paho.mqtt.client as mqtt

BAD = [
    b"{not json",
    b'{"v": 1, "stamp": 1.0, "seq": 3}',                                    # missing cables
    b'{"v": 1, "stamp": NaN, "seq": 3, "cables": []}',
    json.dumps({"v": 1, "stamp": 2.0, "seq": 4, "cables": [
        {"id": 0, "y": 1e308, "z": 2.0, "yaw": 0.0, "quality": 1.0}]}).encode(),
    json.dumps({"v": 1, "stamp": 1.0, "seq": 0, "cables": [
        {"id": 0, "y": 0.1, "z": 2.0, "yaw": 0.0, "quality": 1.0}]}).encode(),  # old stamp
    bytes(range(256)) * 40,                                                # 10 kB garbage
]


def main() -> int:
    port, topic, rate, seconds = int(sys.argv[1]), sys.argv[2], float(sys.argv[3]), float(
        sys.argv[4])
    c = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2)
    c.max_queued_messages_set(0)
    c.connect("127.0.0.1", port)
    c.loop_start()
    n = 0
    t0 = time.monotonic()
    while (now := time.monotonic()) - t0 < seconds:
        c.publish(topic, BAD[n % len(BAD)], qos=0)
        n += 1
        ahead = t0 + n / rate - now
        if ahead > 0:
            time.sleep(ahead)
    time.sleep(0.2)
    c.loop_stop()
    c.disconnect()
    print(n)
    return 0


if __name__ == "__main__":
    sys.exit(main())
