"""Two toy kernel stages for tests/unit/test_kernels.py: tiny numba kernels cached in the test's
own NUMBA_CACHE_DIR, so a test sees a machine's first run (and its second) in seconds."""

from __future__ import annotations

import time

import numba

from flightstack import kernels

SLOW_EXTRA_S = 4.0
"""How much longer the slow stage takes to compile than the quick one: it stands in for a
long compile, so the quick stage finishes well before it."""


@numba.njit(cache=True)
def quick_kernel(x: float) -> float:
    """The quick stage's kernel."""
    return x + 1.0


@numba.njit(cache=True)
def slow_kernel(x: float) -> float:
    """The slow stage's kernel."""
    return 2.0 * x


def quick() -> None:
    """Compile (or load) the quick kernel."""
    quick_kernel(1.0)


def slow() -> None:
    """Compile the slow kernel SLOW_EXTRA_S more slowly than the quick one; load it at once."""
    if not kernels.compiled(STAGES[1]):
        time.sleep(SLOW_EXTRA_S)
    slow_kernel(1.0)


STAGES = (
    kernels.Stage("the quick toy kernel", "tests.unit.toystages:quick",
                  "tests.unit.toystages:quick_kernel", 1.0),
    kernels.Stage("the slow toy kernel", "tests.unit.toystages:slow",
                  "tests.unit.toystages:slow_kernel", 2.0),
)
"""In the order prepare makes them ready in one process: the quick one first."""
