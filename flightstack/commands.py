"""The MAV_CMDs the vehicle accepts, from COMMAND_LONG or COMMAND_INT (docs/design.md §2).

Each handler takes the server, the link the command came on, its seven params and the frame of
its position, does what PX4 does with it and returns '' (ACCEPTED) or the reason it is refused
(DENIED). A command with no handler is answered UNSUPPORTED. Positions arrive as PX4 reads them:
params 5 and 6 latitude and longitude in degrees (COMMAND_INT's x and y in 1e-7 degrees), param 7
the altitude in the command's frame (AMSL for COMMAND_LONG); NaN leaves a coordinate as it is.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from flightstack import offboard
from flightstack.core import codec, modes
from flightstack.core.codec import ProtocolVersionMessage, mavlink
from flightstack.core.layout import STATE

FORCE_DISARM = 21196.0
"""param2 of COMPONENT_ARM_DISARM that disarms in the air (PX4's and MAVLink's magic)."""
ORBIT_DEFAULT_RADIUS_M = 10.0
"""DO_ORBIT radius when param1 is NaN."""
ORBIT_DEFAULT_SPEED_M_S = 1.0
"""DO_ORBIT tangential speed when param2 is NaN."""
MOTOR_TEST_THROTTLE_PERCENT = 0
"""DO_MOTOR_TEST param2: the throttle is a percentage."""


MAX_DISTANCE_M = 100_000.0
"""Farthest a commanded position may lie from the origin (and the altitude from 0)."""


def command_position(server, p: list[float], frame: int) -> np.ndarray:
    """Local NED of a command's latitude, longitude and altitude (NaN where unset);
    ValueError for a latitude, longitude or altitude out of range or too far away."""
    lat, lon, alt = p[4], p[5], p[6]
    if not (math.isnan(lat) or -90.0 <= lat <= 90.0) or not (
            math.isnan(lon) or -180.0 <= lon <= 180.0) or math.isinf(alt):
        raise ValueError(f"position out of range (lat {lat:g}, lon {lon:g}, alt {alt:g})")
    target = offboard.local_from_global(p[4:7], frame, server.config.home,
                                        server.home_altitude_amsl_m())
    if np.any(np.abs(np.nan_to_num(target)) > MAX_DISTANCE_M):
        raise ValueError(f"position more than {MAX_DISTANCE_M:g} m away")
    return target


def _arm(server, link, p, frame) -> str:
    if p[0] not in (0.0, 1.0):
        server.rejects.add("bad_command")
        return f"Arm command param1 must be 0 or 1, got {p[0]}"
    return server.autopilot.request_arm(p[0] == 1.0, p[1] == FORCE_DISARM, server.t_s,
                                        server.vehicle)


def _set_mode(server, link, p, frame) -> str:
    if not math.isfinite(p[0]) or not 0 <= p[0] <= 255:
        server.rejects.add("bad_command")
        return "DO_SET_MODE needs a base mode"
    base = int(p[0])
    if base & modes.MODE_FLAG_CUSTOM:
        if not math.isfinite(p[1]):
            server.rejects.add("bad_command")
            return "DO_SET_MODE needs a PX4 custom mode"
        mode = modes.mode_from_request(int(p[1]), int(p[2]) if math.isfinite(p[2]) else 0)
    else:
        mode = modes.mode_from_base(base)
        if mode is None:
            server.rejects.add("bad_command")
            return f"DO_SET_MODE base mode {base} names no mode (AUTO, MANUAL_INPUT or custom)"
    return server.autopilot.request_mode(mode, server.t_s, server.vehicle)


def _takeoff(server, link, p, frame) -> str:
    altitude_m = -command_position(server, p, frame)[2]
    return server.autopilot.request_takeoff(altitude_m, server.vehicle)


def _land(server, link, p, frame) -> str:
    return server.autopilot.request_land(server.vehicle)


def _return(server, link, p, frame) -> str:
    return server.autopilot.request_return(server.vehicle)


def _reposition(server, link, p, frame) -> str:
    target = command_position(server, p, frame)
    return server.autopilot.request_reposition(target, p[0], codec.yaw_param_rad(p[3]),
                                               server.vehicle)


def _orbit(server, link, p, frame) -> str:
    given = command_position(server, p, frame)
    centre = np.where(np.isnan(given), server.vehicle.x[STATE.p_ned], given)
    radius = p[0] if math.isfinite(p[0]) else ORBIT_DEFAULT_RADIUS_M
    speed = abs(p[1]) if math.isfinite(p[1]) else ORBIT_DEFAULT_SPEED_M_S
    return server.autopilot.request_orbit((float(centre[0]), float(centre[1])), radius, speed,
                                          float(centre[2]), server.vehicle)


def _change_speed(server, link, p, frame) -> str:
    return server.autopilot.change_speed(p[1])


def _set_home(server, link, p, frame) -> str:
    ap = server.autopilot
    if p[0] == 1.0:
        home = server.vehicle.x[STATE.p_ned]
    else:
        home = command_position(server, p, frame)
        if np.any(np.isnan(home)):
            return "DO_SET_HOME needs latitude, longitude and altitude (or param1 = 1)"
    ap.home_ned_m = np.array(home, dtype=np.float64)
    ap.events.say(6, f"Home set to n={home[0]:.2f} e={home[1]:.2f} d={home[2]:.2f}")
    return ""


def _motor_test(server, link, p, frame) -> str:
    if p[1] != MOTOR_TEST_THROTTLE_PERCENT or not all(math.isfinite(v) for v in p[0:4]):
        return "Motor test needs motor, throttle type 0 (percent), throttle and timeout"
    return server.autopilot.request_motor_test(int(p[0]), codec.fraction_from_percent(p[2]),
                                               p[3], server.t_s, server.vehicle)


def _terminate(server, link, p, frame) -> str:
    if p[0] > 0.5:
        server.autopilot.terminate()
    return ""


def _inject_failure(server, link, p, frame) -> str:
    if not all(math.isfinite(v) for v in p[0:3]):
        return "INJECT_FAILURE needs unit, type and instance"
    return server.autopilot.inject_failure(int(p[0]), int(p[1]), int(p[2]))


def _reset(server, link, p, frame) -> str:
    return server.reset_command(p)


def _set_interval(server, link, p, frame) -> str:
    return server.set_interval(link, p[0], p[1])


def _request_message(server, link, p, frame) -> str:
    return server.request_message(link, p[0])


def _request_capabilities(server, link, p, frame) -> str:
    return server.request_message(link, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)


def _request_protocol_version(server, link, p, frame) -> str:
    return server.request_message(link, ProtocolVersionMessage.id)


def _mission_start(server, link, p, frame) -> str:
    ap = server.autopilot
    if math.isfinite(p[0]) and p[0] > 0:
        reason = ap.set_current_item(int(p[0]), server.vehicle)
        if reason:
            return reason
    return ap.request_mode(modes.MISSION, server.t_s, server.vehicle)


def _set_mission_current(server, link, p, frame) -> str:
    if not math.isfinite(p[0]):
        return "DO_SET_MISSION_CURRENT needs an item number"
    return server.autopilot.set_current_item(int(p[0]), server.vehicle)


HANDLERS: dict[int, Callable[..., str]] = {
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM: _arm,
    mavlink.MAV_CMD_DO_SET_MODE: _set_mode,
    mavlink.MAV_CMD_NAV_TAKEOFF: _takeoff,
    mavlink.MAV_CMD_NAV_LAND: _land,
    mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: _return,
    mavlink.MAV_CMD_DO_REPOSITION: _reposition,
    mavlink.MAV_CMD_DO_ORBIT: _orbit,
    mavlink.MAV_CMD_DO_CHANGE_SPEED: _change_speed,
    mavlink.MAV_CMD_DO_SET_HOME: _set_home,
    mavlink.MAV_CMD_DO_MOTOR_TEST: _motor_test,
    mavlink.MAV_CMD_DO_FLIGHTTERMINATION: _terminate,
    mavlink.MAV_CMD_INJECT_FAILURE: _inject_failure,
    mavlink.MAV_CMD_MISSION_START: _mission_start,
    mavlink.MAV_CMD_DO_SET_MISSION_CURRENT: _set_mission_current,
    codec.MAV_CMD_RESET: _reset,
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: _set_interval,
    mavlink.MAV_CMD_REQUEST_MESSAGE: _request_message,
    mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _request_capabilities,
    mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION: _request_protocol_version,
}
"""MAV_CMD id -> handler(server, link, params, frame) -> '' or the reason it is refused."""
