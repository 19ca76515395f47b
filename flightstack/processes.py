"""What every starter of a vehicle, trainer or deploy process needs: a child that dies with
its launcher, and a stop by pid that cannot hang (SIGTERM, then SIGKILL).

Used by the vehicle launcher (flightstack/launch.py), the evaluator, the benchmarks and the
tests alike.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys

PR_SET_PDEATHSIG = 1
"""Linux prctl option: the signal a process gets when its parent dies."""


def die_with_parent() -> None:
    """Ask Linux to SIGTERM this process when the thread that started it exits (no-op
    elsewhere): a ``preexec_fn``, so that nothing outlives a launcher killed with SIGKILL."""
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def stop_process(proc: subprocess.Popen | None, timeout_s: float = 5.0) -> int | None:
    """SIGTERM ``proc`` by its pid, SIGKILL it after ``timeout_s``; its exit code (None if it
    was never started)."""
    if proc is None:
        return None
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGTERM)
        try:
            return proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            os.kill(proc.pid, signal.SIGKILL)
    return proc.wait()
