"""The floor of a lockstep step: a UDP round trip between two processes on loopback.

``run`` starts an echo process (``python -m benchmarks.pingpong --echo``) and times datagrams of
a frame's size (~650 bytes, answered with a command's size, ~60 bytes) with time.perf_counter_ns.
Two cases: the echo spins (polls without sleeping, as the vehicle does for 2 ms in lockstep)
while the sender blocks in recvfrom (as the hover controller does), so each round trip has one
wake-up; and both block, two wake-ups. No MAVLink, no work: what remains of a lockstep step
once the vehicle and controller take no time.
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

from benchmarks.stats import Row

FRAME_BYTES = 650
"""About the instrumented frame's datagram."""
REPLY_BYTES = 60
"""About a SET_ACTUATOR_CONTROL_TARGET frame."""
REPO_ROOT = Path(__file__).resolve().parent.parent
SECTION = "closed loop, lockstep over MAVLink on loopback (3 processes)"


def echo(spin: bool) -> int:
    """Echo process: answer every datagram with REPLY_BYTES until an empty one arrives."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    print(f"READY {sock.getsockname()[1]}", flush=True)
    sock.setblocking(not spin)
    reply = bytes(REPLY_BYTES)
    while True:
        try:
            data, addr = sock.recvfrom(65535)
        except BlockingIOError:
            os.sched_yield()
            continue
        if not data:
            return 0
        sock.sendto(reply, addr)


def round_trips(port: int, count: int) -> list[float]:
    """count blocking round trips to the echo on port (µs each)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(5.0)
    frame = bytes(FRAME_BYTES)
    out = []
    try:
        for _ in range(count):
            t0 = time.perf_counter_ns()
            sock.sendto(frame, ("127.0.0.1", port))
            sock.recvfrom(65535)
            out.append((time.perf_counter_ns() - t0) / 1e3)
    finally:
        sock.close()
    return out


def run(reps: int, count: int) -> list[Row]:
    """Rows: median round trip per repetition, echo spinning and echo blocking."""
    rows = []
    for spin in (True, False):
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(
            [str(REPO_ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]))
        args = [sys.executable, "-m", "benchmarks.pingpong", "--echo"] + (["--spin"] if spin
                                                                          else [])
        proc = subprocess.Popen(args, cwd=REPO_ROOT, env=env, stdout=subprocess.PIPE)
        try:
            line = proc.stdout.readline().decode().split()
            if len(line) != 2 or line[0] != "READY":
                raise RuntimeError(f"echo process did not start: {line}")
            port = int(line[1])
            round_trips(port, 200)
            medians = [statistics.median(round_trips(port, count)) for _ in range(reps)]
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as stop:
                stop.sendto(b"", ("127.0.0.1", port))
            proc.wait(5.0)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            proc.stdout.close()
        who = "echo spins, sender blocks" if spin else "both block"
        rows.append(Row(f"UDP ping-pong, {who}", "µs", medians, section=SECTION,
                        note=f"{FRAME_BYTES} B out, {REPLY_BYTES} B back between two "
                        f"processes, no work: the floor of a step; median of {count} per rep"))
    return rows


def main(argv: list[str] | None = None) -> int:
    """The echo process's entry point."""
    p = argparse.ArgumentParser(prog="python -m benchmarks.pingpong")
    p.add_argument("--echo", action="store_true", help="run the echo side")
    p.add_argument("--spin", action="store_true", help="poll without sleeping")
    args = p.parse_args(argv)
    if not args.echo:
        p.error("only --echo is a command; the benchmark runs from python -m benchmarks")
    return echo(args.spin)


if __name__ == "__main__":
    sys.exit(main())
