"""The vehicle process's ULog (.ulg beside its .tlogs), read with pyulog, PX4's reader, and
its command-line tools, after a takeoff and hover."""

from __future__ import annotations

import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink
from pyulog import ULog

from flightstack.log.topics import TOPICS
from tests.vehicle_process import command, recv_until, running_vehicle, wait_heartbeat

TOOLS = Path(sys.executable).parent
"""Where pyulog's console scripts are."""


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """A takeoff to 2.5 m and 2 s of hover; the .ulg and the GCS link's messages meanwhile."""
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
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            msg = gcs.recv_match(blocking=True, timeout=0.5)
            if msg is not None:
                received.append(msg)
    [path] = vehicle.log_dir.glob("*.ulg")
    assert sorted(p.name for p in vehicle.log_dir.glob(path.stem + "_*.tlog")), \
        "the .ulg is not beside the .tlogs"
    return path, ULog(str(path)), received


def test_every_topic_parses_with_growing_timestamps(flight):
    _, log, _ = flight
    assert not log.file_corruption
    assert {d.name for d in log.data_list} == {t.name for t in TOPICS}
    for data in log.data_list:
        stamps = data.data["timestamp"]
        assert len(stamps) > 20, data.name
        assert np.all(np.diff(stamps.astype(np.int64)) > 0), data.name


def test_local_position_equals_the_same_steps_local_position_ned(flight):
    _, log, received = flight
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
    _, log, received = flight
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
    _, log, received = flight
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
    _, log, received = flight
    assert log.initial_parameters["MIS_TAKEOFF_ALT"] == pytest.approx(2.5)
    assert isinstance(log.initial_parameters["MAV_TYPE"], int)
    texts = {m.message for m in log.logged_messages}
    said = {m.text for m in received if m.get_type() == "STATUSTEXT"}
    assert said <= texts
    assert log.msg_info_dict["sys_name"] == "mpcgps"


@pytest.mark.parametrize("tool", [["ulog_info"], ["ulog_params"], ["ulog_messages"],
                                  ["ulog2csv", "-o", "{out}"]])
def test_pyulogs_tools_read_it(flight, tmp_path, tool):
    path, _, _ = flight
    args = [str(TOOLS / tool[0])] + [a.format(out=tmp_path) for a in tool[1:]] + [str(path)]
    done = subprocess.run(args, capture_output=True, text=True, timeout=60, check=False)
    assert done.returncode == 0, done.stderr
    assert "corrupt" not in done.stdout.lower() + done.stderr.lower()
    if tool[0] == "ulog2csv":
        assert len(list(tmp_path.glob("*.csv"))) == len(TOPICS)


def test_a_copy_cut_mid_message_reads_to_its_last_complete_message(flight, tmp_path):
    path, log, _ = flight
    data = path.read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(data[:len(data) * 2 // 3 + 7])
    short = ULog(str(cut))
    pos, full = (d.get_dataset("vehicle_local_position").data["timestamp"]
                 for d in (short, log))
    assert 0 < len(pos) < len(full) and np.array_equal(pos, full[:len(pos)])
