"""An MPC flight over the API link while MAVProxy watches the GCS link (issue B acceptance)."""

import os
import subprocess
import sys
import threading
import time

import numpy as np
from pymavlink import mavutil

from flightstack.core.params import iris_plus
from flightstack.core.registry import WORLDS
from flightstack.core.worlds import make_world
from groundstation.client import VehicleClient
from groundstation.conditions import condition
from groundstation.cost import TaskCost, TaskTargets
from groundstation.episode import StartState, fly_episode
from groundstation.model import Model
from groundstation.mpc import MpcController
from tests.vehicle_process import (
    MAVPROXY,
    LineReader,
    running_vehicle,
    stop_process,
)


def watch(conn, seen: dict, stop: threading.Event) -> None:
    """Collect what MAVProxy forwards to ``conn``: armed HEARTBEATs and positions, until
    stopped."""
    while not stop.is_set():
        msg = conn.recv_match(type=["HEARTBEAT", "GLOBAL_POSITION_INT"], blocking=True,
                              timeout=0.2)
        if msg is None or msg.get_srcSystem() != 1 or msg.get_srcComponent() != 1:
            continue
        if msg.get_type() == "HEARTBEAT":
            seen["armed"] = seen.get("armed", False) or bool(msg.base_mode & 128)
        else:
            seen.setdefault("lat", []).append(msg.lat)


def test_mavproxy_on_the_gcs_link_sees_the_mpc_flight(tmp_path):
    world = make_world("cylinder")
    params = iris_plus()
    start = condition(WORLDS["cylinder"], 12)
    watcher_conn = mavutil.mavlink_connection("udpin:127.0.0.1:0")  # bound first: MAVProxy
    watch_port = watcher_conn.port.getsockname()[1]                  # is told a port held
    seen: dict = {}
    stop = threading.Event()
    with running_vehicle(tmp_path, "--lockstep", "--no-tlog") as vehicle:
        proc = subprocess.Popen(
            [sys.executable, str(MAVPROXY), f"--master=udpin:127.0.0.1:{vehicle.gcs_port}",
             f"--out=udp:127.0.0.1:{watch_port}", "--non-interactive",
             f"--state-basedir={tmp_path}"], cwd=tmp_path,
            env=dict(os.environ, PYTHONUNBUFFERED="1", HOME=str(tmp_path)),
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        reader = LineReader(proc.stdout).start()
        watcher = threading.Thread(target=watch, args=(watcher_conn, seen, stop), daemon=True)
        watcher.start()
        try:
            controller = MpcController(Model(params), TaskCost.for_world(world, params),
                                       TaskTargets.from_world(world), "task", 100)
            with VehicleClient.connect(vehicle.api_port, 1, timeout_s=60) as link:
                reader.wait_for(r"online system 1\b", time.monotonic() + 40.0)
                rollout = fly_episode(link, controller,
                                      StartState(tuple(start.p_ned_m), start.yaw_rad,
                                                 tuple(start.v_ned_m_s)),
                                      100, np.random.default_rng(0), 1.0, params=params)
            reader.wait_for(r"\bARMED\b", time.monotonic() + 10.0)
            time.sleep(1.0)
        finally:
            stop.set()
            watcher.join(5.0)
            watcher_conn.close()
            stop_process(proc, 10.0)
            reader.join(5.0)
    assert rollout.complete and not rollout.crashed
    assert seen.get("armed"), "MAVProxy forwarded no armed HEARTBEAT"
    moved_m = (max(seen["lat"]) - min(seen["lat"])) * 1e-7 * 111_320.0
    assert moved_m > 4.0, f"the watched position moved only {moved_m:.2f} m north"
