"""Errors raised by the companion service (the control core has its own, in
:mod:`companion.control.errors`).

Exception hierarchy::

    CompanionError                    base of everything raised here
    ├── ConfigError(ValueError)       settings refused at start (the message names the
    │                                 bad key); a bad gating table or success map raises
    │                                 the core's GatingTableError instead
    ├── LinkError                     a transport could not be opened or failed
    │   ├── LinkUrlError(ValueError)  a MAVLink URL is malformed
    │   └── LinkClosedError           the peer closed the link (EOF, device gone)
    └── RecordError                   a flight record cannot be written or read back

What is *not* an exception: a command the autopilot refuses (a COMMAND_ACK result the
control tick acts on), a refused landing start (a ``StartResponse`` with its
reasons), a rejected cable-pose message (a counted ``Rejection``), a watchdog firing (a
logged decision with its reaction). External input never raises past the boundary that
validates it.
"""

from __future__ import annotations

__all__ = [
    "CompanionError",
    "ConfigError",
    "LinkClosedError",
    "LinkError",
    "LinkUrlError",
    "RecordError",
]


class CompanionError(Exception):
    """Base class of the companion service's errors."""


class ConfigError(CompanionError, ValueError):
    """The configuration (settings, gating table, success map) is invalid or unsafe."""


class LinkError(CompanionError):
    """A transport could not be opened, or failed while in use."""


class LinkUrlError(LinkError, ValueError):
    """A MAVLink connection URL cannot be parsed."""


class LinkClosedError(LinkError):
    """The peer closed the link (TCP EOF, serial device gone)."""


class RecordError(CompanionError):
    """A flight record cannot be written or read back."""
