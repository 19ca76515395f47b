"""Closed-loop benchmark: the real vehicle process in lockstep against a hover controller process.

Three processes on loopback: the vehicle (``python -m flightstack --lockstep --api-link
instrumented --no-tlog --no-payload-link`` on free ports), the controller (``python -m
benchmarks.hover_controller``) bound to the vehicle's API remote port, and this process, whose
thread drains the GCS remote port so that the vehicle's full GCS telemetry is really delivered.
The vehicle is stopped by its pid (SIGTERM, then SIGKILL), and the controller too, whatever
happens.
"""

from __future__ import annotations

import json
import os
import select
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from benchmarks import pingpong
from benchmarks.stats import Row
from flightstack.core.layout import CONTROL_PERIOD_S
from flightstack.processes import stop_process

REPO_ROOT = Path(__file__).resolve().parent.parent
"""Working directory of the child processes (``benchmarks`` is importable from it)."""
READY_TIMEOUT_S = 30.0
"""Wait for the controller to bind its port."""
STOP_TIMEOUT_S = 5.0
"""SIGTERM grace before SIGKILL."""
SECTION = "closed loop, lockstep over MAVLink on loopback (3 processes)"
PARSE_TEXT = {"lazy": "header msgid scan, pymavlink decode of ODOMETRY only",
              "full": "pymavlink parse_buffer of every datagram"}
WAIT_TEXT = {"block": "blocking recvfrom", "spin": "busy-polling recvfrom (no sleep)"}
STATE_TEXT = {"disarmed": "resting disarmed on the ground",
              "armed": "armed OFFBOARD hovering at 1.5 m after reset"}


@dataclass(frozen=True)
class ClosedLoopConfig:
    """Sizes and phases of the closed-loop measurement."""

    warmup: int = 100
    """Unmeasured steps before each measurement."""
    steps: int = 2000
    """Steps per repetition."""
    reps: int = 5
    """Repetitions per phase."""
    phases: tuple[str, ...] = ("disarmed:lazy:spin", "armed:lazy:spin", "armed:lazy:block",
                               "armed:full:block")
    """STATE:PARSE[:WAIT] of each phase (see hover_controller); reps go round-robin. The
    headline (the issue's minimal controller) is lazy parse, busy-polling like the vehicle:
    a process that sleeps in recvfrom pays a wake-up every step (the block phases measure it)."""
    world: str = "cylinder"
    """The vehicle's world."""
    timeout_s: float = 150.0
    """Wall-time limit of the whole run."""
    vehicle_args: tuple[str, ...] = ()
    """Extra arguments of the vehicle (e.g. --spin-us 0), for diagnosis."""
    drain_gcs: bool = True
    """Drain the GCS remote port; False sends the GCS telemetry to a port nobody binds."""
    profile_path: Path | None = None
    """Run the vehicle under cProfile, writing its stats here (slows it; diagnosis only)."""
    controller_profile_path: Path | None = None
    """Run the controller under cProfile, writing its stats here (diagnosis only)."""


class GcsDrain:
    """A thread receiving (and discarding) everything sent to a bound UDP port."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.datagrams = 0
        self.bytes = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="gcs-drain", daemon=True)

    def __enter__(self) -> GcsDrain:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()

    def _run(self) -> None:
        buf = bytearray(65535)
        while not self._stop.is_set():
            try:
                n = self.sock.recv_into(buf)
            except TimeoutError:
                continue
            except OSError:
                return
            self.datagrams += 1
            self.bytes += n


def _read_line(proc: subprocess.Popen, timeout_s: float) -> str:
    """One line of the child's unbuffered stdout within timeout_s, '' on timeout or end."""
    ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
    return proc.stdout.readline().decode(errors="replace").strip() if ready else ""


def run_processes(config: ClosedLoopConfig) -> dict:
    """Start controller and vehicle, wait for the controller's result, stop both."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(REPO_ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]))
    controller = vehicle = None
    with GcsDrain() as drain, tempfile.TemporaryDirectory(prefix="mpcgps-bench-") as tmp:
        vehicle_log = Path(tmp) / "vehicle.log"
        try:
            controller_profile = ([] if config.controller_profile_path is None else
                                  ["-m", "cProfile", "-o", str(config.controller_profile_path)])
            controller = subprocess.Popen(
                [sys.executable, *controller_profile, "-m", "benchmarks.hover_controller",
                 "--phases", ",".join(config.phases), "--warmup", str(config.warmup),
                 "--steps", str(config.steps), "--reps", str(config.reps)],
                cwd=REPO_ROOT, env=env, stdout=subprocess.PIPE, bufsize=0)
            line = _read_line(controller, READY_TIMEOUT_S)
            if not line.startswith("READY "):
                raise RuntimeError(f"controller did not start: {line!r}")
            api_remote = int(line.split()[1])
            with open(vehicle_log, "wb") as log:
                profile = ([] if config.profile_path is None
                           else ["-m", "cProfile", "-o", str(config.profile_path)])
                vehicle = subprocess.Popen(
                    [sys.executable, *profile, "-m", "flightstack", "--lockstep", "--api-link",
                     "instrumented", "--no-tlog", "--world", config.world,
                     "--gcs-port", "0", "--gcs-remote-port",
                     str(drain.port if config.drain_gcs else 0),
                     "--api-port", "0", "--api-remote-port", str(api_remote),
                     "--no-payload-link", *config.vehicle_args],
                    cwd=REPO_ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
            t0 = time.monotonic()
            line = _read_line(controller, config.timeout_s)
            wall_s = time.monotonic() - t0
            result = json.loads(line) if line.startswith("{") else {"error": f"no result: {line!r}"}
        finally:
            vehicle_code = stop_process(vehicle, STOP_TIMEOUT_S)
            controller_code = stop_process(controller, STOP_TIMEOUT_S)
            if controller is not None:
                controller.stdout.close()
            log_text = vehicle_log.read_text(errors="replace") if vehicle_log.exists() else ""
        result.update(vehicle_exit_code=vehicle_code, controller_exit_code=controller_code,
                      gcs_datagrams=drain.datagrams, gcs_bytes=drain.bytes, wall_s=wall_s)
    if "error" in result or vehicle_code != 0:
        raise RuntimeError(f"closed loop failed: {result.get('error')}; vehicle exit "
                           f"{vehicle_code}; vehicle log tail:\n{log_text[-2000:]}")
    return result


def rows_from(result: dict, config: ClosedLoopConfig) -> list[Row]:
    """Table rows of each phase: real-time factor, round trip median/p99, step period, split."""
    rows = []
    for phase in result["phases"]:
        reps = phase["reps"]
        label = f"{phase['state']}, {phase['parse']} parse, {phase['wait']}"
        note = (f"{STATE_TEXT[phase['state']]}; controller: {PARSE_TEXT[phase['parse']]}, "
                f"{WAIT_TEXT[phase['wait']]}; {config.reps} x {config.steps} steps, each after "
                f"a reset and {config.warmup} warm-up steps, round-robin over the phases")

        headline = phase["parse"] == "lazy" and phase["wait"] == "spin"

        def col(key, reps=reps):
            return [r[key] for r in reps]

        rows += [
            Row(f"lockstep {label}: real-time factor", "x", col("real_time_factor"),
                target=100.0 if headline else None, section=SECTION,
                note=note if headline else note + " (informational: the headline minimal "
                "controller parses lazily and busy-polls)"),
            Row(f"lockstep {label}: step period", "µs", col("period_us_median"),
                section=SECTION, note="frame k -> frame k+1 at the controller, median per rep"),
            Row(f"lockstep {label}: round trip median", "µs", col("round_trip_us_median"),
                section=SECTION, note="command k sent -> frame k+1 received (vehicle side + "
                "loopback), per-rep median"),
            Row(f"lockstep {label}: round trip p99", "µs", col("round_trip_us_p99"),
                section=SECTION, note="per-rep 99th percentile of the same"),
            Row(f"lockstep {label}: controller busy", "µs/step",
                col("controller_busy_us_per_step"), section=SECTION,
                note="controller's own work per step (wall): parse every datagram, build, "
                "pack, sendto"),
            Row(f"lockstep {label}: controller CPU", "µs/step",
                col("controller_cpu_us_per_step"), section=SECTION,
                note="controller process CPU time per step (time.process_time_ns): with "
                "blocking waits, its work plus syscalls; spinning, all of the period"),
        ]
    steps = max(result.get("vehicle_steps", 0), 1)
    rows.append(Row("GCS telemetry drained", "bytes/step", [result["gcs_bytes"] / steps],
                    section=SECTION,
                    note=f"{result['gcs_datagrams']} datagrams drained from the GCS link over "
                    f"{steps} vehicle steps of {CONTROL_PERIOD_S} s (one value)"))
    return rows


def run(config: ClosedLoopConfig) -> tuple[list[Row], dict]:
    """The closed-loop rows (the UDP ping-pong floor first) and the raw controller result."""
    floor = pingpong.run(config.reps, config.steps)
    result = run_processes(config)
    return floor + rows_from(result, config), result
