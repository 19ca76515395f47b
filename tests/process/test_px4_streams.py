"""Streams on request (issue M): the ground truth (HIL_STATE_QUATERNION), the IMU in PX4's
scaled and raw forms and the actuator outputs, served on both links at the rate asked in
simulated time, and a changed parameter broadcast on every link, against the real vehicle
process."""

from __future__ import annotations

import math
import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from flightstack.core import codec  # noqa: E402
from flightstack.core.params import GRAVITY_M_S2  # noqa: E402
from tests.vehicle_process import (  # noqa: E402
    command,
    recv_until,
    running_vehicle,
    wait_heartbeat,
)

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
ON_REQUEST = {"HIL_STATE_QUATERNION": (mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, "time_usec"),
              "SCALED_IMU": (mavlink.MAVLINK_MSG_ID_SCALED_IMU, "time_boot_ms"),
              "RAW_IMU": (mavlink.MAVLINK_MSG_ID_RAW_IMU, "time_usec")}


def collect(link, name: str, count: int) -> list:
    """The next count messages of one type (fewer if 10 s pass)."""
    out = []
    while len(out) < count:
        msg = recv_until(link, lambda m: True, 10.0, types=name)
        if msg is None:
            break
        out.append(msg)
    return out


def test_ground_truth_and_imu_stream_on_request_on_both_links(tmp_path):
    with running_vehicle(tmp_path, "--world", "empty", "--speed", "2") as vehicle:
        gcs, api = vehicle.gcs(), vehicle.api()
        wait_heartbeat(gcs)
        wait_heartbeat(api)
        sid = vehicle.system_id
        for link in (gcs, api):
            for name, (msg_id, stamp) in ON_REQUEST.items():
                ack = command(link, sid, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 100_000)
                assert ack.result == ACCEPTED, (name, ack)
                got = collect(link, name, 6)
                assert len(got) == 6, f"{name}: {len(got)} messages"
                scale = 1e-6 if stamp == "time_usec" else 1e-3
                gaps = [scale * (b - a) for a, b in zip(
                    [getattr(m, stamp) for m in got], [getattr(m, stamp) for m in got[1:]],
                    strict=False)]
                assert all(abs(g - 0.1) < 0.026 for g in gaps[1:]), (name, gaps)  # 1st: phase
        truth = collect(gcs, "HIL_STATE_QUATERNION", 1)[0]
        position = recv_until(gcs, lambda m: True, 5.0, types="GLOBAL_POSITION_INT")
        assert abs(truth.lat - position.lat) < 20 and abs(truth.lon - position.lon) < 20
        assert abs(truth.alt - position.alt) < 50
        assert math.isclose(math.hypot(*truth.attitude_quaternion), 1.0, abs_tol=1e-5)
        imu = collect(gcs, "SCALED_IMU", 1)[0]
        highres = recv_until(gcs, lambda m: True, 5.0, types="HIGHRES_IMU")
        assert abs(imu.zacc - 1e3 * highres.zacc / GRAVITY_M_S2) < 60  # landed: about -1 g
        assert imu.zacc < -900 and imu.temperature == 2500
        ack = command(gcs, sid, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                      mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, -1)
        assert ack.result == ACCEPTED
        gcs.recv_match(type="HIL_STATE_QUATERNION", blocking=True, timeout=0.3)  # in flight
        assert recv_until(gcs, lambda m: True, 1.5, types="HIL_STATE_QUATERNION") is None
        gcs.close()
        api.close()


def test_a_changed_parameter_is_broadcast_on_every_link(tmp_path):
    """PX4's parameter manager sends a changed value unasked: the link that set it sees the echo
    and then the broadcast, the other link the broadcast (what MAVSDK's parameter subscriptions,
    SYS_FAILURE_EN's among them, are told by)."""
    with running_vehicle(tmp_path, "--world", "empty", "--speed", "2") as vehicle:
        gcs, api = vehicle.gcs(), vehicle.api()
        wait_heartbeat(gcs)
        wait_heartbeat(api)
        sid = vehicle.system_id
        gcs.mav.param_set_send(sid, 1, b"MIS_TAKEOFF_ALT", 7.5, mavlink.MAV_PARAM_TYPE_REAL32)
        for link, copies in ((gcs, 2), (api, 1)):
            seen = []
            while True:
                msg = recv_until(link, lambda m: m.param_id == "MIS_TAKEOFF_ALT", 3.0,
                                 types="PARAM_VALUE")
                if msg is None:
                    break
                seen.append(msg.param_value)
            assert seen == [7.5] * copies, (link, seen)
        gcs.close()
        api.close()


def test_actuator_outputs_follow_their_functions_and_do_set_actuator(tmp_path):
    """ACTUATOR_OUTPUT_STATUS on request: outputs 1..4 the motors (900 µs disarmed, at least
    1000 armed), an output routed to the actuator set (PWM_MAIN_FUNC5 = 305) at its disarmed
    width until DO_SET_ACTUATOR (COMMAND_INT, x scaled by 1e7) sets it, y unset leaving the
    next one; a set index but 0 or a value beyond [-1, 1] DENIED."""
    with running_vehicle(tmp_path, "--world", "empty", "--speed", "2") as vehicle:
        gcs = vehicle.gcs()
        wait_heartbeat(gcs)
        sid = vehicle.system_id
        gcs.mav.param_set_send(sid, 1, b"PWM_MAIN_FUNC5", *codec.param_to_wire(305, True))
        recv_until(gcs, lambda m: m.param_id == "PWM_MAIN_FUNC5", 3.0, types="PARAM_VALUE")
        ack = command(gcs, sid, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                      mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS, 50_000)
        assert ack.result == ACCEPTED
        status = collect(gcs, "ACTUATOR_OUTPUT_STATUS", 2)[-1]
        assert status.active == 16 and list(status.actuator[:6]) == [900.0] * 5 + [0.0]
        gcs.mav.command_int_send(sid, 1, mavlink.MAV_FRAME_MISSION,
                                 mavlink.MAV_CMD_DO_SET_ACTUATOR, 0, 0, math.nan, math.nan,
                                 math.nan, math.nan, 5_000_000, 2**31 - 1, 0.0)
        ack = recv_until(gcs, lambda m: m.command == mavlink.MAV_CMD_DO_SET_ACTUATOR, 3.0,
                         types="COMMAND_ACK")
        assert ack.result == ACCEPTED
        status = collect(gcs, "ACTUATOR_OUTPUT_STATUS", 2)[-1]
        assert status.actuator[4] == 1750.0 and status.actuator[5] == 0.0, status.actuator[:6]
        for p in ((2.0, *[math.nan] * 5, 0.0), (*[math.nan] * 6, 1.0)):
            ack = command(gcs, sid, mavlink.MAV_CMD_DO_SET_ACTUATOR, *p)
            assert ack.result == mavlink.MAV_RESULT_DENIED, p
        assert command(gcs, sid, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED
        status = recv_until(gcs, lambda m: min(m.actuator[:4]) >= 1000.0, 5.0,
                            types="ACTUATOR_OUTPUT_STATUS")
        assert status is not None and status.actuator[4] == 1750.0
        gcs.close()
