"""Validators used by the parameter dataclasses' ``__post_init__``.

Each returns the value coerced to ``float`` and raises :class:`ParameterError` naming the
field, so a bad configuration fails when the params object is built, not in flight.
"""

from __future__ import annotations

import math

from companion.control.errors import ParameterError


def number(name: str, value: object) -> float:
    """``value`` as a float (NaN allowed through to the caller's checks)."""
    if isinstance(value, bool):
        raise ParameterError(f"{name} must be a number, got {value!r}")
    try:
        return float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{name} must be a number, got {value!r}") from exc


def finite(name: str, value: object) -> float:
    """Finite float."""
    v = number(name, value)
    if not math.isfinite(v):
        raise ParameterError(f"{name} must be finite, got {value!r}")
    return v


def positive(name: str, value: object) -> float:
    """Finite and > 0."""
    v = finite(name, value)
    if v <= 0.0:
        raise ParameterError(f"{name} must be > 0, got {v!r}")
    return v


def non_negative(name: str, value: object) -> float:
    """Finite and >= 0."""
    v = finite(name, value)
    if v < 0.0:
        raise ParameterError(f"{name} must be >= 0, got {v!r}")
    return v


def limit(name: str, value: object) -> float:
    """A threshold: > 0, may be ``inf`` (meaning "this check is disabled")."""
    v = number(name, value)
    if not v > 0.0:
        raise ParameterError(f"{name} must be > 0 (inf disables the check), got {value!r}")
    return v


def in_range(name: str, value: object, lo: float, hi: float) -> float:
    """Finite and within [lo, hi]."""
    v = finite(name, value)
    if not lo <= v <= hi:
        raise ParameterError(f"{name} must be within [{lo}, {hi}], got {v!r}")
    return v


def below(name: str, value: float, other_name: str, other: float) -> None:
    """Require ``value < other``."""
    if not value < other:
        raise ParameterError(f"{name} ({value!r}) must be < {other_name} ({other!r})")
