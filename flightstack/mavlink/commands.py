"""The MAV_CMDs the vehicle accepts, from COMMAND_LONG or COMMAND_INT (docs/design.md §2).

Each handler takes a ``CommandContext`` (what a command may read: the vehicle's state, the
origin and home; and the requests it may make: of the commander, ``FlightRequests``, and of
the vehicle process, an episode reset and the command's link's streams), the command's seven
params and the frame of its position. It does what PX4 does with it and returns '' (ACCEPTED)
or the reason it is refused (DENIED); params no request can take raise ``BadCommand``. A
refused arming, disarming or mode change is answered TEMPORARILY_REJECTED instead, as PX4's
commander answers a transition it denies (``TemporarilyRejected``). A command with no handler
is answered UNSUPPORTED (``execute``), as is one whose handler raises ``Unsupported`` (a
failure PX4 cannot inject). Positions arrive as PX4 reads
them: params 5 and 6 latitude and longitude in degrees (COMMAND_INT's x and y in 1e-7
degrees), param 7 the altitude in the command's frame (AMSL for COMMAND_LONG, and for DO_ORBIT
in any frame, as PX4); NaN leaves a coordinate as it is.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np

from flightstack.autopilot import offboard
from flightstack.autopilot.commander import VehicleState
from flightstack.core import codec, modes
from flightstack.core.codec import ProtocolVersionMessage, mavlink
from flightstack.core.errors import Unsupported
from flightstack.core.layout import STATE
from flightstack.core.paramslots import unsupported_slot
from flightstack.core.quaternion import quat_to_euler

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


class FlightRequests(Protocol):
    """The requests a command may make of the commander (flightstack/autopilot/commander.py); each
    returns '' or the reason it is refused."""

    def request_arm(self, arm: bool, force: bool, state: VehicleState) -> str: ...
    def request_mode(self, mode: tuple[int, int], state: VehicleState) -> str: ...
    def request_takeoff(self, altitude_m: float, state: VehicleState) -> str: ...
    def request_land(self, state: VehicleState) -> str: ...
    def request_return(self, state: VehicleState) -> str: ...
    def request_reposition(self, target_ned_m: np.ndarray, speed_m_s: float, yaw_rad: float,
                           state: VehicleState) -> str: ...
    def request_orbit(self, centre_ne_m: tuple[float, float], radius_m: float,
                      speed_m_s: float, down_m: float, state: VehicleState) -> str: ...
    def change_speed(self, speed_m_s: float) -> str: ...
    def set_home(self, home_ned_m: np.ndarray, yaw_rad: float) -> str: ...
    def request_motor_test(self, motor: int, throttle: float, duration_s: float,
                           state: VehicleState) -> str: ...
    def terminate(self) -> str: ...
    def inject_failure(self, unit: int, kind: int, instance: int) -> str: ...
    def set_actuators(self, params: tuple[float, ...]) -> str: ...
    def start_mission(self, seq: float, state: VehicleState) -> str: ...
    def set_current_item(self, seq: int, state: VehicleState) -> str: ...


@dataclass(frozen=True)
class CommandContext:
    """What a MAV_CMD handler may read, and the requests it may make."""

    state: VehicleState
    """The airframe as the command finds it."""
    origin: tuple[float, float, float]
    """Geodetic position of the local NED origin (lat, lon deg, alt AMSL m)."""
    home_ned_m: np.ndarray
    """Home, local NED."""
    flight: FlightRequests
    """The commander's requests."""
    reset_episode: Callable[[np.ndarray, float, np.ndarray], str]
    """Place the vehicle for a new episode (docs/design.md §2); '' or why it cannot be."""
    set_interval: Callable[[float, float], str]
    """SET_MESSAGE_INTERVAL of a message id on the command's link; '' or why not."""
    request_message: Callable[[float], str]
    """Send one message (by id) now on the command's link; '' or why not."""


class TemporarilyRejected(Exception):
    """An arming, disarming or mode change the commander refused: answered
    TEMPORARILY_REJECTED with this reason (PX4's Commander::handle_command for a
    TRANSITION_DENIED)."""


class BadCommand(Exception):
    """Params no request can take: the command is refused with this reason and counted as a
    bad command."""


class CommandResult(NamedTuple):
    """What ``execute`` makes of a command: its COMMAND_ACK and whether it was malformed."""

    result: int
    """MAV_RESULT."""
    reason: str
    """Why it was refused or is unsupported ('' when accepted, or a command without handler)."""
    malformed: bool
    """Its params were unusable (counted as a bad command)."""


def execute(ctx: CommandContext, command: int, p: tuple[float, ...],
            frame: int) -> CommandResult:
    """Run a MAV_CMD's handler: ACCEPTED, DENIED or TEMPORARILY_REJECTED with the reason, or
    UNSUPPORTED; DENIED
    first for a value in a slot the command does not support (flightstack/core/paramslots.py),
    as PX4 checks them before it looks at the command."""
    slot = unsupported_slot(command, p)
    if slot:
        return CommandResult(mavlink.MAV_RESULT_DENIED, f"Command {command}: param{slot} "
                             f"({p[slot - 1]:g}) is not supported", True)
    handler = HANDLERS.get(command)
    if handler is None:
        return CommandResult(mavlink.MAV_RESULT_UNSUPPORTED, "", False)
    malformed = False
    try:
        reason = handler(ctx, p, frame)
    except Unsupported as exc:
        return CommandResult(mavlink.MAV_RESULT_UNSUPPORTED, str(exc), False)
    except TemporarilyRejected as exc:
        return CommandResult(mavlink.MAV_RESULT_TEMPORARILY_REJECTED, str(exc), False)
    except BadCommand as exc:
        malformed, reason = True, str(exc)
    except (ValueError, OverflowError, struct.error) as exc:  # params no command can use
        malformed, reason = True, f"Command {command} refused: {exc}"
    return CommandResult(mavlink.MAV_RESULT_DENIED if reason else mavlink.MAV_RESULT_ACCEPTED,
                         reason, malformed)


def command_position(ctx: CommandContext, p, frame: int) -> np.ndarray:
    """Local NED of a command's latitude, longitude and altitude (NaN where unset);
    ValueError for a latitude, longitude or altitude out of range or too far away."""
    lat, lon, alt = p[4], p[5], p[6]
    if not (math.isnan(lat) or -90.0 <= lat <= 90.0) or not (
            math.isnan(lon) or -180.0 <= lon <= 180.0) or math.isinf(alt):
        raise ValueError(f"position out of range (lat {lat:g}, lon {lon:g}, alt {alt:g})")
    home_amsl_m = ctx.origin[2] - float(ctx.home_ned_m[2])
    target = offboard.local_from_global(p[4:7], frame, ctx.origin, home_amsl_m)
    if np.any(np.abs(np.nan_to_num(target)) > MAX_DISTANCE_M):
        raise ValueError(f"position more than {MAX_DISTANCE_M:g} m away")
    return target


def _arm(ctx: CommandContext, p, frame) -> str:
    if p[0] not in (0.0, 1.0):
        raise BadCommand(f"Arm command param1 must be 0 or 1, got {p[0]}")
    return _transition(ctx.flight.request_arm(p[0] == 1.0, p[1] == FORCE_DISARM, ctx.state))


def _transition(reason: str) -> str:
    """'' for a transition made; ``TemporarilyRejected`` for one refused."""
    if reason:
        raise TemporarilyRejected(reason)
    return ""


def _set_mode(ctx: CommandContext, p, frame) -> str:
    if not math.isfinite(p[0]) or not 0 <= p[0] <= 255:
        raise BadCommand("DO_SET_MODE needs a base mode")
    base = int(p[0])
    if base & modes.MODE_FLAG_CUSTOM:
        if not math.isfinite(p[1]):
            raise BadCommand("DO_SET_MODE needs a PX4 custom mode")
        mode = modes.mode_from_request(int(p[1]), int(p[2]) if math.isfinite(p[2]) else 0)
    else:
        mode = modes.mode_from_base(base)
        if mode is None:
            raise BadCommand(f"DO_SET_MODE base mode {base} names no mode (AUTO, "
                             "MANUAL_INPUT or custom)")
    return _transition(ctx.flight.request_mode(mode, ctx.state))


def _takeoff(ctx: CommandContext, p, frame) -> str:
    """NAV_TAKEOFF: a multicopter climbs where it is, so only the altitude is read (MAVProxy's
    ``takeoff`` sends latitude and longitude 0, 0)."""
    altitude_m = -command_position(ctx, (*p[:4], math.nan, math.nan, p[6]), frame)[2]
    return ctx.flight.request_takeoff(altitude_m, ctx.state)


def _land(ctx: CommandContext, p, frame) -> str:
    return ctx.flight.request_land(ctx.state)


def _return(ctx: CommandContext, p, frame) -> str:
    return ctx.flight.request_return(ctx.state)


def _reposition(ctx: CommandContext, p, frame) -> str:
    target = command_position(ctx, p, frame)
    return ctx.flight.request_reposition(target, p[0], codec.yaw_param_rad(p[3]), ctx.state)


def _orbit(ctx: CommandContext, p, frame) -> str:
    """DO_ORBIT: the centre's altitude is AMSL whatever COMMAND_INT's frame says, as PX4 reads
    it (mavlink_receiver.cpp copies z into param7 and drops the frame; FlightTaskOrbit.cpp takes
    param7 as AMSL). MAVSDK's Action.do_orbit sends its AMSL altitude in frame
    GLOBAL_RELATIVE_ALT, its CommandInt default."""
    given = command_position(ctx, p, mavlink.MAV_FRAME_GLOBAL)
    centre = np.where(np.isnan(given), ctx.state.x[STATE.p_ned], given)
    radius = p[0] if math.isfinite(p[0]) else ORBIT_DEFAULT_RADIUS_M
    speed = abs(p[1]) if math.isfinite(p[1]) else ORBIT_DEFAULT_SPEED_M_S
    return ctx.flight.request_orbit((float(centre[0]), float(centre[1])), radius, speed,
                                    float(centre[2]), ctx.state)


def _change_speed(ctx: CommandContext, p, frame) -> str:
    return ctx.flight.change_speed(p[1])


def _set_home(ctx: CommandContext, p, frame) -> str:
    """DO_SET_HOME: param1 1 the vehicle's position, else the given one; param4 the heading at
    home (NaN: the vehicle's)."""
    yaw = codec.yaw_param_rad(p[3])
    if math.isnan(yaw):
        yaw = float(quat_to_euler(ctx.state.x[STATE.q_wxyz])[2])
    if p[0] == 1.0:
        home = ctx.state.x[STATE.p_ned]
    else:
        home = command_position(ctx, p, frame)
        if np.any(np.isnan(home)):
            return "DO_SET_HOME needs latitude, longitude and altitude (or param1 = 1)"
    return ctx.flight.set_home(home, yaw)


def _motor_test(ctx: CommandContext, p, frame) -> str:
    if p[1] != MOTOR_TEST_THROTTLE_PERCENT or not all(math.isfinite(v) for v in p[0:4]):
        return "Motor test needs motor, throttle type 0 (percent), throttle and timeout"
    return ctx.flight.request_motor_test(int(p[0]), codec.fraction_from_percent(p[2]), p[3],
                                         ctx.state)


def _terminate(ctx: CommandContext, p, frame) -> str:
    return ctx.flight.terminate() if p[0] > 0.5 else ""


def _set_actuator(ctx: CommandContext, p, frame) -> str:
    """DO_SET_ACTUATOR: params 1..6 the actuator set's values in [-1, 1] (NaN: unchanged;
    COMMAND_INT's x and y scaled by 1e7, INT32_MAX unset), param 7 the set index."""
    return ctx.flight.set_actuators(tuple(p))


def _inject_failure(ctx: CommandContext, p, frame) -> str:
    if not all(math.isfinite(v) for v in p[0:3]):
        return "INJECT_FAILURE needs unit, type and instance"
    return ctx.flight.inject_failure(int(p[0]), int(p[1]), int(p[2]))


def _reset(ctx: CommandContext, p, frame) -> str:
    """MAV_CMD_USER_1: place the vehicle for a new episode (simulation only)."""
    try:
        p_ned_m, yaw_rad, v_ned_m_s = codec.decode_reset_command(p)
    except ValueError as exc:
        raise BadCommand(str(exc)) from exc
    refused = ctx.reset_episode(p_ned_m, yaw_rad, v_ned_m_s)
    if refused:
        raise BadCommand(refused)
    return ""


def _set_interval(ctx: CommandContext, p, frame) -> str:
    return ctx.set_interval(p[0], p[1])


def _request_message(ctx: CommandContext, p, frame) -> str:
    return ctx.request_message(p[0])


def _request_capabilities(ctx: CommandContext, p, frame) -> str:
    return ctx.request_message(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)


def _request_protocol_version(ctx: CommandContext, p, frame) -> str:
    return ctx.request_message(ProtocolVersionMessage.id)


def _mission_start(ctx: CommandContext, p, frame) -> str:
    return ctx.flight.start_mission(p[0], ctx.state)


def _set_mission_current(ctx: CommandContext, p, frame) -> str:
    if not math.isfinite(p[0]):
        return "DO_SET_MISSION_CURRENT needs an item number"
    return ctx.flight.set_current_item(int(p[0]), ctx.state)


HANDLERS: dict[int, Callable[[CommandContext, tuple[float, ...], int], str]] = {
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
    mavlink.MAV_CMD_DO_SET_ACTUATOR: _set_actuator,
    mavlink.MAV_CMD_MISSION_START: _mission_start,
    mavlink.MAV_CMD_DO_SET_MISSION_CURRENT: _set_mission_current,
    codec.MAV_CMD_RESET: _reset,
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: _set_interval,
    mavlink.MAV_CMD_REQUEST_MESSAGE: _request_message,
    mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _request_capabilities,
    mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION: _request_protocol_version,
}
"""MAV_CMD id -> handler(context, params, frame) -> '' or the reason it is refused."""
