"""``mpcgps sitl --airframe hex`` against the real vehicle process (issue M): PX4's SIH
hexarotor's parameters, HEARTBEAT type and six motor outputs, a hover that holds its altitude,
and a landing."""

from __future__ import annotations

import math
import os
from contextlib import contextmanager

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


def texts_until(gcs, wanted: str, timeout_s: float) -> list[str]:
    """STATUSTEXTs received until one contains ``wanted`` (an AssertionError if none does)."""
    seen: list[str] = []
    found = recv_until(gcs, lambda m: seen.append(m.text) or wanted in m.text, timeout_s,
                       types="STATUSTEXT")
    assert found is not None, f"no {wanted!r} in {seen}"
    return seen


def outputs_us(gcs) -> list[float]:
    """The 16 PWM outputs of the next ACTUATOR_OUTPUT_STATUS, µs."""
    msg = recv_until(gcs, lambda m: True, 5.0, types="ACTUATOR_OUTPUT_STATUS")
    assert msg is not None, "no ACTUATOR_OUTPUT_STATUS"
    return list(msg.actuator)


def inject_motor(gcs, system_id: int, kind: int, instance: int) -> None:
    ack = command(gcs, system_id, mavlink.MAV_CMD_INJECT_FAILURE,
                  mavlink.FAILURE_UNIT_SYSTEM_MOTOR, kind, instance)
    assert ack.result == ACCEPTED


@contextmanager
def hex_in_hover(tmp_path, *params: str):
    """A hexarotor at 5x with SYS_FAILURE_EN 1 and ``params`` (each NAME=VALUE) taken off to
    HOVER_M: (the vehicle, its GCS link, its system id)."""
    args = [arg for p in ("SYS_FAILURE_EN=1", *params) for arg in ("--param", p)]
    with running_vehicle(tmp_path, "--world", "empty", "--airframe", "hex", "--speed", "5",
                         *args) as vehicle:
        gcs = vehicle.gcs()
        wait_heartbeat(gcs)
        take_off(gcs, vehicle.system_id)
        yield vehicle, gcs, vehicle.system_id


def test_a_hexarotor_loses_a_motor_holds_its_altitude_and_lands(tmp_path):
    """Motor 1 OFF in hover: its dead ESC is reported (STATUSTEXT, SYS_STATUS's MOTOR_OUTPUTS
    health), CA_FAILURE_MODE 1 removes it and its opposite, motor 4, from the allocation and
    stops both (their outputs at the disarmed 900 µs); on the other four the hexarotor holds
    its altitude within 0.3 m and lands; OK gives all six back."""
    with hex_in_hover(tmp_path, "CA_FAILURE_MODE=1", "MC_AIRMODE=1") as (vehicle, gcs, sid):
        assert command(gcs, sid, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                       mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS, 50_000).result == ACCEPTED
        inject_motor(gcs, sid, mavlink.FAILURE_TYPE_OFF, 1)
        texts_until(gcs, "ESC1 offline", 5.0)
        texts_until(gcs, "Failsafe: motor failure", 5.0)  # COM_ACT_FAIL_ACT 0: a warning
        held = altitudes(gcs, 8.0)
        assert min(held) > HOVER_M - 0.3 and max(held) < HOVER_M + 0.3, held
        pwm = outputs_us(gcs)
        assert pwm[0] == pwm[3] == 900 and min(pwm[i] for i in (1, 2, 4, 5)) > 1500, pwm
        sys_status = recv_until(gcs, lambda m: True, 5.0, types="SYS_STATUS")
        motors = mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        assert not sys_status.onboard_control_sensors_health & motors

        inject_motor(gcs, sid, mavlink.FAILURE_TYPE_OK, 1)
        back = recv_until(gcs, lambda m: min(m.actuator[:6]) > 1400, 5.0,
                          types="ACTUATOR_OUTPUT_STATUS")
        assert back is not None, "the motors did not come back"
        inject_motor(gcs, sid, mavlink.FAILURE_TYPE_OFF, 1)  # and once more, then land
        texts_until(gcs, "ESC1 offline", 5.0)
        land(gcs, sid)
        gcs.close()
        assert vehicle.alive()


def test_com_act_fail_act_lands_the_hexarotor_by_itself(tmp_path):
    """COM_ACT_FAIL_ACT 2: the motor failure switches the vehicle to LAND, which lands it on
    the four motors left and disarms it."""
    with hex_in_hover(tmp_path, "CA_FAILURE_MODE=1", "COM_ACT_FAIL_ACT=2") as (vehicle, gcs,
                                                                              sid):
        inject_motor(gcs, sid, mavlink.FAILURE_TYPE_OFF, 2)
        texts_until(gcs, "Failsafe: motor failure, landing", 5.0)
        down = recv_until(gcs, lambda m: m.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND,
                          30.0, types="EXTENDED_SYS_STATE")
        assert down is not None, "did not land"
        disarmed = recv_until(gcs, lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
                              10.0, types="HEARTBEAT")
        assert disarmed is not None, "did not disarm"
        assert disarmed.system_status == mavlink.MAV_STATE_STANDBY  # EMERGENCY after a crash
        gcs.close()
        assert vehicle.alive()


def test_the_quad_does_not_survive_a_motor(tmp_path):
    """The same failure on the quad, with the same handling: a quad-X without a motor and its
    opposite has two rotors turning the same way left; it falls and crashes."""
    with running_vehicle(tmp_path, "--world", "empty", "--speed", "5",
                         "--param", "SYS_FAILURE_EN=1", "--param", "CA_FAILURE_MODE=1",
                         "--param", "MC_AIRMODE=1") as vehicle:
        gcs = vehicle.gcs()
        wait_heartbeat(gcs)
        sid = vehicle.system_id
        take_off(gcs, sid)
        inject_motor(gcs, sid, mavlink.FAILURE_TYPE_OFF, 1)
        texts_until(gcs, "CRASH", 15.0)
        gcs.close()
        assert vehicle.alive()


def test_fd_act_en_passes_the_healthy_motors_and_fails_a_stopped_one(tmp_path):
    """FD_ACT_EN 1 at PX4's MOTFAIL_C2T, MOTFAIL_OFF and MOTFAIL_TIME defaults: hovering, every
    ESC's current fits its command (the simulated ESCs report as PX4 SITL's meet that slope),
    so no motor is failed; a motor stopped unseen (WRONG: its ESC still reports) draws
    nothing, and the check reports its undercurrent, and only its."""
    with hex_in_hover(tmp_path, "FD_ACT_EN=1", "MC_AIRMODE=1") as (vehicle, gcs, sid):
        hover: list[str] = []
        recv_until(gcs, lambda m: hover.append(m.text), 3.0, types="STATUSTEXT")  # 15 s
        assert not [t for t in hover if "Motor failure" in t], hover
        inject_motor(gcs, sid, mavlink.FAILURE_TYPE_WRONG, 1)
        seen = texts_until(gcs, "Motor failure: Motor 1 undercurrent detected", 5.0)
        assert not [t for t in seen if t.startswith("Motor failure: Motor")
                    and not t.startswith("Motor failure: Motor 1 ")], seen
        land(gcs, sid)
        gcs.close()
        assert vehicle.alive()
