"""The PX4 behaviours a pymavlink script meets, against the real vehicle process in the empty world:
home, GPS failure, flight termination, the preflight auto-disarm, unknown parameters, forwarded
STATUSTEXTs, PROTOCOL_VERSION and single frame messages after a rate request (issue H)."""

from __future__ import annotations

import math
import os
import time

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from flightstack.core import modes  # noqa: E402
from flightstack.core.codec import ProtocolVersionMessage  # noqa: E402
from tests.vehicle_process import (  # noqa: E402
    command,
    recv_until,
    running_vehicle,
    wait_heartbeat,
)

ACCEPTED, DENIED = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED


def take_off(gcs, system_id: int, altitude_m: float) -> None:
    """Arm, NAV_TAKEOFF (NaN altitude: MIS_TAKEOFF_ALT set first) and wait for the altitude."""
    gcs.mav.param_set_send(system_id, 1, b"MIS_TAKEOFF_ALT", altitude_m,
                           mavlink.MAV_PARAM_TYPE_REAL32)
    assert command(gcs, system_id, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED
    ack = command(gcs, system_id, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan,
                  math.nan, math.nan)
    assert ack.result == ACCEPTED
    up = recv_until(gcs, lambda m: -m.z > altitude_m - 0.3, 30.0, types="LOCAL_POSITION_NED")
    assert up is not None, "did not climb"


def mode_of(gcs) -> tuple[int, int]:
    """The mode of the next HEARTBEAT from the autopilot."""
    return modes.mode_from_custom(wait_heartbeat(gcs, 5.0).custom_mode)


def test_set_home_gps_failure_lands_and_termination_falls(tmp_path):
    """DO_SET_HOME moves HOME_POSITION and sets its heading (the vehicle's, or param4); a GPS
    failure (SYS_FAILURE_EN=1) clears the fix and lands the vehicle from LOITER;
    DO_FLIGHTTERMINATION stops the motors in the air."""
    with running_vehicle(tmp_path, "--world", "empty", "--speed", "6", "--param",
                         "SYS_FAILURE_EN=1") as vehicle:
        gcs = vehicle.gcs()
        wait_heartbeat(gcs)
        sid = vehicle.system_id
        take_off(gcs, sid, 4.0)
        ack = command(gcs, sid, mavlink.MAV_CMD_DO_SET_HOME, 1, 0, 0, 0, 0, 0, 0)
        assert ack.result == ACCEPTED
        here = recv_until(gcs, lambda m: True, 5.0, types="LOCAL_POSITION_NED")
        assert command(gcs, sid, mavlink.MAV_CMD_REQUEST_MESSAGE,
                       mavlink.MAVLINK_MSG_ID_HOME_POSITION).result == ACCEPTED
        home = recv_until(gcs, lambda m: True, 5.0, types="HOME_POSITION")
        assert abs(home.z - here.z) < 0.3 and abs(home.x - here.x) < 0.3, (home, here)
        w, _, _, z = home.q
        attitude = recv_until(gcs, lambda m: True, 5.0, types="ATTITUDE")
        assert abs(math.remainder(2 * math.atan2(z, w) - attitude.yaw, 2 * math.pi)) < 0.1
        assert command(gcs, sid, mavlink.MAV_CMD_DO_SET_HOME, 1, 0, 0, 90).result == ACCEPTED
        assert command(gcs, sid, mavlink.MAV_CMD_REQUEST_MESSAGE,
                       mavlink.MAVLINK_MSG_ID_HOME_POSITION).result == ACCEPTED
        w, _, _, z = recv_until(gcs, lambda m: True, 5.0, types="HOME_POSITION").q
        assert abs(math.degrees(2 * math.atan2(z, w)) - 90.0) < 0.5  # param4: home's heading

        ack = command(gcs, sid, mavlink.MAV_CMD_INJECT_FAILURE, 4, 1, 0)  # GPS off
        assert ack.result == ACCEPTED
        lost = recv_until(gcs, lambda m: m.fix_type == 0, 5.0, types="GPS_RAW_INT")
        assert lost is not None, "GPS_RAW_INT still reports a fix"
        assert recv_until(gcs, lambda m: modes.mode_from_custom(m.custom_mode) == modes.LAND,
                          5.0, types="HEARTBEAT") is not None, "no LAND after the GPS loss"
        down = recv_until(gcs, lambda m: m.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND,
                          30.0, types="EXTENDED_SYS_STATE")
        assert down is not None, "did not land"
        ack = command(gcs, sid, mavlink.MAV_CMD_INJECT_FAILURE, 4, 0, 0)  # GPS ok
        assert ack.result == ACCEPTED
        recv_until(gcs, lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 10.0,
                   types="HEARTBEAT")
        ack = command(gcs, sid, mavlink.MAV_CMD_DO_SET_MODE, 1, modes.MAIN_AUTO, modes.SUB_LOITER)
        assert ack.result == ACCEPTED  # out of LAND, where arming is refused

        take_off(gcs, sid, 5.0)
        ack = command(gcs, sid, mavlink.MAV_CMD_DO_FLIGHTTERMINATION, 1)
        assert ack.result == ACCEPTED
        fell = recv_until(gcs, lambda m: -m.z < 0.5, 15.0, types="LOCAL_POSITION_NED")
        assert fell is not None, "the vehicle did not fall after termination"
        gcs.close()


def test_armed_on_the_ground_disarms_and_unknown_parameters_get_px4s_answer(tmp_path):
    """Armed without taking off, the vehicle disarms after COM_DISARM_PRFLT (3 s here); a read of
    an unknown parameter is answered with PX4's STATUSTEXT, not silence."""
    with running_vehicle(tmp_path, "--world", "empty", "--speed", "4", "--param",
                         "COM_DISARM_PRFLT=3") as vehicle:
        gcs = vehicle.gcs()
        wait_heartbeat(gcs)
        sid = vehicle.system_id
        assert command(gcs, sid, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED
        armed_at = time.monotonic()
        disarmed = recv_until(gcs, lambda m: m.get_srcComponent() == 1
                              and not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
                              10.0, types="HEARTBEAT")
        assert disarmed is not None, "still armed on the ground"
        # 3 s simulated at 4x real time is 0.75 s of wall time
        assert time.monotonic() - armed_at > 0.6, "disarmed before COM_DISARM_PRFLT"

        gcs.mav.param_request_read_send(sid, 1, b"NO_SUCH_PARAM", -1)
        text = recv_until(gcs, lambda m: "unknown param" in m.text, 5.0, types="STATUSTEXT")
        assert text is not None and text.text == "[pm] unknown param: NO_SUCH_PARAM"
        gcs.close()


def test_statustext_is_forwarded_and_frame_messages_are_never_doubled(tmp_path):
    """A companion's STATUSTEXT on the API link reaches the GCS link unchanged, once the GCS has
    been heard (PX4 forwards to a link only what someone heard there can take,
    tests/process/test_payload_link.py); after a rate
    request for HIGHRES_IMU on the API link each step still carries one; REQUEST_PROTOCOL_VERSION
    is answered with PROTOCOL_VERSION (300)."""
    with running_vehicle(tmp_path, "--world", "empty", "--speed", "2") as vehicle:
        gcs, api = vehicle.gcs(), vehicle.api()
        wait_heartbeat(gcs)
        wait_heartbeat(api)
        sid = vehicle.system_id
        assert command(gcs, sid, mavlink.MAV_CMD_REQUEST_MESSAGE,  # answered: the GCS is heard
                       mavlink.MAVLINK_MSG_ID_HOME_POSITION).result == ACCEPTED
        api.mav.statustext_send(mavlink.MAV_SEVERITY_INFO, b"companion says hello")
        seen = recv_until(gcs, lambda m: m.text == "companion says hello", 5.0,
                          types="STATUSTEXT")
        assert seen is not None and seen.get_srcComponent() == 195, "not forwarded as sent"

        ack = command(api, sid, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                      mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, 50_000)
        assert ack.result == ACCEPTED
        stamps = []
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline:
            msg = api.recv_match(type="HIGHRES_IMU", blocking=True, timeout=0.5)
            if msg is not None:
                stamps.append(msg.time_usec)
        assert len(stamps) > 20 and len(stamps) == len(set(stamps)), "HIGHRES_IMU doubled"

        # pymavlink 2.4.50 has no PROTOCOL_VERSION: it reports the frame as unknown by its id.
        api.mav.command_long_send(sid, 1, mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION, 0, 1,
                                  0, 0, 0, 0, 0, 0)
        answers = {"COMMAND_ACK": None, f"UNKNOWN_{ProtocolVersionMessage.id}": None}
        deadline = time.monotonic() + 3.0
        while None in answers.values() and time.monotonic() < deadline:
            msg = api.recv_match(type=list(answers), blocking=True, timeout=0.5)
            if msg is not None:
                answers[msg.get_type()] = msg
        assert answers["COMMAND_ACK"].result == ACCEPTED
        assert None not in answers.values(), "no PROTOCOL_VERSION"
        gcs.close()
        api.close()


def test_offboard_position_setpoints_start_offboard_and_their_loss_lands(tmp_path):
    """OFFBOARD is refused without a setpoint stream and accepted with position setpoints
    (SET_POSITION_TARGET_LOCAL_NED), which move the vehicle; when they stop, the offboard-loss
    failsafe lands it, as for motor commands."""
    with running_vehicle(tmp_path, "--world", "empty", "--speed", "2") as vehicle:
        gcs = vehicle.gcs()
        wait_heartbeat(gcs)
        sid = vehicle.system_id
        take_off(gcs, sid, 4.0)
        offboard = (1, modes.MAIN_OFFBOARD, 0)
        assert command(gcs, sid, mavlink.MAV_CMD_DO_SET_MODE, *offboard).result == (
            mavlink.MAV_RESULT_TEMPORARILY_REJECTED)
        position_only = 0b0000_1111_1111_1000  # position; no velocity, acceleration, yaw rate

        def setpoint():
            gcs.mav.set_position_target_local_ned_send(
                0, sid, 1, mavlink.MAV_FRAME_LOCAL_NED, position_only, 3.0, 2.0, -4.0,
                0, 0, 0, 0, 0, 0, 0.0, 0.0)

        for _ in range(5):
            setpoint()
            time.sleep(0.05)
        assert command(gcs, sid, mavlink.MAV_CMD_DO_SET_MODE, *offboard).result == ACCEPTED
        deadline = time.monotonic() + 20.0
        there = None
        while time.monotonic() < deadline and there is None:
            setpoint()
            msg = gcs.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.1)
            if msg is not None and math.dist((msg.x, msg.y, msg.z), (3.0, 2.0, -4.0)) < 0.3:
                there = msg
        assert there is not None, "the position setpoint was not reached"
        lost_at = time.monotonic()
        landing = recv_until(gcs, lambda m: modes.mode_from_custom(m.custom_mode) == modes.LAND,
                             5.0, types="HEARTBEAT")
        assert landing is not None, "no LAND after the setpoints stopped"
        assert time.monotonic() - lost_at > 0.3, "LAND before COM_OF_LOSS_T"
        gcs.close()


def test_mavproxy_takeoff_the_return_cone_and_a_return_on_the_ground(tmp_path):
    """MAVProxy's ``takeoff 2`` (latitude and longitude 0, 0; 2 m above sea level) climbs to
    MIS_TAKEOFF_ALT, saying so as PX4; a return 2.5 m above home stays low inside PX4's return
    cone and lands; a return on the ground is accepted and stays landed; NAV_WAYPOINT as a
    command is UNSUPPORTED, as PX4's commander answers it."""
    with running_vehicle(tmp_path, "--world", "empty", "--speed", "6") as vehicle:
        gcs = vehicle.gcs()
        wait_heartbeat(gcs)
        sid = vehicle.system_id
        assert command(gcs, sid, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED
        ack = command(gcs, sid, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2)
        assert ack.result == ACCEPTED
        said = recv_until(gcs, lambda m: "minimum takeoff altitude" in m.text, 5.0,
                          types="STATUSTEXT")
        assert said is not None and "2.50 m" in said.text, said
        up = recv_until(gcs, lambda m: -m.z > 2.3, 20.0, types="LOCAL_POSITION_NED")
        assert up is not None and abs(up.x) < 0.5 and abs(up.y) < 0.5, up  # straight up
        assert command(gcs, sid, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == ACCEPTED
        highest, landed = 0.0, None
        deadline = time.monotonic() + 20.0
        while landed is None and time.monotonic() < deadline:
            msg = gcs.recv_match(type=["LOCAL_POSITION_NED", "HEARTBEAT"], blocking=True,
                                 timeout=0.5)
            if msg is None:
                continue
            if msg.get_type() == "LOCAL_POSITION_NED":
                highest = max(highest, -msg.z)
            elif msg.get_srcComponent() == 1 and not msg.base_mode & (
                    mavlink.MAV_MODE_FLAG_SAFETY_ARMED):
                landed = msg
        assert landed is not None, "the return did not land and disarm"
        assert highest < 3.0, highest  # RTL_RETURN_ALT is 60 m: the cone kept it low

        assert command(gcs, sid, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == ACCEPTED
        assert mode_of(gcs) == modes.RTL
        ground = recv_until(gcs, lambda m: True, 5.0, types="LOCAL_POSITION_NED")
        assert -ground.z < 0.2, ground
        ack = command(gcs, sid, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, 47.4, 8.5, 10)
        assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED
        gcs.close()
        assert vehicle.alive()
