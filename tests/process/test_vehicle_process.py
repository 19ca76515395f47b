"""The real vehicle process on free loopback ports: links, modes, lockstep, failsafe, bad input."""

from __future__ import annotations

import math
import socket
import struct
import subprocess
import sys
import time

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from flightstack.core.modes import MAIN_AUTO, SUB_LAND, mode_from_custom
from flightstack.core.params import iris_plus
from flightstack.core.wire import INSTRUMENTED_FRAME, ONBOARD_ALLOWED
from tests.vehicle_process import command, recv_until, running_vehicle, wait_heartbeat

HOVER_COMMAND = (iris_plus().hover_speed_rad_s - 100.0) / 1000.0
POSITION_MESSAGES = {"LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "ODOMETRY", "HOME_POSITION",
                     "GPS_RAW_INT", "ATT_POS_MOCAP", "VISION_POSITION_ESTIMATE"}
OFFBOARD = (1.0, 6.0, 0.0)


def motor_command(conn, system_id, t_us, value):
    """SET_ACTUATOR_CONTROL_TARGET with all four motors at ``value``."""
    conn.mav.set_actuator_control_target_send(t_us, 0, system_id, 1, [value] * 4 + [0.0] * 4)


class LockstepDriver:
    """Answers each lockstep frame of the API link with a motor command; a frame the vehicle
    sends again (our answer late or lost) gets the same answer again and is not a new frame."""

    def __init__(self, conn, system_id, closing="ODOMETRY"):
        self.conn = conn
        self.system_id = system_id
        self.closing = closing
        self.frames: list[dict[str, dict]] = []
        self.last_answer: tuple[int, float] | None = None
        self.texts: list[tuple[int, str]] = []
        self.heartbeats: list = []
        self.acks: list = []

    def next_frame(self, timeout_s=30.0) -> dict[str, dict]:
        """Collect messages until the closing message of a frame; returns them by type."""
        frame: dict[str, dict] = {}
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            msg = self.conn.recv_match(blocking=True, timeout=0.5)
            if msg is None or msg.get_srcComponent() != 1:
                continue
            kind = msg.get_type()
            if kind == "STATUSTEXT":
                self.texts.append((msg.severity, msg.text))
            elif kind == "HEARTBEAT":
                self.heartbeats.append(msg)
            elif kind == "COMMAND_ACK":
                self.acks.append(msg)
            if kind in INSTRUMENTED_FRAME:
                frame[kind] = msg.to_dict()
                frame[kind]["_stamp"] = getattr(msg, "time_usec", None)
            if kind == self.closing:
                if self.last_answer and frame[kind]["_stamp"] == self.last_answer[0]:
                    motor_command(self.conn, self.system_id, *self.last_answer)
                    frame = {}
                    continue
                self.frames.append(frame)
                return frame
        raise AssertionError("no lockstep frame within the timeout")

    def answer(self, frame, value):
        """Command for this frame's stamp."""
        self.last_answer = (frame[self.closing]["_stamp"], value)
        motor_command(self.conn, self.system_id, *self.last_answer)


def fly_lockstep_sequence(tmp_path, steps=60):
    """Reset in the air, OFFBOARD, arm, then a fixed varying command sequence; the frames."""
    with running_vehicle(tmp_path, "--lockstep", "--seed", "7", "--no-tlog") as vehicle:
        conn = vehicle.api()
        driver = LockstepDriver(conn, vehicle.system_id)
        for k in range(steps):
            frame = driver.next_frame()
            if k == 1:
                conn.mav.command_long_send(vehicle.system_id, 1, 31010, 0, 0.0, 0.0, -1.5,
                                           0.0, math.nan, math.nan, math.nan)
            if k == 3:
                conn.mav.command_long_send(vehicle.system_id, 1, 176, 0, *OFFBOARD, 0, 0, 0, 0)
            if k == 4:
                conn.mav.command_long_send(vehicle.system_id, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
            driver.answer(frame, HOVER_COMMAND + 0.02 * math.sin(0.3 * k))
        return driver.frames


def test_lockstep_is_deterministic(tmp_path):
    first = fly_lockstep_sequence(tmp_path / "a")
    second = fly_lockstep_sequence(tmp_path / "b")
    assert len(first) == len(second) == 60
    stamps = [f["ODOMETRY"]["_stamp"] for f in first]
    assert stamps == sorted(stamps) and stamps[-1] - stamps[0] == 59 * 50_000
    moved = [f["ODOMETRY"]["z"] for f in first[10:]]
    assert max(moved) - min(moved) > 0.01, "the command sequence should move the vehicle"
    for a, b in zip(first, second, strict=True):
        assert repr(a) == repr(b)  # repr: NaN covariances compare equal


def test_onboard_link_never_carries_position(tmp_path):
    with running_vehicle(tmp_path, "--api-link", "onboard", "--speed", "4") as vehicle:
        conn = vehicle.api()
        wait_heartbeat(conn)
        # Ask for position messages every way a client could: they must be refused.
        for msg_id in (32, 33, 331, 242, 24):
            ack = command(conn, vehicle.system_id, 511, msg_id, 100000)
            assert ack is not None and ack.result == mavlink.MAV_RESULT_DENIED
            ack = command(conn, vehicle.system_id, 512, msg_id)
            assert ack is not None and ack.result == mavlink.MAV_RESULT_DENIED
        conn.mav.param_request_list_send(vehicle.system_id, 1)
        seen: dict[str, int] = {}
        deadline = time.monotonic() + 4.0
        while time.monotonic() < deadline:
            msg = conn.recv_match(blocking=True, timeout=0.5)
            if msg is not None:
                seen[msg.get_type()] = seen.get(msg.get_type(), 0) + 1
        assert set(seen) <= ONBOARD_ALLOWED, set(seen) - ONBOARD_ALLOWED
        assert not set(seen) & POSITION_MESSAGES
        for kind in ("OBSTACLE_DISTANCE", "VISION_SPEED_ESTIMATE", "ATTITUDE_QUATERNION",
                     "HIGHRES_IMU", "DISTANCE_SENSOR", "HEARTBEAT"):
            assert seen.get(kind, 0) > 0, f"onboard link is missing {kind}"
        # The GCS link of the same vehicle still carries the full telemetry.
        gcs = vehicle.gcs()
        assert recv_until(gcs, lambda m: True, 5.0, types="GLOBAL_POSITION_INT") is not None


def test_pymavlink_sets_and_reads_back_a_parameter(tmp_path):
    with running_vehicle(tmp_path, "--speed", "2") as vehicle:
        gcs = vehicle.gcs()
        wait_heartbeat(gcs)
        gcs.mav.param_set_send(vehicle.system_id, 1, b"COM_OF_LOSS_T", 2.5,
                               mavlink.MAV_PARAM_TYPE_REAL32)
        echo = recv_until(gcs, lambda m: m.param_id == "COM_OF_LOSS_T", 5.0, "PARAM_VALUE")
        assert echo is not None and echo.param_value == 2.5
        gcs.mav.param_request_read_send(vehicle.system_id, 1, b"COM_OF_LOSS_T", -1)
        read = recv_until(gcs, lambda m: m.param_id == "COM_OF_LOSS_T", 5.0, "PARAM_VALUE")
        assert read is not None and read.param_value == 2.5
        gcs.mav.param_set_send(vehicle.system_id, 1, b"COM_OF_LOSS_T", 99.0,
                               mavlink.MAV_PARAM_TYPE_REAL32)
        refused = recv_until(gcs, lambda m: m.param_id == "COM_OF_LOSS_T", 5.0, "PARAM_VALUE")
        assert refused is not None and refused.param_value == 2.5


def test_arm_takeoff_hold_and_land(tmp_path):
    with running_vehicle(tmp_path, "--speed", "4") as vehicle:
        gcs = vehicle.gcs()
        wait_heartbeat(gcs)
        assert command(gcs, vehicle.system_id, 400, 1).result == mavlink.MAV_RESULT_ACCEPTED
        ack = command(gcs, vehicle.system_id, 22, math.nan, 0, 0, math.nan, math.nan, math.nan,
                      math.nan)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        high = recv_until(gcs, lambda m: m.relative_alt > 2300, 15.0, "GLOBAL_POSITION_INT")
        assert high is not None, "did not climb to the takeoff altitude"
        held = [m.relative_alt for m in _collect(gcs, "GLOBAL_POSITION_INT", 2.0)]
        assert max(held) - min(held) < 300 and min(held) > 2200
        assert command(gcs, vehicle.system_id, 21).result == mavlink.MAV_RESULT_ACCEPTED
        down = recv_until(gcs, lambda m: m.landed_state == 1, 30.0, "EXTENDED_SYS_STATE")
        assert down is not None, "did not land"
        disarmed = recv_until(gcs, lambda m: m.get_srcComponent() == 1
                              and not m.base_mode & 128, 15.0, "HEARTBEAT")
        assert disarmed is not None, "did not disarm after landing"


def _collect(conn, kind, seconds):
    """Every message of one type received during ``seconds``."""
    out = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=kind, blocking=True, timeout=0.5)
        if msg is not None:
            out.append(msg)
    return out


def _stream_hover_commands(conn, system_id, seconds):
    """Answer every ODOMETRY with a hover command for ``seconds`` of wall time."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        odo = conn.recv_match(type="ODOMETRY", blocking=True, timeout=0.5)
        if odo is not None:
            motor_command(conn, system_id, odo.time_usec, HOVER_COMMAND)


def test_offboard_loss_failsafe_lands_without_crash(tmp_path):
    with running_vehicle(tmp_path, "--speed", "4", "--sensor-noise", "0") as vehicle:
        api = vehicle.api()
        gcs = vehicle.gcs()
        wait_heartbeat(api)
        ack = command(api, vehicle.system_id, 31010, 0, 0, -2.0, 0, math.nan, math.nan,
                      math.nan)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        _stream_hover_commands(api, vehicle.system_id, 0.3)
        assert command(api, vehicle.system_id, 176, *OFFBOARD).result == 0
        assert command(api, vehicle.system_id, 400, 1).result == 0
        _stream_hover_commands(api, vehicle.system_id, 0.5)
        texts = []
        land = recv_until(gcs, lambda m: (texts.append(m.text) if m.get_type() == "STATUSTEXT"
                                          else None) or (m.get_type() == "HEARTBEAT"
                          and mode_from_custom(m.custom_mode) == (MAIN_AUTO, SUB_LAND)),
                          5.0, ["HEARTBEAT", "STATUSTEXT"])
        assert land is not None, f"no LAND failsafe; texts: {texts}"
        disarmed = recv_until(gcs, lambda m: (texts.append(m.text) if m.get_type() ==
                              "STATUSTEXT" else None) or (m.get_type() == "HEARTBEAT"
                              and not m.base_mode & 128), 20.0, ["HEARTBEAT", "STATUSTEXT"])
        assert disarmed is not None, f"did not land and disarm; texts: {texts}"
        assert any("offboard control lost" in t for t in texts)
        assert not any(t.startswith("CRASH") for t in texts)
        assert disarmed.system_status != mavlink.MAV_STATE_EMERGENCY


def test_bad_input_is_counted_and_the_vehicle_keeps_flying(tmp_path):
    with running_vehicle(tmp_path, "--speed", "1") as vehicle:
        gcs = vehicle.gcs()
        wait_heartbeat(gcs)
        target = ("127.0.0.1", vehicle.gcs_local_port)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rng = np.random.default_rng(1)
        good = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        hb = good.heartbeat_encode(6, 8, 0, 0, 0).pack(good)
        for _ in range(200):
            sock.sendto(rng.bytes(int(rng.integers(1, 300))), target)
        sock.sendto(hb[:7], target)  # truncated
        bad_crc = bytearray(hb)
        bad_crc[-1] ^= 0xFF
        sock.sendto(bytes(bad_crc), target)
        unknown = bytearray(hb)
        unknown[7:10] = (60000).to_bytes(3, "little")
        sock.sendto(bytes(unknown), target)
        for value in (math.nan, math.inf, -math.inf, 5.0, -3.0):
            gcs.mav.set_actuator_control_target_send(0, 0, vehicle.system_id, 1, [value] * 8)
        for params in ((math.nan,) * 7, (1e30, 5, 0, 0, 0, 0, 0)):
            gcs.mav.command_long_send(vehicle.system_id, 1, 31010, 0, *params)
            gcs.mav.command_long_send(vehicle.system_id, 1, 400, 0, *params)
            gcs.mav.command_long_send(vehicle.system_id, 1, 176, 0, *params)
        beats = [m for m in _collect(gcs, ["HEARTBEAT", "SYS_STATUS", "LOCAL_POSITION_NED",
                                           "STATUSTEXT"], 3.5)]
        assert vehicle.alive()
        hb_times = [m._timestamp for m in beats if m.get_type() == "HEARTBEAT"
                    and m.get_srcComponent() == 1]
        gaps = np.diff(hb_times)
        assert len(hb_times) >= 3 and np.all((gaps > 0.8) & (gaps < 1.2)), hb_times
        status = [m for m in beats if m.get_type() == "SYS_STATUS"]
        assert status and status[-1].errors_comm >= 200
        positions = [m for m in beats if m.get_type() == "LOCAL_POSITION_NED"]
        assert positions and all(math.isfinite(v) for m in positions
                                 for v in (m.x, m.y, m.z, m.vx, m.vy, m.vz))
        texts = [m.text for m in beats if m.get_type() == "STATUSTEXT"]
        assert any("non-finite motor command" in t for t in texts), texts
        ack = command(gcs, vehicle.system_id, 400, 1)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED


def test_silent_controller_ends_lockstep_and_triggers_the_failsafe(tmp_path):
    with running_vehicle(tmp_path, "--lockstep", "--no-tlog", "--sensor-noise", "0") as vehicle:
        conn = vehicle.api()
        driver = LockstepDriver(conn, vehicle.system_id)
        for k in range(12):
            frame = driver.next_frame()
            if k == 0:
                conn.mav.command_long_send(vehicle.system_id, 1, 31010, 0, 0.0, 0.0, -2.0,
                                           0.0, 0.0, 0.0, 0.0)
            if k == 2:
                conn.mav.command_long_send(vehicle.system_id, 1, 176, 0, *OFFBOARD, 0, 0, 0, 0)
            if k == 3:
                conn.mav.command_long_send(vehicle.system_id, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
            driver.answer(frame, HOVER_COMMAND)
        silent_since = time.monotonic()
        text = recv_until(conn, lambda m: "silent" in m.text, 10.0, "STATUSTEXT")
        assert text is not None and time.monotonic() - silent_since >= 4.5
        land = recv_until(conn, lambda m: m.get_srcComponent() == 1 and mode_from_custom(
            m.custom_mode) == (MAIN_AUTO, SUB_LAND), 5.0, "HEARTBEAT")
        assert land is not None, "offboard-loss failsafe after leaving lockstep"
        frame = driver.next_frame()
        driver.answer(frame, HOVER_COMMAND)
        back = recv_until(conn, lambda m: "back in lockstep" in m.text, 5.0, "STATUSTEXT")
        assert back is not None


def test_several_instances_side_by_side(tmp_path):
    with running_vehicle(tmp_path / "0", "--instance", "3", "--speed", "2") as a, \
            running_vehicle(tmp_path / "1", "--instance", "4", "--speed", "2") as b:
        hb_a = wait_heartbeat(a.gcs())
        hb_b = wait_heartbeat(b.gcs())
        assert (hb_a.get_srcSystem(), hb_b.get_srcSystem()) == (4, 5)
        assert a.api_local_port != b.api_local_port


def test_instance_ports_follow_px4():
    from flightstack.server import SitlConfig

    assert SitlConfig(instance=2, payload_link=True).ports() == {
        "gcs_local": 18572, "gcs_remote": 14550, "api_local": 14582, "api_remote": 14542,
        "payload_local": 14282, "payload_remote": 14032}
    unopened = SitlConfig(instance=2).ports()  # a vehicle made in process opens no payload link
    assert (unopened["payload_local"], unopened["payload_remote"]) == (0, 0)


def test_tlogs_are_written_and_readable(tmp_path):
    with running_vehicle(tmp_path, "--speed", "4") as vehicle:
        wait_heartbeat(vehicle.gcs())
        time.sleep(1.0)
    tlogs = sorted(vehicle.log_dir.glob("*.tlog"))
    assert [p.name.rsplit("_", 1)[1] for p in tlogs] == ["api.tlog", "gcs.tlog", "payload.tlog"]
    log = mavutil.mavlink_connection(str(tlogs[1]))
    kinds = set()
    while (msg := log.recv_match()) is not None:
        kinds.add(msg.get_type())
    assert {"HEARTBEAT", "GLOBAL_POSITION_INT", "ATTITUDE"} <= kinds
    with open(tlogs[1], "rb") as f:
        stamp = struct.unpack(">Q", f.read(8))[0]
    assert abs(stamp / 1e6 - time.time()) < 600


def test_crash_into_the_cylinder_is_reported_and_frozen(tmp_path):
    with running_vehicle(tmp_path, "--lockstep", "--no-tlog", "--sensor-noise", "0") as vehicle:
        conn = vehicle.api()
        driver = LockstepDriver(conn, vehicle.system_id)
        frame = driver.next_frame()
        # 3 m in front of the cylinder (surface at north 4.5 m), coasting north at 4 m/s.
        conn.mav.command_long_send(vehicle.system_id, 1, 31010, 0, 3.0, 0.0, -1.5, 0.0,
                                   4.0, 0.0, 0.0)
        driver.answer(frame, HOVER_COMMAND)
        for k in range(40):
            frame = driver.next_frame()
            if k == 1:
                conn.mav.command_long_send(vehicle.system_id, 1, 176, 0, *OFFBOARD, 0, 0, 0, 0)
            if k == 2:
                conn.mav.command_long_send(vehicle.system_id, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
            driver.answer(frame, HOVER_COMMAND)
        crashes = [(sev, text) for sev, text in driver.texts if text.startswith("CRASH:")]
        assert len(crashes) == 1 and crashes[0][0] == mavlink.MAV_SEVERITY_EMERGENCY, driver.texts
        assert "obstacle" in crashes[0][1]
        last = [f["ODOMETRY"] for f in driver.frames[-5:]]
        assert all(o["x"] == last[0]["x"] and o["vx"] == 0 for o in last), "must freeze"
        assert 4.0 < last[0]["x"] < 4.5, "the body's nose touches the surface at 4.265 m"
        assert driver.heartbeats[-1].system_status == mavlink.MAV_STATE_EMERGENCY
        assert not driver.heartbeats[-1].base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        conn.mav.command_long_send(vehicle.system_id, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        for _ in range(3):
            driver.answer(driver.next_frame(), HOVER_COMMAND)
        arm_acks = [a for a in driver.acks if a.command == 400]
        rejected = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        assert arm_acks[-1].result == rejected, "armed before a reset"


def test_sigterm_stops_cleanly(tmp_path):
    with running_vehicle(tmp_path, "--speed", "1") as vehicle:
        wait_heartbeat(vehicle.gcs())
    assert vehicle.proc.returncode == 0
    assert "stopped at" in (tmp_path / "vehicle.log").read_text()


def test_a_missing_or_corrupt_world_file_is_a_clear_error(tmp_path):
    corrupt = tmp_path / "corrupt.json"
    corrupt.write_text('{"format": "mpcgps-world/1", "cylinders": [{"north_m": 1}]')
    for world in (str(tmp_path / "missing.json"), str(corrupt)):
        done = subprocess.run([sys.executable, "-m", "flightstack", "--world", world,
                               "--no-tlog"], capture_output=True, text=True, timeout=60)
        assert done.returncode == 2
        assert "mpcgps sitl:" in done.stderr and world.rsplit("/", 1)[1] in done.stderr
