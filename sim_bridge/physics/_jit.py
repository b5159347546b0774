"""The one place that decides how physics kernels are compiled.

Every kernel in ``sim_bridge.physics`` is plain Python over numpy arrays, compiled with
numba's ``njit``. ``jit`` marks per-trajectory building blocks (inlined into the batch
drivers); ``batch_drivers`` compiles one driver twice: serial (cheap for N = 1, the fake
FCU) and multi-threaded over the batch axis (the Monte Carlo study). Both come from the
same source, so there is one set of equations.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numba

# NB: numba's on-disk cache is keyed on each kernel's own source file, not on these options:
# after changing them, delete the cached *.nbi/*.nbc files under __pycache__.
# fastmath is deliberately off: its approximations broke sqrt(0) == 0 and NaN guards.
_OPTIONS: dict[str, Any] = {"cache": True, "nogil": True, "error_model": "numpy"}


def jit(func: Callable[..., Any]) -> Callable[..., Any]:
    """Compile a per-trajectory kernel (scalar/row code called from batch drivers)."""
    return numba.njit(**_OPTIONS)(func)


def batch_drivers(func: Callable[..., Any]) -> tuple[Callable[..., Any], Callable[..., Any]]:
    """Compile ``func`` (whose batch loop uses ``numba.prange``) as (serial, parallel)."""
    serial = numba.njit(**_OPTIONS)(func)
    parallel = numba.njit(parallel=True, **_OPTIONS)(func)
    return serial, parallel


PARALLEL_MIN_BATCH = 64
"""Below this batch size the serial driver is faster than spawning threads."""
