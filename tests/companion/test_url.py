"""MAVLink connection URLs."""

from __future__ import annotations

import pytest

from companion.errors import LinkUrlError
from companion.links.url import LinkKind, MavlinkUrl, parse_mavlink_url


@pytest.mark.parametrize(("text", "expected"), [
    ("tcp:127.0.0.1:5760", MavlinkUrl(LinkKind.TCP, "127.0.0.1", 5760)),
    ("tcp://10.0.0.2:5762", MavlinkUrl(LinkKind.TCP, "10.0.0.2", 5762)),
    ("tcpout://localhost:5760", MavlinkUrl(LinkKind.TCP, "localhost", 5760)),
    ("udpin:0.0.0.0:14550", MavlinkUrl(LinkKind.UDP_IN, "0.0.0.0", 14550)),
    ("udpin://:14540", MavlinkUrl(LinkKind.UDP_IN, "0.0.0.0", 14540)),
    ("udpout:192.168.1.5:14550", MavlinkUrl(LinkKind.UDP_OUT, "192.168.1.5", 14550)),
    ("udp://[::1]:14550", MavlinkUrl(LinkKind.UDP_OUT, "::1", 14550)),
    ("serial:/dev/ttyAMA0:921600", MavlinkUrl(LinkKind.SERIAL, device="/dev/ttyAMA0",
                                              baud=921600)),
    ("serial:///dev/ttyACM0:57600", MavlinkUrl(LinkKind.SERIAL, device="/dev/ttyACM0",
                                               baud=57600)),
    ("/dev/serial/by-id/usb-ArduPilot", MavlinkUrl(LinkKind.SERIAL,
                                                   device="/dev/serial/by-id/usb-ArduPilot",
                                                   baud=115200)),
    ("/dev/ttyS1,57600", MavlinkUrl(LinkKind.SERIAL, device="/dev/ttyS1", baud=57600)),
])
def test_accepted_spellings(text: str, expected: MavlinkUrl) -> None:
    """Every documented spelling parses to its kind, address and baud."""
    assert parse_mavlink_url(text, default_baud=115200) == expected


@pytest.mark.parametrize("text", ["", "tcp:5760", "http://x:80", "tcp:host:99999",
                                  "serial:ttyUSB0:57600", "serial:/dev/ttyUSB0:1", "udpin"])
def test_refused_with_a_reason(text: str) -> None:
    """Malformed URLs raise LinkUrlError (a ValueError) instead of guessing."""
    with pytest.raises(LinkUrlError):
        parse_mavlink_url(text)
