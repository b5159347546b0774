"""Errors raised by the control core.

Exception hierarchy::

    ControlError                     base of everything raised here
    ├── ParameterError(ValueError)   a parameter set is unsafe or malformed (raised when the
    │                                params object is built, never mid-run)
    └── GatingTableError(ValueError) a gating-table file cannot be read or does not validate

Inside the vectorised step functions failures are data, never exceptions: a non-finite
input becomes the ``INVALID_INPUT`` abort reason of that one trajectory, so one diverging
sample never kills a batch.
"""

from __future__ import annotations


class ControlError(Exception):
    """Base class of control-core errors."""


class ParameterError(ControlError, ValueError):
    """A control parameter is out of its safe domain (negative gain, NaN limit, ...)."""


class GatingTableError(ControlError, ValueError):
    """A gating table is malformed: unreadable file, unknown format or failed validation."""
