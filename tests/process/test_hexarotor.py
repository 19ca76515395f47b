"""``mpcgps sitl --airframe hex`` against the real vehicle process (issue M): PX4's SIH
hexarotor's parameters, HEARTBEAT type and six motor outputs, a hover that holds its altitude,
and a landing."""

from __future__ import annotations

import math
import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from flightstack.core import codec  # noqa: E402
from tests.vehicle_process import (  # noqa: E402
    command,
    recv_until,
    running_vehicle,
    wait_heartbeat,
)

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
HOVER_M = 5.0
"""Takeoff altitude of these flights."""


def param(gcs, system_id: int, name: str) -> float:
    """A parameter's value read with PARAM_REQUEST_READ."""
    gcs.mav.param_request_read_send(system_id, 1, name.encode(), -1)
    msg = recv_until(gcs, lambda m: m.param_id == name, 5.0, types="PARAM_VALUE")
    assert msg is not None, f"no PARAM_VALUE of {name}"
    return codec.param_from_wire(msg.param_value, msg.param_type)


def take_off(gcs, system_id: int) -> None:
    """Arm, NAV_TAKEOFF to MIS_TAKEOFF_ALT = HOVER_M, and wait there."""
    gcs.mav.send(codec.param_set(system_id, "MIS_TAKEOFF_ALT", HOVER_M, False))
    recv_until(gcs, lambda m: m.param_id == "MIS_TAKEOFF_ALT", 3.0, types="PARAM_VALUE")
    assert command(gcs, system_id, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED
    ack = command(gcs, system_id, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan,
                  math.nan, math.nan)
    assert ack.result == ACCEPTED
    up = recv_until(gcs, lambda m: -m.z > HOVER_M - 0.1, 30.0, types="LOCAL_POSITION_NED")
    assert up is not None, "did not climb"


def altitudes(gcs, duration_s: float) -> list[float]:
    """LOCAL_POSITION_NED altitudes over duration_s of simulated time."""
    first = recv_until(gcs, lambda m: True, 5.0, types="LOCAL_POSITION_NED")
    out = [-first.z]
    while True:
        msg = recv_until(gcs, lambda m: True, 5.0, types="LOCAL_POSITION_NED")
        assert msg is not None, "LOCAL_POSITION_NED stopped"
        out.append(-msg.z)
        if (msg.time_boot_ms - first.time_boot_ms) / 1000.0 >= duration_s:
            return out


def land(gcs, system_id: int, timeout_s: float = 60.0) -> None:
    """NAV_LAND, then wait until the vehicle has disarmed on the ground."""
    assert command(gcs, system_id, mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan,
                   math.nan, math.nan).result == ACCEPTED
    disarmed = recv_until(gcs, lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
                          timeout_s, types="HEARTBEAT")
    assert disarmed is not None, "did not land and disarm"


def test_the_hexarotor_is_px4s_sih_hex_and_hovers(tmp_path):
    with running_vehicle(tmp_path, "--world", "empty", "--airframe", "hex",
                         "--speed", "5") as vehicle:
        gcs = vehicle.gcs()
        beat = wait_heartbeat(gcs)
        assert beat.type == mavlink.MAV_TYPE_HEXAROTOR
        sid = vehicle.system_id
        assert param(gcs, sid, "SYS_AUTOSTART") == 10044
        assert param(gcs, sid, "CA_ROTOR_COUNT") == 6
        assert param(gcs, sid, "PWM_MAIN_FUNC6") == 106
        take_off(gcs, sid)
        held = altitudes(gcs, 5.0)
        assert max(abs(a - HOVER_M) for a in held) < 0.1, held
        servo = recv_until(gcs, lambda m: True, 5.0, types="SERVO_OUTPUT_RAW")
        six = [getattr(servo, f"servo{n}_raw") for n in range(1, 7)]
        assert min(six) > 1400 and max(six) - min(six) < 30, six  # all six share the hover
        assert servo.servo7_raw == 0
        assert command(gcs, sid, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                       mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS, 50_000).result == ACCEPTED
        outputs = recv_until(gcs, lambda m: True, 5.0, types="ACTUATOR_OUTPUT_STATUS")
        assert all(o > 1400 for o in outputs.actuator[:6]) and outputs.actuator[6] == 0, outputs
        land(gcs, sid)
        gcs.close()
        assert vehicle.alive()
