"""The one place that decides how physics kernels are compiled and spread over cores.

Every kernel in ``sim_bridge.physics`` is plain Python over numpy arrays, compiled with
numba's ``njit``. ``jit`` marks per-trajectory building blocks (inlined into the batch
drivers). ``batch_drivers`` compiles one batch driver — a function ``f(lo, hi, *args)``
that loops ``for i in range(lo, hi)`` over trajectories — and returns two callables with
the signature ``(n, *args)``: serial (cheap for N = 1, the fake FCU) and threaded (the
Monte Carlo study), which splits ``[0, n)`` into contiguous blocks run concurrently on a
thread pool (the compiled code releases the GIL). Both run the same machine code per
trajectory, so they give bit-identical numbers.

numba's own ``parallel=True`` is not used: its parfor lowering cannot pass our parameter
NamedTuples (which nest arrays) to the worker gufunc, and its cache entries collide with
the serial build's.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numba

# NB: numba's on-disk cache is keyed on each kernel's own source file, not on these options:
# after changing them, delete the cached *.nbi/*.nbc files under __pycache__.
# fastmath is deliberately off: its approximations broke sqrt(0) == 0 and NaN guards.
_OPTIONS: dict[str, Any] = {"cache": True, "nogil": True, "error_model": "numpy"}

PARALLEL_MIN_BATCH = 64
"""Below this batch size the serial driver is faster than handing blocks to threads."""


def _env_threads() -> int:
    raw = os.environ.get("LINELANDER_THREADS", "")
    if raw.strip():
        try:
            value = int(raw)
        except ValueError as exc:
            raise ValueError(f"LINELANDER_THREADS must be an integer, got {raw!r}") from exc
        if value < 1:
            raise ValueError(f"LINELANDER_THREADS must be >= 1, got {value}")
        return value
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
               else (os.cpu_count() or 1))


_THREADS = _env_threads()
_POOL: ThreadPoolExecutor | None = None


def set_threads(n: int) -> None:
    """Number of threads the threaded drivers use (1 = always serial; e.g. in Dask workers)."""
    global _THREADS, _POOL
    if n < 1:
        raise ValueError(f"threads must be >= 1, got {n}")
    if n != _THREADS and _POOL is not None:
        _POOL.shutdown(wait=True)
        _POOL = None
    _THREADS = n


def threads() -> int:
    """Threads the threaded drivers use."""
    return _THREADS


def jit(func: Callable[..., Any]) -> Callable[..., Any]:
    """Compile a per-trajectory kernel (scalar/row code called from batch drivers)."""
    return numba.njit(**_OPTIONS)(func)


def batch_drivers(func: Callable[..., Any]
                  ) -> tuple[Callable[..., None], Callable[..., None]]:
    """Compile ``func(lo, hi, *args)`` and return ``(serial, threaded)``, each ``(n, *args)``."""
    compiled = numba.njit(**_OPTIONS)(func)

    def serial(n: int, *args: Any) -> None:
        compiled(0, int(n), *args)

    def threaded(n: int, *args: Any) -> None:
        global _POOL
        n = int(n)
        t = min(_THREADS, n)
        if t <= 1:
            compiled(0, n, *args)
            return
        if _POOL is None:
            _POOL = ThreadPoolExecutor(max_workers=_THREADS, thread_name_prefix="physics")
        bounds = [n * k // t for k in range(t + 1)]
        futures = [_POOL.submit(compiled, bounds[k], bounds[k + 1], *args)
                   for k in range(1, t)]
        compiled(bounds[0], bounds[1], *args)  # this thread does the first block
        for f in futures:
            f.result()

    serial.__doc__ = threaded.__doc__ = func.__doc__
    return serial, threaded
