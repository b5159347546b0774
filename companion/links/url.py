"""MAVLink connection URLs → a typed description (no I/O).

Accepted spellings (pymavlink's and MAVSDK's):

=========================================  =============================================
``tcp:HOST:PORT``, ``tcp://HOST:PORT``,     TCP client (ArduPilot SITL, mavlink-router,
``tcpout://HOST:PORT``                      the fake FCU: one client per port)
``udpin:HOST:PORT``, ``udpin://HOST:PORT``  listen for datagrams; reply to the last sender
``udpout:HOST:PORT``, ``udpout://…``,       send datagrams to HOST:PORT, read the replies
``udp://HOST:PORT`` (= udpout)
``serial:/dev/ttyX:BAUD``,                  serial device (baud optional: the setting
``serial:///dev/ttyX:BAUD``, ``/dev/ttyX``  ``mavlink.baud`` fills it in)
=========================================  =============================================
"""

from __future__ import annotations

import re
from enum import StrEnum
from typing import NamedTuple

from companion.errors import LinkUrlError

__all__ = ["LinkKind", "MavlinkUrl", "parse_mavlink_url"]


class LinkKind(StrEnum):
    """Transport kinds."""

    TCP = "tcp"
    UDP_IN = "udpin"
    UDP_OUT = "udpout"
    SERIAL = "serial"


class MavlinkUrl(NamedTuple):
    """A parsed URL: ``host``/``port`` for the network kinds, ``device``/``baud`` for serial."""

    kind: LinkKind
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    def __str__(self) -> str:
        if self.kind is LinkKind.SERIAL:
            return f"serial:{self.device}:{self.baud}"
        return f"{self.kind.value}:{self.host}:{self.port}"


_SCHEMES = {"tcp": LinkKind.TCP, "tcpout": LinkKind.TCP, "udpin": LinkKind.UDP_IN,
            "udpout": LinkKind.UDP_OUT, "udp": LinkKind.UDP_OUT, "serial": LinkKind.SERIAL}
_HOSTPORT = re.compile(r"^(?P<host>\[[0-9a-fA-F:]+\]|[A-Za-z0-9_.-]*):(?P<port>\d{1,5})$")


def parse_mavlink_url(text: str, *, default_baud: int = 921600) -> MavlinkUrl:
    """Parse ``text``; raises :class:`LinkUrlError` saying what is wrong."""
    raw = text.strip()
    if not raw:
        raise LinkUrlError("empty MAVLink URL")
    if raw.startswith("/"):
        return _serial(raw, default_baud, raw)
    scheme, sep, rest = raw.partition(":")
    if not sep or scheme.lower() not in _SCHEMES:
        raise LinkUrlError(f"unknown MAVLink URL scheme in {text!r}; use one of "
                           f"{sorted(_SCHEMES)} or a /dev path")
    kind = _SCHEMES[scheme.lower()]
    if rest.startswith("//"):
        rest = rest[2:]
    if kind is LinkKind.SERIAL:
        return _serial(rest, default_baud, text)
    m = _HOSTPORT.match(rest)
    if not m:
        raise LinkUrlError(f"expected HOST:PORT in {text!r}")
    port = int(m["port"])
    if not 1 <= port <= 65535:
        raise LinkUrlError(f"port out of range in {text!r}")
    host = m["host"].strip("[]") or ("0.0.0.0" if kind is LinkKind.UDP_IN else "127.0.0.1")
    return MavlinkUrl(kind, host=host, port=port)


def _serial(rest: str, default_baud: int, text: str) -> MavlinkUrl:
    device, baud = rest, default_baud
    head, sep, tail = rest.rpartition(":")
    if sep and tail.isdigit():
        device, baud = head, int(tail)
    elif "," in rest:                          # pymavlink's "/dev/ttyX,57600"
        head, _, tail = rest.rpartition(",")
        if tail.isdigit():
            device, baud = head, int(tail)
    if not device.startswith("/"):
        raise LinkUrlError(f"serial device must be an absolute path in {text!r}")
    if not 1200 <= baud <= 12_000_000:
        raise LinkUrlError(f"baud rate out of range in {text!r}")
    return MavlinkUrl(LinkKind.SERIAL, device=device, baud=baud)
