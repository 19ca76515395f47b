"""The two things every starter of a vehicle, trainer or deploy process needs: a free loopback
UDP port to hand it, and a stop by pid that cannot hang (SIGTERM, then SIGKILL).

Used by the ground station's launchers, the benchmarks and the tests alike.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port on ``host`` that nobody holds right now (the OS picks it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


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
