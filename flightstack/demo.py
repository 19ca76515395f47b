"""``mpcgps demo``: a short end-to-end flight on the embedded default world.

Starts the SITL vehicle process on the ``cylinder`` world, connects to its GCS link as a ground
station would, arms, takes off under the built-in controller, holds, lands, and prints a table
of what happened with the path of each .tlog. (Later stages of the pipeline extend the demo to
training and deploying a policy.)
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from flightstack.core.codec import mavlink  # noqa: E402

TAKEOFF_ALT_M = 2.5
"""MIS_TAKEOFF_ALT default."""


def _free_port() -> int:
    """A free UDP port on loopback."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class DemoError(RuntimeError):
    """A demo step did not happen in time."""


def _wait(conn, kind, predicate, timeout_s: float, what: str):
    """Next message of ``kind`` satisfying predicate, or DemoError naming ``what``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=kind, blocking=True, timeout=0.5)
        if msg is not None and predicate(msg):
            return msg
    raise DemoError(f"timed out after {timeout_s:.0f} s waiting for {what}")


def _command(conn, system_id: int, cmd: int, *params: float) -> None:
    """COMMAND_LONG to the autopilot; raises DemoError unless ACCEPTED."""
    p = list(params) + [math.nan] * (7 - len(params))
    conn.mav.command_long_send(system_id, 1, cmd, 0, *p)
    ack = _wait(conn, "COMMAND_ACK", lambda m: m.command == cmd, 5.0, f"COMMAND_ACK {cmd}")
    if ack.result != mavlink.MAV_RESULT_ACCEPTED:
        raise DemoError(f"command {cmd} refused (result {ack.result})")


def fly(conn, system_id: int, hold_s: float, speed: float) -> dict:
    """Arm, take off, hold, land; returns the flight's figures (SI units, simulated time)."""
    _wait(conn, "HEARTBEAT", lambda m: m.get_srcComponent() == 1, 60.0, "the vehicle")
    _command(conn, system_id, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    start = _wait(conn, "GLOBAL_POSITION_INT", lambda m: True, 5.0, "position")
    _command(conn, system_id, mavlink.MAV_CMD_NAV_TAKEOFF)
    top = _wait(conn, "GLOBAL_POSITION_INT",
                lambda m: m.relative_alt > (TAKEOFF_ALT_M - 0.2) * 1000, 30.0 / speed + 10,
                "the takeoff altitude")
    held = []
    deadline = time.monotonic() + hold_s / speed
    while time.monotonic() < deadline:
        msg = conn.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=0.5)
        if msg is not None:
            held.append(msg.relative_alt / 1000.0)
    _command(conn, system_id, mavlink.MAV_CMD_NAV_LAND)
    _wait(conn, "EXTENDED_SYS_STATE",
          lambda m: m.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND,
          40.0 / speed + 10, "touchdown")
    _wait(conn, "HEARTBEAT", lambda m: m.get_srcComponent() == 1
          and not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
          20.0 / speed + 10, "disarm after landing")
    end = _wait(conn, "GLOBAL_POSITION_INT", lambda m: True, 5.0, "position")
    return {
        "climb_time_s": (top.time_boot_ms - start.time_boot_ms) / 1000.0,
        "hold_altitude_mean_m": sum(held) / max(len(held), 1),
        "hold_altitude_spread_m": (max(held) - min(held)) if held else math.nan,
        "flight_time_s": (end.time_boot_ms - start.time_boot_ms) / 1000.0,
        "final_altitude_m": end.relative_alt / 1000.0,
    }


def main(argv: list[str] | None = None) -> int:
    """Run the demo; 0 on success."""
    p = argparse.ArgumentParser(prog="mpcgps demo", description=__doc__)
    p.add_argument("--speed", type=float, default=4.0, help="real-time factor of the vehicle")
    p.add_argument("--hold", type=float, default=4.0, help="seconds (simulated) of hold")
    p.add_argument("--out", type=Path, default=Path("runs/demo"), help="where logs go")
    args = p.parse_args(argv)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    gcs_remote = _free_port()
    cmd = [sys.executable, "-m", "flightstack", "--world", "cylinder", "--speed",
           str(args.speed), "--gcs-port", str(_free_port()), "--gcs-remote-port",
           str(gcs_remote), "--api-port", str(_free_port()), "--api-remote-port",
           str(_free_port()), "--log-dir", str(out / "tlogs")]
    print(f"starting the SITL vehicle: {' '.join(cmd[2:])}")
    with open(out / "vehicle.log", "wb") as log_file:
        vehicle = subprocess.Popen(cmd, stdout=log_file, stderr=subprocess.STDOUT)
    try:
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_remote}", source_system=255)
        figures = fly(conn, 1, args.hold, args.speed)
    except DemoError as exc:
        print(f"mpcgps demo: {exc} (vehicle log: {out / 'vehicle.log'})", file=sys.stderr)
        return 1
    finally:
        vehicle.send_signal(signal.SIGTERM)
        vehicle.wait(10)
    print("\nflight on the cylinder world (built-in controller: takeoff, hold, land)")
    print(f"{'figure':<26}{'value':>10}")
    for name, value in figures.items():
        print(f"{name:<26}{value:>10.2f}")
    (out / "demo.json").write_text(json.dumps(figures, indent=2))
    print(f"\nfigures: {out / 'demo.json'}")
    for tlog in sorted((out / "tlogs").glob("*.tlog")):
        print(f"tlog:    {tlog}")
    return 0
