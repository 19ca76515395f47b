"""Streams on request (issue M): the ground truth (HIL_STATE_QUATERNION) and the IMU in PX4's
scaled and raw forms, served on both links at the rate asked in simulated time, and a changed
parameter broadcast on every link, against the real vehicle process."""

from __future__ import annotations

import math
import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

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
