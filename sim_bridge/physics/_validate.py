"""Small validators used by the parameter NamedTuples' constructors."""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from sim_bridge.physics.errors import ParameterError


def finite(name: str, value: float) -> float:
    """Return ``value`` as float, raising ParameterError if it is NaN or infinite."""
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{name} must be a number, got {value!r}") from exc
    if not math.isfinite(v):
        raise ParameterError(f"{name} must be finite, got {value!r}")
    return v


def positive(name: str, value: float) -> float:
    """Finite and strictly positive."""
    v = finite(name, value)
    if v <= 0.0:
        raise ParameterError(f"{name} must be > 0, got {v!r}")
    return v


def non_negative(name: str, value: float) -> float:
    """Finite and >= 0."""
    v = finite(name, value)
    if v < 0.0:
        raise ParameterError(f"{name} must be >= 0, got {v!r}")
    return v


def in_range(name: str, value: float, lo: float, hi: float) -> float:
    """Finite and within [lo, hi]."""
    v = finite(name, value)
    if not lo <= v <= hi:
        raise ParameterError(f"{name} must be within [{lo}, {hi}], got {v!r}")
    return v


def finite_array(name: str, value: Iterable[float] | np.ndarray,
                 shape: tuple[int, ...] | None = None) -> np.ndarray:
    """A float64 array with every element finite and, if given, the exact shape."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{name} must be an array of numbers, got {value!r}") from exc
    if shape is not None and arr.shape != shape:
        raise ParameterError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name} must be finite everywhere, got {arr!r}")
    arr.setflags(write=False)
    return arr


def positive_array(name: str, value: Iterable[float] | np.ndarray,
                   shape: tuple[int, ...] | None = None) -> np.ndarray:
    """As finite_array, every element > 0."""
    arr = finite_array(name, value, shape)
    if np.any(arr <= 0.0):
        raise ParameterError(f"{name} must be > 0 everywhere, got {arr!r}")
    return arr


def time_step(name: str, dt_s: float) -> float:
    """A fixed integration step: finite, > 0 and no longer than 0.1 s."""
    v = positive(name, dt_s)
    if v > 0.1:
        raise ParameterError(f"{name} must be <= 0.1 s for a stable fixed step, got {v!r}")
    return v
