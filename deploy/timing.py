"""Latency samples of the deploy loop on the monotonic clock, summarised in microseconds.

Every duration is the difference of two ``time.perf_counter_ns()`` readings (CLOCK_MONOTONIC
on Linux: never steps back, unaffected by wall-clock changes), kept as integer nanoseconds and
reported in µs: count, median, p99 and max. The p99 is the nearest-rank percentile — the
smallest sample that at least 99 % of the samples do not exceed — so it is always a measured
value, never an interpolation between two.
"""

from __future__ import annotations

import math
import time

import numpy as np

CLOCK = time.perf_counter_ns
"""The clock every deploy duration is read from (monotonic, ns)."""
CLOCK_NAME = "time.perf_counter_ns"
"""How the JSON names that clock."""


class LatencyRecorder:
    """Durations of one kind (ns), appended per control step, summarised on exit."""

    def __init__(self, name: str):
        self.name = name
        """What is timed, e.g. 'inference'."""
        self._ns: list[int] = []

    def add(self, start_ns: int, end_ns: int) -> None:
        """One duration from two CLOCK readings; ValueError if the clock ran backwards."""
        duration = end_ns - start_ns
        if duration < 0:
            raise ValueError(f"{self.name}: end {end_ns} ns before start {start_ns} ns "
                             "(not a monotonic clock?)")
        self._ns.append(duration)

    @property
    def count(self) -> int:
        """Samples so far."""
        return len(self._ns)

    def summary_us(self) -> dict[str, float | int | None]:
        """{'count', 'median_us', 'p99_us', 'max_us'}; the statistics are None without samples."""
        return summarize_us(self._ns)


def summarize_us(durations_ns) -> dict[str, float | int | None]:
    """Count, median, nearest-rank p99 and max of durations in ns, the statistics in µs."""
    ns = np.sort(np.asarray(durations_ns, dtype=np.int64))
    if ns.size == 0:
        return {"count": 0, "median_us": None, "p99_us": None, "max_us": None}
    rank = math.ceil(0.99 * ns.size)  # nearest rank, 1-based
    return {
        "count": int(ns.size),
        "median_us": float(np.median(ns)) / 1e3,
        "p99_us": float(ns[rank - 1]) / 1e3,
        "max_us": float(ns[-1]) / 1e3,
    }
