"""The vehicle process's ULog (.ulg beside its .tlogs), read with pyulog, PX4's reader, and
its command-line tools, after a takeoff, a mode change and stick input, in the cylinder
world (whose cylinder the laser fan sees)."""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink
from pyulog import ULog

from flightstack.core.modes import MAIN_POSCTL, MODE_FLAG_CUSTOM
from flightstack.log.topics import EVENT_TOPICS, TOPICS
from tests.vehicle_process import (
    command,
    recv_until,
    running_vehicle,
    start_vehicle,
    stop_vehicle,
    wait_heartbeat,
)

TOOLS = Path(sys.executable).parent
"""Where pyulog's console scripts are."""
STICKS = (60, -81, 500, 40)
"""The MANUAL_CONTROL x, y, z, r sent: within the deadzone (the vehicle holds where it is)."""
STICK_CHANNELS_US = (1530, 1460, 1520, 1355)
"""What PX4's receiver makes of them as virtual RC (mavlink_receiver.cpp): x, y, r as
1500 + v / 2, z as z / 0.9 + 800."""
STICK_PERIOD_S = 0.05
"""MANUAL_CONTROL every 50 ms of wall time."""


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """Arm and take off to 2.5 m (COMMAND_LONG), sticks streamed, POSCTL by COMMAND_INT,
    2 s of flight on the sticks; the .ulg, the GCS link's messages meanwhile and the sticks
    sent."""
    tmp_path = tmp_path_factory.mktemp("ulog")
    received = []
    with running_vehicle(tmp_path, "--speed", "4") as vehicle:
        gcs = vehicle.gcs()
        wait_heartbeat(gcs)
        assert command(gcs, vehicle.system_id, 400, 1).result == mavlink.MAV_RESULT_ACCEPTED
        ack = command(gcs, vehicle.system_id, 22, math.nan, 0, 0, math.nan, math.nan, math.nan,
                      math.nan)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        assert recv_until(gcs, lambda m: m.relative_alt > 2300, 15.0,
                          "GLOBAL_POSITION_INT") is not None, "did not climb"
        sent = 0

        def sticks():
            nonlocal sent
            gcs.mav.manual_control_send(vehicle.system_id, *STICKS, 0)
            sent += 1

        for _ in range(10):
            sticks()
            received.extend(m for m in [gcs.recv_match(blocking=True, timeout=STICK_PERIOD_S)]
                            if m is not None)
        gcs.mav.command_int_send(vehicle.system_id, 1, mavlink.MAV_FRAME_GLOBAL,
                                 mavlink.MAV_CMD_DO_SET_MODE, 0, 0, MODE_FLAG_CUSTOM,
                                 MAIN_POSCTL, 0, 0, 0, 0, 0)
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            sticks()
            stick_at = time.monotonic() + STICK_PERIOD_S
            while (left := stick_at - time.monotonic()) > 0:
                msg = gcs.recv_match(blocking=True, timeout=left)
                if msg is not None:
                    received.append(msg)
    [path] = vehicle.log_dir.glob("*.ulg")
    assert sorted(p.name for p in vehicle.log_dir.glob(path.stem + "_*.tlog")), \
        "the .ulg is not beside the .tlogs"
    return path, ULog(str(path)), received, sent


def test_every_topic_parses_with_growing_timestamps(flight):
    _, log, _, _ = flight
    assert not log.file_corruption
    assert {d.name for d in log.data_list} == {t.name for t in TOPICS}
    events = {t.name for t in EVENT_TOPICS}
    for data in log.data_list:
        stamps = data.data["timestamp"].astype(np.int64)
        if data.name in events:  # stamped with the step they arrive in: a step may get two
            assert len(stamps) >= 3 and np.all(np.diff(stamps) >= 0), data.name
        else:
            assert len(stamps) > 20, data.name
            assert np.all(np.diff(stamps) > 0), data.name


def test_vehicle_command_has_the_commands_received(flight):
    _, log, received, _ = flight
    cmd = log.get_dataset("vehicle_command").data
    kinds = [int(c) for c in cmd["command"]]
    firsts = [kinds.index(c) for c in (400, 22, mavlink.MAV_CMD_DO_SET_MODE)]
    assert firsts == sorted(firsts), kinds  # arm, takeoff, then the mode, as sent
    arm = kinds.index(400)
    assert cmd["param1"][arm] == 1.0 and math.isnan(cmd["param5"][kinds.index(22)])
    mode = kinds.index(mavlink.MAV_CMD_DO_SET_MODE)
    assert (cmd["param1"][mode], cmd["param2"][mode]) == (MODE_FLAG_CUSTOM, MAIN_POSCTL)
    assert set(cmd["from_external"]) == {1} and set(cmd["source_system"]) == {255}
    assert set(cmd["target_system"]) == {1} and set(cmd["target_component"]) == {1}
    heartbeat = [m for m in received if m.get_type() == "HEARTBEAT"
                 and m.get_srcComponent() == 1][-1]
    assert heartbeat.custom_mode >> 16 & 0xFF == MAIN_POSCTL  # acted on


def test_input_rc_has_the_sticks_sent_as_px4s_virtual_rc(flight):
    _, log, _, sent = flight
    rc = log.get_dataset("input_rc").data
    assert 0.8 * sent <= len(rc["timestamp"]) <= sent  # loopback loses few, if any
    for k, us in enumerate(STICK_CHANNELS_US):
        assert set(rc[f"values[{k}]"]) == {us}, k
    assert set(rc["values[4]"]) == {0} and set(rc["channel_count"]) == {4}
    assert set(rc["input_source"]) == {6}  # RC_INPUT_SOURCE_MAVLINK


def test_obstacle_distance_equals_the_same_steps_obstacle_distance(flight):
    _, log, received, _ = flight
    fan = log.get_dataset("obstacle_distance").data
    at = {int(t): i for i, t in enumerate(fan["timestamp"])}
    sent = [m for m in received if m.get_type() == "OBSTACLE_DISTANCE"]
    assert len(sent) >= 2
    for msg in sent:
        i = at[msg.time_usec]
        assert [int(fan[f"distances[{k}]"][i]) for k in range(72)] == list(msg.distances)
        assert (fan["max_distance"][i], fan["min_distance"][i], fan["frame"][i],
                fan["sensor_type"][i]) == (msg.max_distance, msg.min_distance, msg.frame,
                                           msg.sensor_type)
        assert fan["increment"][i] == np.float32(msg.increment_f)
        assert fan["angle_offset"][i] == np.float32(msg.angle_offset)
    assert min(min(m.distances) for m in sent) < msg.max_distance  # the cylinder is seen


def test_setpoints_equal_the_same_steps_position_target(flight):
    _, log, received, _ = flight
    target = log.get_dataset("vehicle_local_position_setpoint").data
    at = {int(t): i for i, t in enumerate(target["timestamp"])}
    sent = [m for m in received if m.get_type() == "POSITION_TARGET_LOCAL_NED"]
    assert len(sent) >= 2
    names = {"x": "x", "y": "y", "z": "z", "vx": "vx", "vy": "vy", "vz": "vz",
             "afx": "acceleration[0]", "afy": "acceleration[1]", "afz": "acceleration[2]",
             "yaw": "yaw", "yaw_rate": "yawspeed"}
    for msg in sent:
        i = at[msg.time_boot_ms * 1000]
        for field, topic_field in names.items():
            assert np.array_equal(target[topic_field][i], np.float32(getattr(msg, field)),
                                  equal_nan=True), field
    flown = log.get_dataset("trajectory_setpoint").data
    assert len(flown["timestamp"]) > 20
    takeoff = np.isfinite(flown["position[2]"]) & np.isnan(flown["velocity[2]"])
    assert takeoff.any()  # a position alone: the velocity unused, NaN as PX4's
    assert np.isnan(flown["jerk[0]"]).all()
    both = {int(t): i for i, t in enumerate(flown["timestamp"])}
    for t, i in at.items():
        if t in both and np.isfinite(flown["position[2]"][both[t]]):
            assert target["z"][i] == flown["position[2]"][both[t]]  # the loop's position


def test_local_position_equals_the_same_steps_local_position_ned(flight):
    _, log, received, _ = flight
    pos = log.get_dataset("vehicle_local_position").data
    at = {int(t): i for i, t in enumerate(pos["timestamp"])}
    sent = [m for m in received if m.get_type() == "LOCAL_POSITION_NED"]
    assert len(sent) > 5
    for msg in sent:
        i = at[msg.time_boot_ms * 1000]
        for name in ("x", "y", "z", "vx", "vy", "vz"):
            assert pos[name][i] == np.float32(getattr(msg, name)), name
    assert min(m.z for m in sent) < -2.0


def test_attitude_and_gyro_equal_the_same_steps_attitude_quaternion(flight):
    _, log, received, _ = flight
    att = log.get_dataset("vehicle_attitude").data
    rates = log.get_dataset("vehicle_angular_velocity").data
    at = {int(t): i for i, t in enumerate(att["timestamp"])}
    sent = [m for m in received if m.get_type() == "ATTITUDE_QUATERNION"]
    assert len(sent) > 5
    for msg in sent:
        i = at[msg.time_boot_ms * 1000]
        q = np.array([att[f"q[{k}]"][i] for k in range(4)])
        sign = 1.0 if q[0] >= 0 else -1.0  # the MAVLink estimate's w >= 0 (docs/design.md §4)
        assert np.array_equal(sign * q, np.float32([msg.q1, msg.q2, msg.q3, msg.q4]))
        assert [rates[f"xyz[{k}]"][i] for k in range(3)] == [
            np.float32(v) for v in (msg.rollspeed, msg.pitchspeed, msg.yawspeed)]


def test_status_land_detected_and_battery_follow_the_flight(flight):
    _, log, received, _ = flight
    status = log.get_dataset("vehicle_status").data
    assert status["arming_state"][0] == 1 and status["arming_state"][-1] == 2
    assert 17 in status["nav_state"]  # AUTO_TAKEOFF
    landed = log.get_dataset("vehicle_land_detected").data["landed"]
    assert landed[0] == 1 and landed[-1] == 0
    battery = log.get_dataset("battery_status").data
    sent = [m for m in received if m.get_type() == "SYS_STATUS"]
    assert sent and abs(battery["voltage_v"][-1] - sent[-1].voltage_battery / 1000) < 0.05
    motors = log.get_dataset("actuator_motors").data
    assert motors["control[0]"][-1] > 0.3 and math.isnan(motors["control[11]"][-1])
    truth = log.get_dataset("vehicle_local_position_groundtruth").data
    assert truth["z"][-1] < -2.0


def test_parameters_and_statustexts_are_logged(flight):
    _, log, received, _ = flight
    assert log.initial_parameters["MIS_TAKEOFF_ALT"] == pytest.approx(2.5)
    assert isinstance(log.initial_parameters["MAV_TYPE"], int)
    texts = {m.message for m in log.logged_messages}
    said = {m.text for m in received if m.get_type() == "STATUSTEXT"}
    assert said <= texts
    assert log.msg_info_dict["sys_name"] == "mpcgps"


@pytest.mark.parametrize("tool", [["ulog_info"], ["ulog_params"], ["ulog_messages"],
                                  ["ulog2csv", "-o", "{out}"]])
def test_pyulogs_tools_read_it(flight, tmp_path, tool):
    path, _, _, _ = flight
    args = [str(TOOLS / tool[0])] + [a.format(out=tmp_path) for a in tool[1:]] + [str(path)]
    done = subprocess.run(args, capture_output=True, text=True, timeout=60, check=False)
    assert done.returncode == 0, done.stderr
    assert "corrupt" not in done.stdout.lower() + done.stderr.lower()
    if tool[0] == "ulog2csv":
        assert len(list(tmp_path.glob("*.csv"))) == len(TOPICS)


def test_a_copy_cut_mid_message_reads_to_its_last_complete_message(flight, tmp_path):
    path, log, _, _ = flight
    data = path.read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(data[:len(data) * 2 // 3 + 7])
    short = ULog(str(cut))
    pos, full = (d.get_dataset("vehicle_local_position").data["timestamp"]
                 for d in (short, log))
    assert 0 < len(pos) < len(full) and np.array_equal(pos, full[:len(pos)])


def test_a_vehicle_killed_in_flight_leaves_a_log_read_to_its_last_complete_message(tmp_path):
    vehicle = start_vehicle(tmp_path, "--speed", "4")
    try:
        gcs = vehicle.gcs()
        wait_heartbeat(gcs)
        assert command(gcs, vehicle.system_id, 400, 1).result == mavlink.MAV_RESULT_ACCEPTED
        assert command(gcs, vehicle.system_id, 22, math.nan, 0, 0, math.nan, math.nan,
                       math.nan, math.nan).result == mavlink.MAV_RESULT_ACCEPTED
        assert recv_until(gcs, lambda m: m.relative_alt > 2000, 15.0,
                          "GLOBAL_POSITION_INT") is not None, "did not climb"
        seen = recv_until(gcs, lambda m: m.time_boot_ms >= 6000, 15.0, "GLOBAL_POSITION_INT")
        assert seen is not None, "the vehicle's clock stopped"
        last_seen_us = seen.time_boot_ms * 1000
    finally:
        vehicle.proc.send_signal(signal.SIGKILL)
        vehicle.proc.wait(10)
        stop_vehicle(vehicle)
    (path,) = vehicle.log_dir.glob("*.ulg")
    log = ULog(str(path))
    position = log.get_dataset("vehicle_local_position").data
    assert len(position["timestamp"]) >= 100 and np.all(np.diff(position["timestamp"]) > 0)
    # Up to the last whole write (1 s of vehicle time, WRITE_STEPS) before the kill: the
    # climb that was seen on the GCS link is in the log, cut short by at most that.
    assert position["timestamp"][-1] >= last_seen_us - 1_100_000
    assert -position["z"][-1] > 1.0
