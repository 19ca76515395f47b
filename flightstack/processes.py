"""The two things every starter of a vehicle, trainer or deploy process needs: a free loopback
UDP port to hand it, and a stop by pid that cannot hang (SIGTERM, then SIGKILL).

Used by the ground station's launchers, the benchmarks and the tests alike.
"""

from __future__ import annotations

import ctypes
import os
import random
import signal
import socket
import subprocess
import sys

from flightstack.core import ports

PR_SET_PDEATHSIG = 1
"""Linux prctl option: the signal a process gets when its parent dies."""


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port on ``host`` that nobody holds right now (the OS picks it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def instance_ports(instance: int) -> tuple[int, ...]:
    """The loopback UDP ports a vehicle of PX4 instance i uses (docs/design.md §1): its API peer's
    14540 + i, its own API 14580 + i and GCS 18570 + i."""
    return ports.api_peer_port(instance), ports.api_port(instance), ports.gcs_port(instance)


def udp_port_free(port: int, host: str = "127.0.0.1") -> bool:
    """Nobody holds this UDP port on host right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def free_instance_block(count: int, low: int = 100, high: int = 250) -> int:
    """The first of count consecutive PX4 instances in low..high whose ports are all free,
    tried at random starts (so that two launchers rarely pick the same block); RuntimeError
    if none is found."""
    rng = random.Random()
    for _ in range(200):
        first = rng.randrange(low, high - count + 1)
        if all(udp_port_free(p) for i in range(first, first + count) for p in instance_ports(i)):
            return first
    raise RuntimeError(f"no {count} consecutive PX4 instances in {low}..{high} have free ports")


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
