"""``mpcgps deploy`` against the real vehicle process on free loopback ports (docs/design.md §1-5).

The vehicle runs with ``--api-link onboard``; the deploy process flies the cylinder run's
policy (tests/data/policy_cylinder.onnx) from those messages only. Every process is stopped by
its pid.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper

from deploy.onboardlink import ONBOARD_MESSAGES, OnboardLink
from flightstack.core import codec
from flightstack.core.codec import mavlink
from flightstack.core.commandprotocol import until_acked
from flightstack.core.layout import OBSERVATION_WITH_RANGE
from flightstack.core.policyfile import (
    INPUT_NAME,
    KEY_OBSERVATION,
    OUTPUT_NAME,
    check_policy_model,
    policy_metadata,
)
from tests.vehicle_process import (
    LineReader,
    VehicleProcess,
    command,
    running_vehicle,
    start_vehicle,
    stop_process,
    stop_vehicle,
    wait_heartbeat,
)

pytestmark = pytest.mark.timeout(60)

POLICY = Path(__file__).resolve().parent.parent / "data" / "policy_cylinder.onnx"
"""The cylinder run's exported policy (a 40-40 MLP, 16 kB)."""
RESET = 31010
"""MAV_CMD_USER_1: the simulation's reset (docs/design.md §2)."""
IN_THE_AIR = (0.0, 0.5, -1.5, 0.0, 1.5, 0.0, 0.0)
"""Reset params: north 0, east 0.5, 1.5 m up, nose north, 1.5 m/s north (a training start)."""
CYLINDER_CLEARANCE_EAST_M = 0.5 + 0.235
"""Cylinder radius plus the body's half width: flying straight at a smaller east hits it."""
OFFBOARD = (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6)
AUTO_LOITER = (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3)
TRAINING = {"task": "cylinder", "model_error": "none", "variant": "test", "iterations": 1,
            "seed": 0, "commit": "0" * 40}


def deploy_cmd(vehicle: VehicleProcess, *args: str, policy: Path = POLICY) -> list[str]:
    """``python -m deploy`` with a policy (the trained one by default), bound to the vehicle's
    API port."""
    return [sys.executable, "-m", "deploy", "--policy", str(policy), "--api-port",
            str(vehicle.api_port), *args]


def start_deploy(cmd: list[str]) -> tuple[subprocess.Popen, LineReader]:
    """Start a deploy process; its merged stdout and stderr read line by line."""
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    return proc, LineReader(proc.stdout).start()


def finish(proc: subprocess.Popen, reader: LineReader, timeout_s: float = 10.0) -> int:
    """SIGTERM the deploy process (if still running); its exit code, output collected."""
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGTERM)
    try:
        code = proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        code = stop_process(proc)
    reader.join(5.0)
    return code


RESTARTED_VEHICLE = ("--api-link", "onboard", "--lockstep", "--no-tlog")
"""The vehicle the restart tests stop and start again on the same ports."""
RESTART_FLIGHT_S = 600
"""The takeover flight the restart ends: far longer than the lockstep steps a machine flies
before the test stops the vehicle (a fast one flies 60 s in 0.15 s of wall time)."""


def finish_with_vehicles(proc: subprocess.Popen | None, reader: LineReader | None,
                         *vehicles: VehicleProcess | None) -> int | None:
    """Finish the deploy process (None if it never started), then stop every vehicle that
    started; deploy's exit code."""
    code = None if proc is None else finish(proc, reader)
    for vehicle in vehicles:
        if vehicle is not None:
            stop_vehicle(vehicle)
    return code


def restart_on_same_ports(old: VehicleProcess, tmp_path: Path, *args: str) -> VehicleProcess:
    """A new vehicle process with the ports of ``old`` (which must have stopped)."""
    cmd = [sys.executable, "-m", "flightstack", "--gcs-port", str(old.gcs_local_port),
           "--gcs-remote-port", str(old.gcs_port), "--api-port", str(old.api_local_port),
           "--api-remote-port", str(old.api_port), "--payload-port", str(old.payload_local_port),
           "--payload-remote-port", "0", "--log-dir", str(old.log_dir), *args]
    with open(tmp_path / "vehicle2.log", "ab") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT)
    return VehicleProcess(proc, old.gcs_reserved, old.api_reserved, old.gcs_local_port,
                          old.api_local_port, old.payload_local_port, old.log_dir,
                          old.system_id)


def wait_until_up(vehicle: VehicleProcess) -> None:
    """Wait for the vehicle's first HEARTBEAT on the GCS link, then close that connection (in
    lockstep at full speed the GCS link carries ~2000 messages a second, unread)."""
    gcs = vehicle.gcs()
    try:
        wait_heartbeat(gcs)
    finally:
        gcs.close()


def reset_in_the_air(gcs, vehicle: VehicleProcess, reset=IN_THE_AIR) -> None:
    """The vehicle placed at ``reset`` (default 1.5 m up at cruise speed), held until armed."""
    ack = command(gcs, vehicle.system_id, RESET, *reset, timeout_s=10.0)
    assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED


def operator_command(gcs, vehicle: VehicleProcess, cmd: int, *params: float) -> None:
    """A command an operator sends, retried as an operator would while the vehicle denies it
    for want of a command stream (the reset just before clears the vehicle's record of it,
    and the deploy process's next answer may not have been handled yet)."""
    for _ in range(5):
        time.sleep(0.2)
        ack = command(gcs, vehicle.system_id, cmd, *params, timeout_s=10.0)
        assert ack is not None, f"no COMMAND_ACK of {cmd}"
        if ack.result == mavlink.MAV_RESULT_ACCEPTED:
            return
    raise AssertionError(f"command {cmd} denied: {ack}")


def takeover_flight(tmp_path: Path, max_duration_s: float, policy: Path = POLICY,
                    vehicle_args: tuple[str, ...] = (), watch: tuple[str, ...] = (),
                    reset=IN_THE_AIR):
    """A lockstep vehicle placed in the air (``reset``'s params), then ``deploy --takeover
    --lockstep`` until the max-duration or a crash: the deploy run, its JSON summary, and the
    GCS-link messages of the ``watch`` types received during and just after it."""
    out = tmp_path / "deploy.json"
    with running_vehicle(tmp_path, "--api-link", "onboard", "--lockstep", "--no-tlog",
                         *vehicle_args) as vehicle:
        gcs = vehicle.gcs()
        wait_heartbeat(gcs)
        reset_in_the_air(gcs, vehicle, reset)
        run = subprocess.run(deploy_cmd(vehicle, "--takeover", "--lockstep", "--max-duration",
                                        f"{max_duration_s:g}", "--timing-json", str(out),
                                        policy=policy),
                             capture_output=True, text=True, timeout=45)
        watched = collect(gcs, watch, max_s=4.0) if watch else []
    summary = json.loads(out.read_text()) if out.exists() else None
    return run, summary, watched


def collect(conn, types: tuple[str, ...], max_s: float, quiet_s: float = 0.5) -> list:
    """The messages of ``types`` a pymavlink connection receives until quiet_s without any or
    max_s in all (what was queued comes first)."""
    out = []
    deadline = time.monotonic() + max_s
    while time.monotonic() < deadline:
        msg = conn.recv_match(blocking=True, timeout=quiet_s)
        if msg is None:
            break
        if msg.get_type() in types:
            out.append(msg)
    return out


def check_timing(timing: dict, commands: int) -> None:
    """The JSON timing block: one sample per command, ordered statistics in µs, the inference
    inside the message-to-command time. How fast they are is the benchmarks' business
    (``mpcgps bench deploy``), not a test's."""
    assert timing["clock"] == "time.perf_counter_ns"
    for name in ("inference_us", "message_in_to_command_out_us"):
        t = timing[name]
        assert t["count"] == commands, (name, t)
        assert 0 < t["median_us"] <= t["p99_us"] <= t["max_us"], (name, t)
    assert (timing["inference_us"]["median_us"]
            < timing["message_in_to_command_out_us"]["median_us"])


def test_the_policy_flies_around_the_cylinder_in_lockstep(tmp_path):
    run, summary, telemetry = takeover_flight(tmp_path, 7.5, vehicle_args=("--world", "cylinder"),
                                              watch=("LOCAL_POSITION_NED", "STATUSTEXT"))
    assert run.returncode == 0, run.stdout + run.stderr
    assert summary["end_reason"] == "max-duration" and summary["crash"] is None
    assert summary["takeover"]["by"] == "deploy" and summary["takeoff"] is None  # in the air
    assert summary["flight_duration_s"] == 7.5
    flight, = summary["flights"]
    assert flight["end"] == "max-duration" and flight["steps"] == 150  # 7.5 s / 0.05 s
    assert flight["left_ground"] is True
    steps = summary["steps"]
    # one command per step: every frame was answered once, by the policy or (the last one,
    # after the hand-over to LAND) with values the vehicle ignores
    assert steps["commands"] + steps["clock_answers"] == steps["frames"]
    assert steps["clock_answers"] == 1 and steps["watchdog_events"] == 0
    assert steps["commands"] >= 150 + 20  # 1 s of streaming before the takeover
    check_timing(summary["timing"], steps["commands"])
    received = summary["link"]["received"]
    assert set(received) <= ONBOARD_MESSAGES, set(received) - ONBOARD_MESSAGES
    assert received["OBSTACLE_DISTANCE"] == steps["frames"]
    assert summary["link"]["dropped"] == {}
    assert re.search(r"deploy: max-duration; flew 7\.50 s, \d+\.\d m, altitude "
                     r"\d\.\d\d-\d\.\d\d m, from t=", run.stdout), run.stdout
    assert "message in -> command out" in run.stdout and "Traceback" not in run.stderr
    assert summary["policy_backend"] == "numba"  # the exported MLP: the compiled kernel
    # the flight, as the GCS link saw it: around the cylinder (north 5, east 0), at altitude
    texts = [m.text for m in telemetry if m.get_type() == "STATUSTEXT"]
    assert not any(t.startswith("CRASH") for t in texts), texts
    flown = track(telemetry, flight)
    passing = flown[np.abs(flown[:, 0] - 5.0) < 0.3]
    assert len(passing) and np.all(np.abs(passing[:, 1]) > CYLINDER_CLEARANCE_EAST_M), passing
    assert flown[:, 0].max() > 9.0
    assert np.all((flown[:, 2] > -2.5) & (flown[:, 2] < -0.8))
    check_flown(flight, flown)


def track(telemetry: list, flight: dict) -> np.ndarray:
    """The GCS link's LOCAL_POSITION_NED (n, 3) from a flight's takeover to its end."""
    return np.array([(m.x, m.y, m.z) for m in telemetry if m.get_type() == "LOCAL_POSITION_NED"
                     and flight["takeover_time_usec"] <= m.time_boot_ms * 1000
                     <= flight["end_time_usec"]])


def check_flown(flight: dict, flown: np.ndarray) -> None:
    """A flight record's distance and altitude range, from onboard sensors only, against the
    GCS link's LOCAL_POSITION_NED over the same time (n, 3): the path length within 5 %
    (the sensor's noise and a 10 Hz track), the altitude range within 0.1 m."""
    path_m = float(np.sum(np.hypot(*np.diff(flown[:, :2], axis=0).T)))
    assert path_m > 1.0 and abs(flight["distance_m"] - path_m) < 0.05 * path_m, (
        flight, path_m)
    altitudes = -flown[:, 2]
    assert abs(flight["altitude_min_m"] - altitudes.min()) < 0.1, (flight, altitudes.min())
    assert abs(flight["altitude_max_m"] - altitudes.max()) < 0.1, (flight, altitudes.max())


def test_a_frozen_vehicle_trips_the_watchdog_and_is_found_again(tmp_path):
    out = tmp_path / "deploy.json"
    with running_vehicle(tmp_path, "--api-link", "onboard", "--no-tlog") as vehicle:
        gcs = vehicle.gcs()
        wait_heartbeat(gcs)
        reset_in_the_air(gcs, vehicle)
        proc, reader = start_deploy(deploy_cmd(vehicle, "--takeover", "--realtime",
                                               "--onnxruntime", "--timing-json", str(out)))
        try:
            reader.wait_for(r"flying the policy", time.monotonic() + 20)
            time.sleep(1.0)
            os.kill(vehicle.pid, signal.SIGSTOP)  # a real freeze of the real process
            reader.wait_for(r"watchdog: no-frame .* no sensor frame for", time.monotonic() + 3)
            reader.wait_for(r"link lost: no message from vehicle 1", time.monotonic() + 6)
            os.kill(vehicle.pid, signal.SIGCONT)
            reader.wait_for(r"link back: vehicle 1 heard again", time.monotonic() + 5)
            reader.wait_for(r"left armed OFFBOARD", time.monotonic() + 5)  # the LAND it got
            proc.wait(10)  # the flight is over, and with it the run
        finally:
            os.kill(vehicle.pid, signal.SIGCONT)
            code = finish(proc, reader)
        texts = [m.text for m in collect(gcs, ("STATUSTEXT",), max_s=2.0)]
    assert code == 1, "\n".join(reader.seen[-30:])
    summary = json.loads(out.read_text())
    assert summary["end_reason"] == "left-offboard" and summary["crash"] is None
    assert summary["policy_backend"] == "onnxruntime"  # as asked
    assert [e["kind"] for e in summary["link"]["events"]] == ["lost", "back"]
    event, = [e for e in summary["watchdog_events"] if e["kind"] == "no-frame"]
    assert event["action"] == "land-not-accepted"  # the vehicle was frozen: no ack
    flight, = summary["flights"]
    assert flight["end"] == "left-offboard" and flight["steps"] >= 15  # 1 s before the freeze
    assert "Mode AUTO.LAND" in texts and not any(t.startswith("CRASH") for t in texts), texts
    check_timing(summary["timing"], summary["steps"]["commands"])


def command_watching(conn, system_id: int, cmd: int, *params: float, timeout_s: float = 10.0):
    """COMMAND_LONG over a pymavlink connection, resent until its COMMAND_ACK (the command
    protocol, flightstack/core/commandprotocol.py): the final MAV_RESULT (None on timeout) and every
    message received meanwhile, in order, what was queued first."""
    seen, acks = [], []

    def wait(until: float) -> None:
        while not acks and (left := until - time.monotonic()) > 0:
            msg = conn.recv_match(blocking=True, timeout=left)
            if msg is None:
                return
            seen.append(msg)
            if msg.get_type() == "COMMAND_ACK" and msg.command == cmd:
                acks.append(msg.result)

    result = until_acked(lambda attempt: conn.mav.send(codec.command_long(system_id, cmd, params,
                                                                           attempt)),
                         lambda: acks[-1] if acks else None, wait, timeout_s)
    return result, seen


def stamp_before_text(messages: list, text: str) -> int:
    """Simulated µs of the newest stamped message received before the first STATUSTEXT
    ``text``: when the vehicle said it, to within a control step."""
    stamps = []
    for m in messages:
        if m.get_type() == "STATUSTEXT" and m.text == text:
            return max(stamps) * 1000
        if hasattr(m, "time_boot_ms"):
            stamps.append(m.time_boot_ms)
    raise AssertionError(f"no STATUSTEXT {text!r}")


def test_an_operator_leaving_offboard_ends_the_run_at_that_moment(tmp_path):
    # --takeover flies one flight: the operator's mode change (a DO_SET_MODE on the GCS link)
    # ends it, and the run stops there, not at the 60 s cap, with the flight's own ending.
    out = tmp_path / "deploy.json"
    with running_vehicle(tmp_path, "--world", "empty", "--api-link", "onboard", "--lockstep",
                         "--no-tlog") as vehicle:
        gcs = vehicle.gcs()
        wait_heartbeat(gcs)
        reset_in_the_air(gcs, vehicle)
        proc, reader = start_deploy(deploy_cmd(vehicle, "--takeover", "--lockstep",
                                               "--max-duration", "60", "--timing-json",
                                               str(out)))
        try:
            reader.wait_for(r"flying the policy", time.monotonic() + 30)
            result, seen = command_watching(gcs, vehicle.system_id,
                                            mavlink.MAV_CMD_DO_SET_MODE, *AUTO_LOITER)
            assert result == mavlink.MAV_RESULT_ACCEPTED, result
            proc.wait(20)
        finally:
            code = finish(proc, reader)
        seen += collect(gcs, ("STATUSTEXT", "HEARTBEAT", "LOCAL_POSITION_NED"), max_s=2.0)
    output = "\n".join(reader.seen)
    assert code == 1, output[-3000:]
    summary = json.loads(out.read_text())
    assert summary["end_reason"] == "left-offboard" and summary["crash"] is None
    flight, = summary["flights"]
    assert flight["by"] == "deploy" and flight["end"] == "left-offboard"
    switched_usec = stamp_before_text(seen, "Mode AUTO.LOITER")
    # seen in the vehicle's next HEARTBEAT (1 Hz): within a second and a step of the switch
    assert 0 <= flight["end_time_usec"] - switched_usec <= 1_050_000, (flight, switched_usec)
    assert flight["duration_s"] == summary["flight_duration_s"] < 60.0
    assert flight["left_ground"] and flight["altitude_min_m"] > 1.0
    # the operator has the vehicle: no LAND from deploy, it holds armed in AUTO.LOITER
    assert "handing the vehicle over" not in output
    texts = [m.text for m in seen if m.get_type() == "STATUSTEXT"]
    assert "Mode AUTO.LAND" not in texts and not any(t.startswith("CRASH") for t in texts)
    assert re.search(r"deploy: left-offboard; flew \d\.\d\d s, ", output), output[-3000:]


def test_a_restarted_vehicle_is_found_and_an_operator_can_engage(tmp_path):
    out = tmp_path / "deploy.json"
    first = start_vehicle(tmp_path, *RESTARTED_VEHICLE)
    second = proc = reader = None
    try:
        wait_until_up(first)
        proc, reader = start_deploy(deploy_cmd(first, "--lockstep", "--max-duration", "2",
                                               "--timing-json", str(out)))
        reader.wait_for(r"connected to vehicle 1", time.monotonic() + 20)
        time.sleep(0.3)
        assert stop_vehicle(first) == 0
        reader.wait_for(r"link lost", time.monotonic() + 6)
        second = restart_on_same_ports(first, tmp_path, *RESTARTED_VEHICLE)
        reader.wait_for(r"link back", time.monotonic() + 15)
        reader.wait_for(r"link new-boot: stamps went back", time.monotonic() + 2)
        reader.wait_for(r"vehicle restarted .* waiting for an operator", time.monotonic() + 2)
        # the operator: reset in the air, OFFBOARD (the deploy process streams), arm
        gcs = second.gcs()
        wait_heartbeat(gcs)
        reset_in_the_air(gcs, second)
        for cmd, params in ((mavlink.MAV_CMD_DO_SET_MODE, OFFBOARD),
                            (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,))):
            operator_command(gcs, second, cmd, *params)
        proc.wait(20)
    finally:
        code = finish_with_vehicles(proc, reader, first, second)
    assert code == 0, "\n".join(reader.seen[-30:])
    summary = json.loads(out.read_text())
    assert [e["kind"] for e in summary["link"]["events"]] == ["lost", "back", "new-boot"]
    assert summary["end_reason"] == "max-duration" and summary["crash"] is None
    flight, = summary["flights"]
    assert flight["by"] == "operator" and flight["end"] == "max-duration"
    assert flight["duration_s"] == 2.0 and flight["steps"] == 40
    steps = summary["steps"]
    assert steps["commands"] + steps["clock_answers"] == steps["frames"]
    check_timing(summary["timing"], steps["commands"])


def test_a_vehicle_restart_ends_a_takeover_run_with_its_flight(tmp_path):
    out = tmp_path / "deploy.json"
    first = start_vehicle(tmp_path, *RESTARTED_VEHICLE)
    second = proc = reader = None
    try:
        gcs = first.gcs()
        wait_heartbeat(gcs)
        reset_in_the_air(gcs, first)
        proc, reader = start_deploy(deploy_cmd(first, "--takeover", "--lockstep",
                                               "--max-duration", str(RESTART_FLIGHT_S),
                                               "--timing-json", str(out)))
        reader.wait_for(r"flying the policy", time.monotonic() + 30)
        time.sleep(0.1)  # some steps of the flight: in lockstep 1 to 60 simulated seconds
        assert stop_vehicle(first) == 0
        gcs.close()
        second = restart_on_same_ports(first, tmp_path, *RESTARTED_VEHICLE)
        reader.wait_for(r"vehicle restarted", time.monotonic() + 20)
        proc.wait(10)
    finally:
        code = finish_with_vehicles(proc, reader, first, second)
    assert code == 1, "\n".join(reader.seen[-30:])
    summary = json.loads(out.read_text())
    assert summary["end_reason"] == "vehicle-restarted" and summary["crash"] is None
    flight, = summary["flights"]
    assert flight["end"] == "vehicle-restarted" and flight["left_ground"]
    # ended at the old vehicle's last frame, not carried on into the new one's clock
    assert 0 < flight["duration_s"] < RESTART_FLIGHT_S
    assert flight["duration_s"] == pytest.approx(summary["flight_duration_s"], abs=1e-6)
    assert flight["steps"] == round(flight["duration_s"] / 0.05) + 1  # both ends answered
    assert "handing the vehicle over" not in "\n".join(reader.seen)


def packed(msg, system=1, component=1) -> bytes:
    """A message packed as MAVLink 2 by pymavlink."""
    return msg.pack(mavlink.MAVLink(None, srcSystem=system, srcComponent=component))


def bad_inputs() -> list[bytes]:
    """One datagram of each kind of bad input the onboard link must drop, and why."""
    attitude = mavlink.MAVLink_attitude_quaternion_message(
        1000, math.nan, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, [0.0] * 4)
    speed = mavlink.MAVLink_vision_speed_estimate_message(
        1000, 1.5, math.inf, 0.0, [math.nan] + [0.0] * 8, 0)
    fan = mavlink.MAVLink_obstacle_distance_message(
        1000, 0, [300] * 30 + [65535] * 42, 0, 20, 500, math.nan, -90.0, 12)
    wide_fan = mavlink.MAVLink_obstacle_distance_message(
        1000, 0, [300] * 72, 0, 20, 500, 2.5, -90.0, 12)
    good = packed(mavlink.MAVLink_attitude_quaternion_message(
        1000, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, [0.0] * 4))
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0x5A
    unknown = bytearray(good)
    unknown[7:10] = (60000).to_bytes(3, "little")
    injected = [
        b"not mavlink at all",                                       # malformed
        good[:15],                                                    # malformed
        bytes(bad_crc),                                               # bad_crc
        bytes(unknown),                                               # unknown_id
        packed(attitude), packed(speed), packed(fan),                 # nonfinite
        packed(wide_fan),                                             # bad_layout
        packed(mavlink.MAVLink_local_position_ned_message(            # not_onboard
            1000, 1.0, 2.0, -1.5, 0.0, 0.0, 0.0)),
        packed(mavlink.MAVLink_attitude_quaternion_message(           # foreign
            1000, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, [0.0] * 4), system=42),
        # the messages the link checks after the frame (settle): nonfinite, foreign
        packed(mavlink.MAVLink_highres_imu_message(
            1000, 0.0, 0.0, -9.8, math.nan, 0.0, 0.0, 0.2, 0.0, 0.4, 1013.0, 0.0,
            0.0, 20.0, 0, 0)),
        packed(mavlink.MAVLink_distance_sensor_message(
            1000, 10, 1000, 150, 0, 0, 25, 0), system=42),
    ]
    assert all(b"\xfd" not in d[1:] for d in injected[2:])  # one frame each
    return injected


def test_the_link_drops_and_counts_every_kind_of_bad_input():
    """Each bad input, as from the vehicle's own address, dropped under its reason."""
    link = OnboardLink(socket.socket(socket.AF_INET, socket.SOCK_DGRAM), 1)
    try:
        for _ in range(3):
            for datagram in bad_inputs():
                link._rx_addr = ("127.0.0.1", 1)
                link._walk(datagram)
        link.settle()
        assert link.stats.dropped == {
            "malformed": 6, "bad_crc": 3, "unknown_id": 3,
            "nonfinite:ATTITUDE_QUATERNION": 3, "nonfinite:VISION_SPEED_ESTIMATE": 3,
            "nonfinite:OBSTACLE_DISTANCE": 3, "bad_layout:OBSTACLE_DISTANCE": 3,
            "not_onboard:LOCAL_POSITION_NED": 3, "foreign:ATTITUDE_QUATERNION": 3,
            "nonfinite:HIGHRES_IMU": 3, "foreign:DISTANCE_SENSOR": 3,
        }
        assert link.stats.received["LOCAL_POSITION_NED"] == 3
    finally:
        link.close()


def test_the_link_parser_survives_hostile_input():
    """100,000 hostile datagrams straight into the onboard link's walker: random bytes and
    valid frames mutated, truncated and concatenated; none raises, each is counted."""
    rng = np.random.default_rng(9)
    valid = bad_inputs()[4:] + [packed(mavlink.MAVLink_attitude_quaternion_message(
        1000, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, [0.0] * 4))]
    link = OnboardLink(socket.socket(socket.AF_INET, socket.SOCK_DGRAM), 1)
    try:
        for k in range(100_000):
            data = bytearray(valid[int(rng.integers(len(valid)))])
            if k % 4 == 0:
                data = bytearray(rng.bytes(int(rng.integers(1, 600))))
            elif k % 4 == 1:
                for _ in range(int(rng.integers(1, 6))):
                    data[int(rng.integers(len(data)))] = int(rng.integers(256))
            elif k % 4 == 2:
                data = data[:int(rng.integers(1, len(data)))]
            else:
                data = data + rng.bytes(int(rng.integers(1, 40))) + data
            link._rx_addr = ("127.0.0.1", 1)
            link._walk(bytes(data))
            link.settle()
        assert sum(link.stats.dropped.values()) > 50_000, link.stats.dropped
    finally:
        link.close()


def test_an_intruders_datagrams_are_dropped_unread_while_deploy_flies(tmp_path):
    out = tmp_path / "deploy.json"
    with running_vehicle(tmp_path, "--api-link", "onboard", "--lockstep", "--no-tlog") as vehicle:
        wait_until_up(vehicle)
        proc, reader = start_deploy(deploy_cmd(vehicle, "--lockstep", "--timing-json",
                                               str(out)))
        flood = 0
        try:
            reader.wait_for(r"connected to vehicle 1", time.monotonic() + 20)
            rng = np.random.default_rng(3)
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
                deadline = time.monotonic() + 2.0
                while time.monotonic() < deadline:
                    for datagram in bad_inputs() + [rng.bytes(200)]:
                        sock.sendto(datagram, ("127.0.0.1", vehicle.api_port))
                        flood += 1
            time.sleep(0.5)
            assert proc.poll() is None, "\n".join(reader.seen[-30:])
        finally:
            code = finish(proc, reader)
    assert code == 0, "\n".join(reader.seen[-30:])
    summary = json.loads(out.read_text())
    assert summary["link"]["dropped"].get("foreign_address", 0) > 0.5 * flood, summary["link"]
    assert set(summary["link"]["dropped"]) == {"foreign_address"}, summary["link"]["dropped"]
    steps = summary["steps"]
    assert steps["watchdog_events"] == 0 and steps["commands"] == steps["frames"] > 100
    assert summary["end_reason"] == "signal"


def policy_model(path: Path, metadata: dict[str, str], rotor_speed_rad_s: float = 600.0,
                 width: int = 40, weights: np.ndarray | None = None) -> Path:
    """A tiny policy built with onnx.helper: u = o W + ``rotor_speed_rad_s`` on every rotor
    (W = 0 unless given, (width, 4)), through the contract's input and output."""
    bias = np.full((1, 4), rotor_speed_rad_s, dtype=np.float32)
    w = np.zeros((width, 4), np.float32) if weights is None else weights.astype(np.float32)
    nodes = [
        helper.make_node("MatMul", [INPUT_NAME, "w"], ["wx"]),
        helper.make_node("Add", ["wx", "b"], [OUTPUT_NAME]),
    ]
    graph = helper.make_graph(
        nodes, "policy",
        [helper.make_tensor_value_info(INPUT_NAME, TensorProto.FLOAT, ["N", width])],
        [helper.make_tensor_value_info(OUTPUT_NAME, TensorProto.FLOAT, ["N", 4])],
        [helper.make_tensor("w", TensorProto.FLOAT, (width, 4), w.ravel()),
         helper.make_tensor("b", TensorProto.FLOAT, (1, 4), bias.ravel())])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    helper.set_model_props(model, metadata)
    onnx.save(model, path)
    return path


def test_a_good_model_built_with_helper_passes_the_contract(tmp_path):
    assert check_policy_model(policy_model(tmp_path / "ok.onnx", policy_metadata(TRAINING)))


def test_a_policy_that_reads_the_downward_range_holds_its_height_over_mavlink(tmp_path):
    # u = 794 - 100 (range - 1.5) rad/s on every rotor: a spring on the height that only a
    # policy fed DISTANCE_SENSOR can be (794 rad/s flat climbs: hover is 793.5). Started at
    # rest: equal rotors have no attitude control, and rotor drag would pitch a moving one.
    weights = np.zeros((OBSERVATION_WITH_RANGE.size, 4))
    weights[OBSERVATION_WITH_RANGE.range_down] = -100.0
    policy = policy_model(tmp_path / "range.onnx",
                          policy_metadata(TRAINING, OBSERVATION_WITH_RANGE), 794.0 + 150.0,
                          OBSERVATION_WITH_RANGE.size, weights)
    run, summary, positions = takeover_flight(tmp_path, 12.0, policy,
                                              watch=("LOCAL_POSITION_NED",),
                                              reset=(0.0, 0.5, -1.5, 0.0, 0.0, 0.0, 0.0))
    assert run.returncode == 0, run.stderr[-2000:]
    assert summary["end_reason"] == "max-duration" and summary["crash"] is None
    assert summary["steps"]["watchdog_events"] == 0
    assert summary["link"]["received"]["DISTANCE_SENSOR"] >= summary["steps"]["commands"] > 200
    altitudes = [-m.z for m in positions]
    assert altitudes and all(0.8 < a < 2.2 for a in altitudes), altitudes[-5:]


@pytest.mark.parametrize("case, message", [
    ("missing", r"missing\.onnx: no such policy file"),
    ("unknown-sensor", r"unknown-sensor\.onnx: the policy's observation asks for "
                       r"'range_up_m', which the onboard link does not carry"),
    ("not-onnx", r"not-onnx\.onnx: not an ONNX file or corrupt"),
    ("wrong-metadata", r"wrong-metadata\.onnx: 'mpcgps\.observation' lists 40 names, "
                       r"expected 40; first difference at 30: 'v_e_m_s' != 'v_n_m_s'"),
])
def test_an_unusable_policy_file_is_one_clear_line_and_exit_2(tmp_path, case, message):
    path = tmp_path / f"{case}.onnx"
    if case == "not-onnx":
        path.write_text("this is a text file, not a protobuf\n" * 20)
    elif case == "unknown-sensor":
        metadata = policy_metadata(TRAINING, OBSERVATION_WITH_RANGE)
        metadata[KEY_OBSERVATION] = metadata[KEY_OBSERVATION].replace("range_down_m",
                                                                      "range_up_m")
        policy_model(path, metadata, width=41)
    elif case == "wrong-metadata":
        metadata = policy_metadata(TRAINING)
        names = metadata[KEY_OBSERVATION].split(",")
        names[30], names[31] = names[31], names[30]
        metadata[KEY_OBSERVATION] = ",".join(names)
        policy_model(path, metadata)
    port = "0"  # bound and never answered: every case fails before it waits for a vehicle
    for cmd in ([sys.executable, "-m", "deploy"],
                [sys.executable, "-m", "flightstack.cli", "deploy"]):  # the mpcgps entry
        run = subprocess.run([*cmd, "--policy", str(path), "--api-port", port,
                              "--connect-timeout", "1"],
                             capture_output=True, text=True, timeout=60)
        assert run.returncode == 2, run.stderr
        lines = run.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("mpcgps deploy: "), run.stderr
        assert re.search(message, lines[0]), lines[0]



@pytest.mark.parametrize("holds_policy", [True, False])
def test_a_directory_given_for_the_policy_is_named_as_one(tmp_path, holds_policy):
    run_folder = tmp_path / "run"
    run_folder.mkdir()
    if holds_policy:
        (run_folder / "policy.onnx").write_bytes(POLICY.read_bytes())
    hint = (f"; did you mean {run_folder / 'policy.onnx'}?" if holds_policy
            else " (it holds no policy.onnx)")
    for args in (["deploy", "--api-port", "0", "--connect-timeout", "1"],
                 ["evaluate", "--world", "forest"], ["robustness"]):
        run = subprocess.run([sys.executable, "-m", "flightstack.cli", *args, "--policy",
                              str(run_folder)], capture_output=True, text=True, timeout=60)
        assert run.returncode == 2, run.stderr
        assert run.stderr.strip().splitlines() == [
            f"mpcgps {args[0]}: {run_folder}: is a directory, not a policy file{hint}"]


def nan_near_obstacles(path: Path) -> Path:
    """The test policy, but its output NaN once any laser range is below NAN_BELOW_M: it flies
    normally until the vehicle nears the cylinder. Built with onnx.helper on the real graph."""
    model = onnx.load(POLICY)
    graph = model.graph
    last = next(n for n in graph.node if OUTPUT_NAME in n.output)
    last.output[:] = ["u_policy"]
    constants = {"starts": [0], "ends": [30], "axes": [1], "limit": [NAN_BELOW_M],
                 "zero": [0.0]}
    for name, value in constants.items():
        kind = TensorProto.INT64 if isinstance(value[0], int) else TensorProto.FLOAT
        graph.initializer.append(helper.make_tensor(name, kind, (1,), value))
    graph.node.extend([
        helper.make_node("Slice", [INPUT_NAME, "starts", "ends", "axes"], ["ranges"]),
        helper.make_node("ReduceMin", ["ranges"], ["nearest"], axes=[1], keepdims=1),
        helper.make_node("Sub", ["nearest", "limit"], ["margin"]),
        helper.make_node("Sqrt", ["margin"], ["root"]),  # NaN below the limit
        helper.make_node("Mul", ["root", "zero"], ["poison"]),
        helper.make_node("Add", ["u_policy", "poison"], [OUTPUT_NAME]),
    ])
    onnx.save(model, path)
    check_policy_model(path)
    return path


NAN_BELOW_M = 3.5
"""Range below which nan_near_obstacles' policy outputs NaN (the start sees 4.5 m)."""


def test_a_nonfinite_network_output_lands_the_vehicle_and_ends_the_run(tmp_path):
    # The watchdog's LAND ends the one flight of --takeover, and the run stops at that frame:
    # the flight is not kept running (and labelled) to the 7.5 s cap, and nothing the
    # vehicle does in its LAND (a crash included) is credited to it.
    policy = nan_near_obstacles(tmp_path / "nan_near.onnx")
    run, summary, watched = takeover_flight(tmp_path, 7.5, policy, watch=("STATUSTEXT",))
    assert run.returncode == 1, run.stdout + run.stderr
    texts = [m.text for m in watched]
    assert summary["policy_backend"] == "onnxruntime"  # extra nodes: not the compiled MLP
    trip, = summary["watchdog_events"]  # the first trip, and the last frame handled
    assert trip["kind"] == "nonfinite-output" and trip["action"] == "land", trip
    assert summary["end_reason"] == "watchdog-land" and summary["crash"] is None
    flight, = summary["flights"]
    assert flight["end"] == "watchdog-land" and trip["time_usec"] == flight["end_time_usec"]
    assert flight["steps"] >= 5 and flight["duration_s"] < 3.0  # flew, then neared it
    assert summary["flight_duration_s"] == flight["duration_s"]
    assert flight["left_ground"] and 1.0 < flight["altitude_min_m"]
    assert 0.0 < flight["distance_m"] < 1.6 * flight["duration_s"] + 0.1  # about 1.5 m/s
    steps = summary["steps"]
    # every frame answered: the trip's with values ignored in LAND
    assert steps["commands"] + steps["clock_answers"] == steps["frames"]
    assert steps["clock_answers"] == steps["watchdog_events"] == 1
    assert "Mode AUTO.LAND" in texts, texts
    assert not any("non-finite" in t or t.startswith("CRASH") for t in texts), texts
    assert "watchdog: nonfinite-output" in run.stderr
    assert re.search(r"deploy: watchdog-land; flew \d\.\d\d s, ", run.stdout), run.stdout


def test_a_crash_ends_the_run_with_its_report_and_exit_1(tmp_path):
    idle = policy_model(tmp_path / "idle.onnx", policy_metadata(TRAINING), 100.0)  # c = 0
    run, summary, _ = takeover_flight(tmp_path, 10.0, idle)
    assert run.returncode == 1, run.stdout + run.stderr
    assert summary["end_reason"] == "crash"
    crash = summary["crash"]
    assert crash["text"].startswith("CRASH:") and "t=" in crash["text"]
    takeover = summary["takeover"]["time_usec"]
    assert takeover < crash["time_usec"] < takeover + 2_000_000  # a 1.5 m fall, motors idle
    flight, = summary["flights"]
    assert flight["end"] == "crash" and flight["end_time_usec"] == crash["time_usec"]
    assert "handing the vehicle over" not in run.stderr  # a crashed vehicle is disarmed
