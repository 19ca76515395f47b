"""Streams on request (issue M): the ground truth (HIL_STATE_QUATERNION), the IMU in PX4's
scaled and raw forms, the actuator outputs and the other streams PX4 SITL serves (VFR_HUD,
ALTITUDE, the position and attitude targets, the barometer, the origin, the estimator's status,
vibration, the orbit), served on both links at the rate asked in simulated time, and a changed
parameter broadcast on every link, against the real vehicle process."""

from __future__ import annotations

import math
import os
import statistics
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from flightstack.core import codec, modes  # noqa: E402
from flightstack.core.params import GRAVITY_M_S2  # noqa: E402
from tests.vehicle_process import (  # noqa: E402
    command,
    recv_until,
    running_vehicle,
    wait_heartbeat,
)

ACCEPTED, DENIED = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED
ALWAYS = ("VFR_HUD", "ALTITUDE", "SCALED_PRESSURE", "GPS_GLOBAL_ORIGIN", "ESTIMATOR_STATUS",
          "VIBRATION")
"""PX4's streams the vehicle serves whenever asked."""
TARGETS = ("POSITION_TARGET_LOCAL_NED", "POSITION_TARGET_GLOBAL_INT", "ATTITUDE_TARGET",
           "ORBIT_EXECUTION_STATUS")
"""PX4's streams the vehicle serves only while the built-in controller flies their setpoint
(the orbit's: while it orbits)."""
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


def take_off_to_hold(gcs, system_id: int) -> None:
    """Arm, NAV_TAKEOFF to MIS_TAKEOFF_ALT = 3 m, and wait for the hold that follows."""
    gcs.mav.param_set_send(system_id, 1, b"MIS_TAKEOFF_ALT", 3.0,
                           mavlink.MAV_PARAM_TYPE_REAL32)
    assert command(gcs, system_id, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED
    assert command(gcs, system_id, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan,
                   math.nan, math.nan).result == ACCEPTED
    held = recv_until(gcs, lambda m: modes.mode_from_custom(m.custom_mode) == modes.LOITER,
                      30.0, types="HEARTBEAT")
    assert held is not None, "no hold after the takeoff"


def request(link, system_id: int, name: str):
    """REQUEST_MESSAGE of one message on a link: (its COMMAND_ACK, the message; None for
    what did not come within 5 s). Sent again each 1.25 s without an ACK, as MAVSDK resends
    a command (a busy test's socket may have dropped a datagram)."""
    ack = msg = None
    deadline = time.monotonic() + 5.0
    resend_s = time.monotonic()
    while (ack is None or (ack.result == ACCEPTED and msg is None)) and (
            time.monotonic() < deadline):
        if ack is None and time.monotonic() >= resend_s:
            link.mav.send(codec.command_long(system_id, mavlink.MAV_CMD_REQUEST_MESSAGE,
                                             (getattr(mavlink, f"MAVLINK_MSG_ID_{name}"),), 0))
            resend_s = time.monotonic() + 1.25
        got = link.recv_match(type=[name, "COMMAND_ACK"], blocking=True, timeout=0.5)
        if got is None:
            continue
        if got.get_type() == name:
            msg = got
        elif got.command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            ack = got
    return ack, msg


def test_px4s_other_streams_on_request_on_both_links_and_the_hold_target(tmp_path):
    """On both links: each of ALWAYS answers REQUEST_MESSAGE with ACCEPTED and itself and
    streams at the interval asked; before takeoff the targets are DENIED (PX4's answer when its
    stream has nothing to send). After a takeoff to 3 m the targets stream unasked on both
    links, and the vehicle holds where it took off: POSITION_TARGET_LOCAL_NED is that hold
    point (x, y of the takeoff within 1 mm, z -3, only the heading rate unset),
    POSITION_TARGET_GLOBAL_INT streams the same centre in degrees about GPS_GLOBAL_ORIGIN, and
    ATTITUDE_TARGET, VFR_HUD and ALTITUDE say a level hover there. A DO_ORBIT about where it
    is then gives ORBIT_EXECUTION_STATUS of that circle, and no global target (the orbit flies
    no horizontal position)."""
    with running_vehicle(tmp_path, "--world", "empty", "--speed", "3") as vehicle:
        gcs, api = vehicle.gcs(), vehicle.api()
        wait_heartbeat(gcs)
        wait_heartbeat(api)
        sid = vehicle.system_id
        for link in (gcs, api):
            for name in ALWAYS:
                ack, msg = request(link, sid, name)
                assert ack is not None and ack.result == ACCEPTED and msg is not None, name
            for name in TARGETS:
                ack, msg = request(link, sid, name)
                assert ack is not None and ack.result == DENIED and msg is None, name
            ack = command(link, sid, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                          mavlink.MAVLINK_MSG_ID_ALTITUDE, 200_000)
            assert ack.result == ACCEPTED
            stamps = [1e-6 * m.time_usec for m in collect(link, "ALTITUDE", 4)]
            gaps = [b - a for a, b in zip(stamps[1:], stamps[2:], strict=False)]  # 1st: phase
            assert len(stamps) == 4 and all(abs(g - 0.2) < 0.026 for g in gaps), stamps
        landed = request(gcs, sid, "VFR_HUD")[1]
        assert math.isnan(landed.airspeed) and landed.throttle == 0
        origin = request(gcs, sid, "GPS_GLOBAL_ORIGIN")[1]
        start = recv_until(gcs, lambda m: True, 5.0, types="LOCAL_POSITION_NED")

        take_off_to_hold(gcs, sid)
        for link in (gcs, api):  # streamed unasked while flown, as PX4's NORMAL/ONBOARD sets
            for name in ("POSITION_TARGET_GLOBAL_INT", "POSITION_TARGET_LOCAL_NED",
                         "ATTITUDE_TARGET"):
                assert recv_until(link, lambda m: True, 5.0, types=name) is not None, name
        ack, local = request(api, sid, "POSITION_TARGET_LOCAL_NED")
        assert ack.result == ACCEPTED and local is not None
        assert local.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED
        assert (local.x, local.y, local.z) == pytest.approx((start.x, start.y, -3.0), abs=1e-3)
        assert local.type_mask == mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
        assert math.isfinite(local.yaw) and math.isnan(local.yaw_rate)
        ack = command(gcs, sid, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                      mavlink.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT, 200_000)
        assert ack.result == ACCEPTED
        centres = {(m.lat_int, m.lon_int, m.alt) for m in collect(
            gcs, "POSITION_TARGET_GLOBAL_INT", 5)}
        assert len(centres) == 1, centres  # the Hold centre does not move
        lat_int, lon_int, alt = centres.pop()
        lat, lon, _ = codec.geodetic_from_ned((local.x, local.y, local.z), origin.latitude * 1e-7,
                                              origin.longitude * 1e-7, origin.altitude * 1e-3)
        assert abs(lat_int - lat * 1e7) <= 1 and abs(lon_int - lon * 1e7) <= 1
        assert alt == origin.altitude * 1e-3 + 3.0
        attitude = request(gcs, sid, "ATTITUDE_TARGET")[1]
        assert math.isclose(math.hypot(*attitude.q), 1.0, abs_tol=1e-5)
        assert abs(attitude.q[0]) > 0.999 and 0.3 < attitude.thrust < 0.8  # level hover
        position = recv_until(gcs, lambda m: True, 5.0, types="GLOBAL_POSITION_INT")
        hud = request(gcs, sid, "VFR_HUD")[1]
        assert 20 < hud.throttle < 90 and abs(hud.alt - position.alt * 1e-3) < 0.2
        assert abs(hud.heading - position.hdg * 1e-2) <= 1 and hud.groundspeed < 0.3
        altitude = request(api, sid, "ALTITUDE")[1]
        assert abs(altitude.altitude_local - 3.0) < 0.2
        assert abs(altitude.altitude_relative - 3.0) < 0.2
        assert abs(altitude.bottom_clearance - 3.0) < 0.2  # the empty world's ground below
        assert command(gcs, sid, mavlink.MAV_CMD_DO_ORBIT, -5.0, 1.0, math.nan, math.nan,
                       math.nan, math.nan, math.nan).result == ACCEPTED
        ack, orbit = request(api, sid, "ORBIT_EXECUTION_STATUS")
        assert ack.result == ACCEPTED and orbit is not None
        assert (orbit.radius, orbit.frame) == (-5.0, mavlink.MAV_FRAME_GLOBAL)
        assert abs(orbit.x - position.lat) <= 30 and abs(orbit.y - position.lon) <= 30
        assert abs(orbit.z - position.alt * 1e-3) < 0.2
        circling = recv_until(gcs, lambda m: math.hypot(m.vx, m.vy) > 0.5, 20.0,
                              types="LOCAL_POSITION_NED")
        assert circling is not None, "not orbiting"
        assert request(api, sid, "POSITION_TARGET_GLOBAL_INT")[0].result == DENIED
        gcs.close()
        api.close()


def test_the_onboard_link_refuses_them_and_the_gcs_link_serves_them(tmp_path):
    """With the API link in ``onboard`` mode (onboard sensors only), SET_MESSAGE_INTERVAL and
    REQUEST_MESSAGE of the position targets and of PX4's other streams are DENIED there, and
    none arrives; the GCS link of the same vehicle serves them."""
    with running_vehicle(tmp_path, "--world", "empty", "--speed", "3",
                         "--api-link", "onboard") as vehicle:
        gcs, api = vehicle.gcs(), vehicle.api()
        wait_heartbeat(gcs)
        wait_heartbeat(api)
        sid = vehicle.system_id
        for name in TARGETS + ALWAYS:
            msg_id = getattr(mavlink, f"MAVLINK_MSG_ID_{name}")
            ack = command(api, sid, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 100_000)
            assert ack.result == DENIED, name
            ack, msg = request(api, sid, name)
            assert ack.result == DENIED and msg is None, name
        ack, origin = request(gcs, sid, "GPS_GLOBAL_ORIGIN")
        assert ack.result == ACCEPTED and origin.altitude == 488_000
        gcs.close()
        api.close()


def attitude_gaps(link, count: int) -> tuple[list[int], list[float]]:
    """Between the next count ATTITUDE_QUATERNIONs of the link: the steps of their
    time_boot_ms, and the wall seconds between their arrivals (pymavlink's receive time)."""
    got = collect(link, "ATTITUDE_QUATERNION", count)
    assert len(got) == count, len(got)
    pairs = list(zip(got, got[1:], strict=False))
    return ([b.time_boot_ms - a.time_boot_ms for a, b in pairs],
            [b._timestamp - a._timestamp for a, b in pairs])


def test_the_api_link_sends_the_attitude_at_50_hz_while_the_built_in_controller_flies(
        tmp_path):
    """PX4's onboard link streams ATTITUDE_QUATERNION at 50 Hz, and clients time their waits
    by its stamps (PX4's MAVSDK suite sleeps 20 ms of autopilot time per pass of its stick
    loops). On the ground the API link's attitude is the frame's, every 50 ms; once the
    built-in controller flies (the hold after a takeoff) it also goes out after every other
    100 Hz slice, so no step between stamps exceeds 20 ms, and the frame's own still ends each
    period. The slices are paced in wall time: at 3x the attitudes arrive 3.3 to 6.7 ms
    apart, not in a burst with each frame (paced: a median gap of 6.7 ms; in a burst, about
    1 ms)."""
    with running_vehicle(tmp_path, "--world", "empty", "--speed", "3") as vehicle:
        gcs, api = vehicle.gcs(), vehicle.api()
        wait_heartbeat(gcs)
        wait_heartbeat(api)
        sid = vehicle.system_id
        assert set(attitude_gaps(api, 10)[0]) == {50}
        take_off_to_hold(gcs, sid)
        while api.recv_match(blocking=False) is not None:
            pass  # what queued during the takeoff: the arrivals below are the vehicle's
        gaps, arrivals = attitude_gaps(api, 31)
        assert set(gaps) == {10, 20} and gaps.count(10) == 10, gaps
        assert statistics.median(arrivals) > 0.003, sorted(arrivals)
        gcs.close()
        api.close()
