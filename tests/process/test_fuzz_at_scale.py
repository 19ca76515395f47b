"""Fuzzing at scale (issue I; ``pytest -m slow``): hostile datagrams at the vehicle's two links,
at deploy's port and at the ground-station client's port, FUZZ_DATAGRAMS each (default
1,000,000).

The datagrams are random bytes, valid frames of every message the parts read with bytes
mutated, truncated or concatenated, and well-formed hostile messages (random commands,
parameter writes, mission counts, motor commands, mode changes). While they arrive a monitor on
the GCS link measures the gaps between the vehicle's HEARTBEATs; afterwards every process must
still run and do its job: the vehicle answers a command and reports finite state, deploy
exits cleanly with its summary, the client flies another episode. The figures are printed.
"""

from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from flightstack.core import messages, wire  # noqa: E402
from groundstation.client import VehicleClient  # noqa: E402
from groundstation.episode import BuiltinHoldController, StartState, fly_episode  # noqa: E402
from tests.vehicle_process import (  # noqa: E402
    command,
    recv_until,
    running_vehicle,
    wait_heartbeat,
)

DATAGRAMS = int(os.environ.get("FUZZ_DATAGRAMS", "1000000"))
POLICY = Path(__file__).resolve().parents[1] / "data" / "policy_cylinder.onnx"


def hostile_pool(rng: np.random.Generator, size: int = 20_000) -> list[bytes]:
    """Datagrams to cycle through: random, mutated, truncated, concatenated, hostile."""
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    x = np.r_[np.zeros(6), 1.0, np.zeros(6)]
    valid = [
        messages.build("ODOMETRY", messages.record(t_s=1.0, mocap_state=x)).frame(0, 1, 1),
        messages.build("OBSTACLE_DISTANCE", messages.record(
            t_s=1.0, ranges_m=np.full(30, 2.0))).frame(0, 1, 1),
        messages.build("ATTITUDE_QUATERNION", messages.record(t_s=1.0)).frame(0, 1, 1),
        mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 0, 3).pack(mav),
    ]
    for _ in range(300):  # well-formed hostile messages
        cmd = int(rng.choice([400, 176, 22, 21, 20, 192, 34, 178, 179, 209, 185, 420, 31010,
                              511, 512, 300, int(rng.integers(0, 65535))]))
        p = [float(v) for v in rng.choice([0.0, 1.0, -1.0, math.nan, math.inf, 1e9, 21196.0],
                                          7)]
        valid.append(mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *p).pack(mav))
        valid.append(mavlink.MAVLink_param_set_message(
            1, 1, b"COM_OF_LOSS_T", float(rng.normal(0, 1e6)), 9).pack(mav))
        valid.append(mavlink.MAVLink_mission_count_message(
            1, 1, int(rng.integers(0, 65535)), int(rng.integers(0, 3))).pack(mav))
        valid.append(mavlink.MAVLink_set_actuator_control_target_message(
            int(rng.integers(0, 2**40)), 0, 1, 1,
            [float(v) for v in rng.normal(0, 10, 8)]).pack(mav))
        valid.append(mavlink.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, int(rng.integers(0, 30)), int(rng.integers(0, 4096)),
            *[float(v) for v in rng.normal(0, 1e4, 11)]).pack(mav))
    pool = []
    for k in range(size):
        data = bytearray(valid[int(rng.integers(len(valid)))])
        kind = k % 5
        if kind == 0:
            data = bytearray(rng.bytes(int(rng.integers(1, 300))))
        elif kind == 1:
            for _ in range(int(rng.integers(1, 4))):
                data[int(rng.integers(len(data)))] = int(rng.integers(256))
        elif kind == 2:
            data = data[:int(rng.integers(1, len(data)))]
        elif kind == 3:
            data = data + valid[int(rng.integers(len(valid)))]
        pool.append(bytes(data))
    return pool


def blast(port: int, pool: list[bytes], count: int) -> float:
    """Send count datagrams of the pool to a loopback port; the rate achieved (per s)."""
    t0 = time.monotonic()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
        for k in range(count):
            try:
                sock.sendto(pool[k % len(pool)], ("127.0.0.1", port))
            except OSError:
                pass
            if k % 200 == 199:
                time.sleep(0.002)  # as fast as the receivers drain, not a kernel-buffer flood
    return count / (time.monotonic() - t0)


class HeartbeatMonitor(threading.Thread):
    """The largest gap between the vehicle's HEARTBEATs arriving at the GCS link's peer port,
    while running: a raw socket and the frame scanner, so that the replies to the hostile
    traffic (acks, texts) cannot slow the monitor down."""

    def __init__(self, port: int) -> None:
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.2)
        self.max_gap_s, self.running, self.count = 0.0, True, 0

    def run(self) -> None:
        last = time.monotonic()
        while self.running:
            try:
                data = self.sock.recv(65535)
            except TimeoutError:
                continue
            i = 0
            while i < len(data):
                kind, start, end, msg_id = wire.scan(data, i)
                if kind == wire.FRAME and msg_id == 0 and data[start + 6] == 1:
                    now = time.monotonic()
                    self.max_gap_s = max(self.max_gap_s, now - last)
                    last = now
                    self.count += 1
                i = end
        self.sock.close()


@pytest.mark.slow
def test_a_million_hostile_datagrams_at_each_port(tmp_path):
    pool = hostile_pool(np.random.default_rng(17))
    figures = {}
    with running_vehicle(tmp_path / "a", "--api-link", "onboard", "--no-tlog") as vehicle:
        deploy = subprocess.Popen(
            [sys.executable, "-m", "deploy", "--policy", str(POLICY), "--api-port",
             str(vehicle.api_port), "--timing-json", str(tmp_path / "deploy.json")],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            time.sleep(3.0)  # deploy connects (it binds the vehicle's API peer port)
            monitor = HeartbeatMonitor(vehicle.gcs_port)
            monitor.start()
            for name, port in (("vehicle GCS link", vehicle.gcs_local_port),
                               ("vehicle API link", vehicle.api_local_port),
                               ("deploy", vehicle.api_port)):
                figures[name] = round(blast(port, pool, DATAGRAMS))
            monitor.running = False
            monitor.join(2.0)
            assert vehicle.alive() and deploy.poll() is None
            figures["max heartbeat gap s"] = round(monitor.max_gap_s, 2)
            assert monitor.count > 0 and monitor.max_gap_s <= 1.5, figures
            gcs = vehicle.gcs()
            wait_heartbeat(gcs)
            ack = command(gcs, vehicle.system_id, mavlink.MAV_CMD_REQUEST_MESSAGE,
                          mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            assert ack is not None, "the vehicle no longer answers commands"
            position = recv_until(gcs, lambda m: True, 5.0, types="LOCAL_POSITION_NED")
            assert position is not None and all(math.isfinite(v) for v in
                                                (position.x, position.y, position.z))
            deploy.terminate()
            assert deploy.wait(10) == 0
            summary = json.loads((tmp_path / "deploy.json").read_text())
            figures["deploy dropped"] = sum(summary["link"]["dropped"].values())
            gcs.close()
        finally:
            if deploy.poll() is None:
                deploy.kill()

    with running_vehicle(tmp_path / "b", "--lockstep", "--no-tlog") as vehicle, \
            VehicleClient.connect(vehicle.api_port, vehicle.system_id) as client:
        start = StartState((0.0, 0.0, -1.5), 0.0, (0.0, 0.0, 0.0))
        done = []
        flyer = threading.Thread(target=lambda: done.append(fly_episode(
            client, BuiltinHoldController(), start, 100_000, np.random.default_rng(0), 0.0)),
            daemon=True)
        flyer.start()
        figures["ground station"] = round(blast(vehicle.api_port, pool, DATAGRAMS))
        assert flyer.is_alive() or done, "the ground station's episode died"
        figures["ground station foreign datagrams"] = client.stats.foreign_datagrams
    print("fuzz figures:", figures)
