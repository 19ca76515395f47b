"""Start the real SITL vehicle process on free loopback ports, and stop it by its pid.

Tests that need the vehicle use ``running_vehicle(...)``: it launches ``python -m flightstack``
with the one launcher (flightstack/launch.py: the vehicle binds ports the OS picks and reports
them), sending to two ports reserved for the test's clients (held bound until a client
takes one, so nobody, the vehicle included, can be given it meanwhile), and on exit sends
SIGTERM to the pid (SIGKILL if it does not stop within 5 s).
"""

from __future__ import annotations

import contextlib
import os
import queue
import re
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from flightstack.core.commandprotocol import command  # noqa: E402, F401 (re-exported)
from flightstack.launch import launch_vehicle  # noqa: E402
from flightstack.processes import stop_process  # noqa: E402, F401 (re-exported)

MAVPROXY = Path(sys.executable).parent / "mavproxy.py"
"""MAVProxy's console script in this venv."""


class ReservedPort:
    """A UDP port the OS picked, held by a bound socket until a test's client takes it: the
    client binds it at once after ``take``, so no process starting meanwhile is given it."""

    def __init__(self, host: str = "127.0.0.1"):
        self._sock: socket.socket | None = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((host, 0))
        self.port: int = self._sock.getsockname()[1]
        """The reserved port number (a vehicle may be told to send there before it is taken)."""

    def take(self) -> int:
        """Release the port to the caller, who binds it next; the port number."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        return self.port


@dataclass
class VehicleProcess:
    """A running vehicle: its process and the ports its clients listen on."""

    proc: subprocess.Popen
    """The vehicle process."""
    gcs_reserved: ReservedPort
    """Where the vehicle sends GCS telemetry, held until a client takes it."""
    api_reserved: ReservedPort
    """Where the vehicle sends API-link traffic, held until a client takes it."""
    gcs_local_port: int
    """The vehicle's own GCS port."""
    api_local_port: int
    """The vehicle's own API port."""
    payload_local_port: int
    """The vehicle's own payload port (0: no payload link)."""
    log_dir: Path
    """Where its .tlogs go."""
    system_id: int
    """Its MAVLink system id."""

    @property
    def gcs_port(self) -> int:
        """Where the vehicle sends GCS telemetry: read by the client that binds it next
        (udpin), which takes the reservation."""
        return self.gcs_reserved.take()

    @property
    def api_port(self) -> int:
        """Where the vehicle sends API-link traffic: read by the client that binds it next."""
        return self.api_reserved.take()

    @property
    def pid(self) -> int:
        """Process id."""
        return self.proc.pid

    def gcs(self, **kwargs):
        """A pymavlink connection listening on the GCS link."""
        return mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.gcs_port}",
                                          source_system=255, **kwargs)

    def api(self, **kwargs):
        """A pymavlink connection listening on the API link (as a companion computer)."""
        kwargs.setdefault("source_system", 1)
        kwargs.setdefault("source_component", 195)
        return mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.api_port}", **kwargs)

    def payload(self, **kwargs):
        """A pymavlink connection sending to the payload link (as a battery, component 180, of
        the vehicle's system): the link answers it once it has sent."""
        kwargs.setdefault("source_system", self.system_id)
        kwargs.setdefault("source_component", mavutil.mavlink.MAV_COMP_ID_BATTERY)
        return mavutil.mavlink_connection(f"udpout:127.0.0.1:{self.payload_local_port}",
                                          **kwargs)

    def alive(self) -> bool:
        """The process is still running."""
        return self.proc.poll() is None


def start_vehicle(tmp_path: Path, *args: str) -> VehicleProcess:
    """Launch ``python -m flightstack`` sending to two reserved ports, with the given extra
    arguments (a later ``--api-remote-port`` or ``--gcs-remote-port`` wins)."""
    tmp_path.mkdir(parents=True, exist_ok=True)
    gcs_remote, api_remote = ReservedPort(), ReservedPort()  # the test's clients take these
    log_dir = tmp_path / "logs"
    try:
        launched = launch_vehicle(["--gcs-remote-port", str(gcs_remote.port),
                                   "--api-remote-port", str(api_remote.port),
                                   "--log-dir", str(log_dir), *args],
                                  tmp_path / "vehicle.log", tied_to_caller=False)
    except BaseException:
        gcs_remote.take(), api_remote.take()
        raise
    instance = int(args[args.index("--instance") + 1]) if "--instance" in args else 0
    return VehicleProcess(launched.proc, gcs_remote, api_remote, launched.gcs_port,
                          launched.api_port, launched.payload_port, log_dir, 1 + instance)


def stop_vehicle(vehicle: VehicleProcess, timeout_s: float = 5.0) -> int:
    """SIGTERM the pid, then SIGKILL after timeout_s; returns the exit code. Ports no client
    took are released."""
    vehicle.gcs_reserved.take(), vehicle.api_reserved.take()
    return stop_process(vehicle.proc, timeout_s)


class LineReader:
    """Lines of a process's stdout with their arrival time, read on a thread (bounded waits)."""

    def __init__(self, stream):
        self.lines: queue.Queue[tuple[float, str]] = queue.Queue()
        self.seen: list[str] = []
        self._thread = threading.Thread(target=self._pump, args=(stream,), daemon=True)

    def start(self) -> LineReader:
        """Start reading."""
        self._thread.start()
        return self

    def _pump(self, stream) -> None:
        for raw in stream:
            self.lines.put((time.monotonic(), raw.decode(errors="replace").rstrip()))

    def wait_for(self, pattern: str, deadline: float) -> tuple[float, re.Match]:
        """(arrival time, match) of the first new line matching pattern before the deadline."""
        regex = re.compile(pattern)
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise AssertionError(f"no line matching {pattern!r}; output:\n"
                                     + "\n".join(self.seen[-40:]))
            try:
                stamp, line = self.lines.get(timeout=min(remaining, 0.5))
            except queue.Empty:
                continue
            self.seen.append(line)
            match = regex.search(line)
            if match:
                return stamp, match

    def drain(self, duration_s: float) -> None:
        """Keep reading for duration_s."""
        deadline = time.monotonic() + duration_s
        while (remaining := deadline - time.monotonic()) > 0:
            try:
                self.seen.append(self.lines.get(timeout=remaining)[1])
            except queue.Empty:
                break

    def join(self, timeout_s: float) -> None:
        """Wait for end of output and collect the rest."""
        self._thread.join(timeout_s)
        while not self.lines.empty():
            self.seen.append(self.lines.get_nowait()[1])


def wait_heartbeat(conn, timeout_s: float = 30.0):
    """The first HEARTBEAT from component 1, or an AssertionError after timeout_s."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        if msg is not None and msg.get_srcComponent() == 1:
            return msg
    raise AssertionError(f"no HEARTBEAT within {timeout_s} s")


@contextlib.contextmanager
def running_vehicle(tmp_path: Path, *args: str):
    """Context manager: a started vehicle, stopped by pid on exit."""
    vehicle = start_vehicle(tmp_path, *args)
    try:
        yield vehicle
    finally:
        code = stop_vehicle(vehicle)
        log = (tmp_path / "vehicle.log").read_text(errors="replace")
        assert code == 0, f"vehicle exited with {code}:\n{log[-3000:]}"


def recv_until(conn, predicate, timeout_s: float, types=None):
    """Receive until predicate(msg) holds; returns that message or None on timeout."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=types, blocking=True, timeout=0.5)
        if msg is not None and predicate(msg):
            return msg
    return None
