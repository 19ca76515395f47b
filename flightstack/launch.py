"""Starting a vehicle process on ports it picks itself, and learning which it got.

A launcher asks for local port 0 on every link and names a ports file; the vehicle binds,
then writes the ports it holds (``write_ports_file``); ``launch_vehicle`` waits for that file.
No port is bound, closed and handed on, so two launchers, or a user's PX4, MAVSDK or
QGroundControl starting meanwhile, can never be given the same port (docs/design.md §1). The
payload link, whose PX4 ports (14280+i, 14030+i) a launcher's caller never names, also gets no
remote: it answers only whoever sends to it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from flightstack.core.files import atomic_write
from flightstack.processes import die_with_parent, stop_process

PORT_NAMES = ("gcs_local", "gcs_remote", "api_local", "api_remote", "payload_local",
              "payload_remote")
"""The ports file's keys besides ``pid``: each link's bound port and the port it sends to
(0: none, the link answers whoever sends to it; both 0 for a vehicle without a payload link)."""
POLL_S = 0.01
"""How often the launcher looks for the ports file."""


def write_ports_file(path: Path, ports: dict[str, int]) -> None:
    """The vehicle's side: its bound and remote ports and its pid, as one JSON object, written
    whole or not at all."""
    record = {name: int(ports[name]) for name in PORT_NAMES} | {"pid": os.getpid()}
    atomic_write(Path(path), lambda f: f.write(json.dumps(record).encode()))


@dataclass
class LaunchedVehicle:
    """A vehicle process that has bound its links."""

    proc: subprocess.Popen
    """The process (stop it with ``stop``)."""
    ports: dict[str, int]
    """What it wrote to its ports file (``PORT_NAMES``)."""
    log_path: Path
    """Its stdout and stderr."""

    @property
    def gcs_port(self) -> int:
        """The vehicle's own GCS port (send to it to be answered on the GCS link)."""
        return self.ports["gcs_local"]

    @property
    def api_port(self) -> int:
        """The vehicle's own API port."""
        return self.ports["api_local"]

    @property
    def payload_port(self) -> int:
        """The vehicle's own payload port (0: it has no payload link)."""
        return self.ports["payload_local"]

    def alive(self) -> bool:
        """The process runs."""
        return self.proc.poll() is None

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """SIGTERM, then SIGKILL after timeout_s; the exit code."""
        return stop_process(self.proc, timeout_s)


def launch_vehicle(args: list[str], log_path: Path, *, timeout_s: float = 60.0,
                   tied_to_caller: bool = True) -> LaunchedVehicle:
    """Start ``python -m flightstack`` with ``args`` and wait until it has bound its links.

    Every local port is 0 (the OS picks) unless ``args`` give ``--gcs-port``, ``--api-port``
    or ``--payload-port``, and the payload link sends nowhere unless they give
    ``--payload-remote-port`` (or open none: ``--no-payload-link``). With ``tied_to_caller``
    the vehicle gets SIGTERM when the calling thread ends (``die_with_parent``). Raises
    RuntimeError with the vehicle's last log line when it exits before binding (a busy port, a
    bad world), TimeoutError after ``timeout_s``, which starts once the vehicle's kernels are
    compiled: a machine's first run compiles them here first, announced
    (``flightstack.kernels.prepare_if_cold``), not unseen in the vehicle.
    """
    from flightstack import kernels  # numba: only when a vehicle is launched

    kernels.prepare_if_cold()
    log_path = Path(log_path)
    log_path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="mpcgps-launch-") as tmp:
        ports_file = Path(tmp) / "ports.json"
        cmd = [sys.executable, "-m", "flightstack", *args, "--ports-file", str(ports_file)]
        flags = ("--gcs-port", "--api-port") if "--no-payload-link" in args else (
            "--gcs-port", "--api-port", "--payload-port", "--payload-remote-port")
        for flag in flags:
            if flag not in args:
                cmd += [flag, "0"]
        with open(log_path, "ab") as out:
            proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT,
                                    preexec_fn=die_with_parent if tied_to_caller else None)
        deadline = time.monotonic() + timeout_s
        while not ports_file.exists():
            if proc.poll() is not None:
                raise RuntimeError(f"the vehicle exited with {proc.returncode} before binding "
                                   f"its links: {last_line(log_path)}")
            if time.monotonic() > deadline:
                stop_process(proc)
                raise TimeoutError(f"the vehicle bound no links within {timeout_s:g} s "
                                   f"(log: {log_path})")
            time.sleep(POLL_S)
        ports = json.loads(ports_file.read_text())
    return LaunchedVehicle(proc, {name: ports[name] for name in PORT_NAMES}, log_path)


def last_line(log_path: Path) -> str:
    """The last non-empty line of a log file, or a note that it has none."""
    try:
        lines = log_path.read_text(errors="replace").strip().splitlines()
    except OSError:
        lines = []
    return lines[-1] if lines else "it logged nothing"
