"""The MAVLink codec: SI values <-> MAVLink 2 wire fields (cm, mm, cdeg, 1e-7 deg, µs, ms).

Every unit and frame conversion between the project's SI quantities and MAVLink fields lives
in this module or in the message table (flightstack/core/messages.py: the messages the vehicle
sends, field by field), next to their round-trip tests (tests/unit/test_codec.py,
test_messages.py); tests/unit/test_conversions.py finds any elsewhere. Here: framing, the
commands and parameters the peers send, the decoders of what they receive, and the
conversions of the request-answer messages (COMMAND_INT, MISSION_ITEM, TIMESYNC,
MANUAL_CONTROL, SET_MESSAGE_INTERVAL). No sockets here.
"""

from __future__ import annotations

import functools
import math
import os
import struct
from typing import NamedTuple

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
from fastcrc import crc16  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from flightstack.core.layout import LASER_MAX_RANGE_M, N_LASERS  # noqa: E402
from flightstack.core.quaternion import quat_to_matrix  # noqa: E402

EARTH_RADIUS_M = 6378137.0
"""WGS-84 equatorial radius, for the flat-earth local NED <-> geodetic conversion."""
UINT16_MAX = 65535
"""OBSTACLE_DISTANCE's marker for an unused bin."""
LASER_INCREMENT_DEG = 180.0 / (N_LASERS - 1)
"""Angle between adjacent beams of the fan (docs/design.md §4)."""
LASER_ANGLE_OFFSET_DEG = -90.0
"""Angle of beam 0 from the nose, positive clockwise seen from above."""
ROTOR_SPEED_OFFSET_RAD_S = 100.0
"""PX4's mapping w = 100 + 1000 c of a normalized motor command c in [0, 1]."""
ROTOR_SPEED_SCALE_RAD_S = 1000.0
"""See ROTOR_SPEED_OFFSET_RAD_S."""
NAN_COVARIANCE = [math.nan] + [0.0] * 20
"""A covariance upper triangle marked unknown (NaN in the first element)."""
COMMAND_RESEND_S = 0.5
"""Wait for a COMMAND_ACK before a command goes out again (the MAVLink command protocol's
retransmission; 0.5 s is MAVSDK's default). A datagram lost to a full receive buffer must not
lose the command."""


# ---- framing ------------------------------------------------------------------------------

V2_HEADER = struct.Struct("<BBBBBBBHB")
"""MAVLink 2 header: magic, payload length, incompat and compat flags, seq, sysid, compid,
msgid (24 bits)."""


def frame_v2(msg_id: int, crc_extra: int, payload: bytes, seq: int, system_id: int,
             component_id: int, signer=None) -> bytes:
    """One MAVLink 2 frame: header, payload without trailing zeros, X.25 CRC, and with a
    ``flightstack.core.signing.Signer`` the signed flag and the signature.

    The same bytes pymavlink's ``MAVLink_message.pack`` produces (a test checks), at a third
    of its cost: the vehicle frames ten messages a step.
    """
    body = payload.rstrip(b"\x00") or payload[:1]
    unsigned = signer is None
    frame = _pack_header(253, len(body), 0 if unsigned else 1, 0, seq, system_id, component_id,
                         msg_id & 0xFFFF, msg_id >> 16) + body
    frame += _pack_crc(crc16.mcrf4xx(frame[1:] + _CRC_EXTRA[crc_extra], 0xFFFF))
    return frame if unsigned else frame + signer.tail(frame)


_pack_header = V2_HEADER.pack
_pack_crc = struct.Struct("<H").pack
_CRC_EXTRA = [bytes((b,)) for b in range(256)]
"""Each CRC extra byte as the one-byte string the checksum appends."""


class Encoded(NamedTuple):
    """A message laid out directly as its MAVLink payload: the per-step frame's fast path.

    It packs like a pymavlink message (``pack(mav)``) and names its type (``get_type()``),
    so links and tests treat both alike.
    """

    msg_class: type
    """The pymavlink message class (id, crc_extra, wire layout)."""
    payload: bytes
    """The payload in wire order, before MAVLink 2 truncation."""

    def get_type(self) -> str:
        """Message name, e.g. 'ODOMETRY'."""
        return self.msg_class.msgname

    def frame(self, seq: int, system_id: int, component_id: int, signer=None) -> bytes:
        """The MAVLink 2 frame (signed with a signer)."""
        return frame_v2(self.msg_class.id, self.msg_class.crc_extra, self.payload, seq,
                        system_id, component_id, signer)

    def pack(self, mav) -> bytes:
        """As pymavlink's ``pack``: frame with the MAVLink object's seq and ids."""
        return self.frame(mav.seq, mav.srcSystem, mav.srcComponent)


@functools.cache
def _wire_order(msg_class) -> tuple[int, ...]:
    """Where each wire-order field sits among the constructor's arguments (a message class
    without array fields: MAVLink 2 sorts the wire by field size)."""
    if any(msg_class.array_lengths):
        raise TypeError(f"{msg_class.msgname} has array fields")
    return tuple(msg_class.fieldnames.index(name) for name in msg_class.ordered_fieldnames)


def _encoded_fields(msg_class, *values) -> Encoded:
    """Lay out ``values`` given in the constructor's (the XML's) field order."""
    return Encoded(msg_class, msg_class.unpacker.pack(*[values[i]
                                                        for i in _wire_order(msg_class)]))


class ProtocolVersionMessage:
    """PROTOCOL_VERSION (300), which pymavlink 2.4.50's dialects lack: its id, CRC extra
    (computed from minimal.xml's field list as mavgen does) and its fields as a pymavlink
    class describes them, for ``Encoded`` and the message table."""

    id = 300
    crc_extra = 217
    msgname = "PROTOCOL_VERSION"
    fieldnames = ["version", "min_version", "max_version", "spec_version_hash",
                  "library_version_hash"]
    ordered_fieldnames = fieldnames
    fieldtypes = ["uint16_t", "uint16_t", "uint16_t", "uint8_t", "uint8_t"]
    array_lengths = [0, 0, 0, 8, 8]
    unpacker = struct.Struct("<HHH8B8B")


def _lacking_message(msg_id: int, name: str, crc_extra: int,
                     fields: tuple[tuple[str, str, int], ...]) -> type:
    """A pymavlink message class for a message of MAVLink's common.xml that pymavlink 2.4.50's
    dialects lack, laid out as mavgen lays one out: ``fields`` (type, name, array length) in
    the XML's order, the wire sorted by type size (MAVLink 2), ``crc_extra`` as mavgen computes
    it from that list (tests/unit/test_events.py recomputes it). It is registered in the
    dialect's map, so links decode it as any other message."""
    codes = {"uint32_t": "I", "uint16_t": "H", "uint8_t": "B", "char": "s"}
    wire = sorted(range(len(fields)), key=lambda i: -struct.calcsize(codes[fields[i][0]]
                                                                     .replace("s", "B")))
    names = [f[1] for f in fields]
    arrays = {f[1] for f in fields if f[2] and f[0] != "char"}
    unpacker = struct.Struct("<" + "".join(f"{fields[i][2] or ''}{codes[fields[i][0]]}"
                                           for i in wire))

    def __init__(self, *values):
        mavlink.MAVLink_message.__init__(self, msg_id, name)
        self._fieldnames = names
        self._instance_field, self._instance_offset = None, -1
        for field_name, value in zip(names, values, strict=True):
            setattr(self, field_name, value)

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        flat = []
        for i in wire:
            value = getattr(self, names[i])
            flat.extend(value) if names[i] in arrays else flat.append(value)
        return self._pack(mav, crc_extra, unpacker.pack(*flat), force_mavlink1=force_mavlink1)

    cls = type(f"MAVLink_{name.lower()}_message", (mavlink.MAVLink_message,), {
        "id": msg_id, "msgname": name, "fieldnames": names,
        "ordered_fieldnames": [names[i] for i in wire], "fieldtypes": [f[0] for f in fields],
        "orders": [wire.index(i) for i in range(len(fields))],
        "lengths": [fields[i][2] if names[i] in arrays else 1 for i in wire],
        "array_lengths": [f[2] for f in fields], "crc_extra": crc_extra, "unpacker": unpacker,
        "instance_field": None, "instance_offset": -1, "__init__": __init__, "pack": pack})
    mavlink.mavlink_map[msg_id] = cls
    return cls


COMPONENT_METADATA = _lacking_message(397, "COMPONENT_METADATA", 182, (
    ("uint32_t", "time_boot_ms", 0), ("uint32_t", "file_crc", 0), ("char", "uri", 100)))
"""COMPONENT_METADATA: where the vehicle's general metadata file is (flightstack/mavlink/
metadata.py)."""
EVENT = _lacking_message(410, "EVENT", 160, (
    ("uint8_t", "destination_component", 0), ("uint8_t", "destination_system", 0),
    ("uint32_t", "id", 0), ("uint32_t", "event_time_boot_ms", 0), ("uint16_t", "sequence", 0),
    ("uint8_t", "log_levels", 0), ("uint8_t", "arguments", 40)))
"""EVENT: one event of the events interface (flightstack/mavlink/eventsender.py)."""
CURRENT_EVENT_SEQUENCE = _lacking_message(411, "CURRENT_EVENT_SEQUENCE", 106, (
    ("uint16_t", "sequence", 0), ("uint8_t", "flags", 0)))
"""CURRENT_EVENT_SEQUENCE: the latest event's sequence, so a receiver sees what it missed."""
REQUEST_EVENT = _lacking_message(412, "REQUEST_EVENT", 33, (
    ("uint8_t", "target_system", 0), ("uint8_t", "target_component", 0),
    ("uint16_t", "first_sequence", 0), ("uint16_t", "last_sequence", 0)))
"""REQUEST_EVENT: a receiver asks for the events of a sequence range again."""
RESPONSE_EVENT_ERROR = _lacking_message(413, "RESPONSE_EVENT_ERROR", 77, (
    ("uint8_t", "target_system", 0), ("uint8_t", "target_component", 0),
    ("uint16_t", "sequence", 0), ("uint16_t", "sequence_oldest_available", 0),
    ("uint8_t", "reason", 0)))
"""RESPONSE_EVENT_ERROR: a requested event is no longer buffered."""
MAV_EVENT_CURRENT_SEQUENCE_FLAGS_RESET = 1
"""CURRENT_EVENT_SEQUENCE.flags: the sequence was reset (no event sent since boot)."""
MAV_EVENT_ERROR_REASON_UNAVAILABLE = 0
"""RESPONSE_EVENT_ERROR.reason: the event is not available (any more)."""
COMP_METADATA_TYPE_GENERAL = 0
"""COMP_METADATA_TYPE of the general metadata file, which lists the others."""
COMP_METADATA_TYPE_EVENTS = 4
"""COMP_METADATA_TYPE of the event definitions (libevents' JSON)."""


# ---- time ---------------------------------------------------------------------------------

def time_usec(t_s: float) -> int:
    """Simulated seconds since boot -> MAVLink time_usec."""
    return int(round(t_s * 1e6))


def time_boot_ms(t_s: float) -> int:
    """Simulated seconds since boot -> MAVLink time_boot_ms."""
    return int(round(t_s * 1e3))


def seconds_from_usec(t_us: int) -> float:
    """MAVLink time_usec -> seconds."""
    return t_us * 1e-6


def seconds_from_ms(t_ms: float) -> float:
    """Milliseconds (a browser's performance clock, time_boot_ms) -> seconds."""
    return t_ms / 1000.0


def mm_from_m(m: float) -> float:
    """Metres (or m/s) -> millimetres (mm/s), for text that reads a slow rate as a number."""
    return m * 1000.0


def usec_from_boot_ms(t_ms: int) -> int:
    """MAVLink time_boot_ms -> the µs of time_usec (to compare stamps of both kinds)."""
    return t_ms * 1000


def time_nsec(t_s: float) -> int:
    """Simulated seconds since boot -> nanoseconds (TIMESYNC's tc1)."""
    return int(t_s * 1e9)


def seconds_from_nsec(t_ns: int) -> float:
    """Nanoseconds -> seconds, the double nearest t_ns / 10^9 (the simulated clock's)."""
    return t_ns / 1e9


def timesync_reply(t_s: float, ts1: int):
    """TIMESYNC answering a request: tc1 the simulated clock in ns, ts1 the request's."""
    return mavlink.MAVLink_timesync_message(time_nsec(t_s), ts1)


def tlog_record(frame: bytes, unix_s: float) -> bytes:
    """One .tlog record: the unix time in µs (8 bytes, big-endian), then the frame's bytes, as
    pymavlink's tlog reader expects."""
    return _TLOG_STAMP.pack(int(unix_s * 1e6)) + frame


_TLOG_STAMP = struct.Struct(">Q")


# ---- motor commands -----------------------------------------------------------------------

def command_from_rotor_speed(rotor_speed_rad_s) -> np.ndarray:
    """Rotor speeds (rad/s) -> normalized PX4 motor commands c = (w - 100) / 1000."""
    return (np.asarray(rotor_speed_rad_s, dtype=np.float64) - ROTOR_SPEED_OFFSET_RAD_S) / (
        ROTOR_SPEED_SCALE_RAD_S
    )


def motor_outputs(rotor_speed_rad_s: list[float]) -> list[float]:
    """Rotor speeds (rad/s) -> the motor outputs they take, c = (w - 100) / 1000 clamped to
    [0, 1] (SERVO_OUTPUT_RAW's, the battery's)."""
    commands = [(w - ROTOR_SPEED_OFFSET_RAD_S) / ROTOR_SPEED_SCALE_RAD_S for w in rotor_speed_rad_s]
    return [0.0 if c < 0.0 else 1.0 if c > 1.0 else c for c in commands]


def rotor_speed_from_command(command) -> np.ndarray:
    """Normalized motor commands c in [0, 1] (clamped) -> rotor speeds w = 100 + 1000 c. A
    tuple (a received motor command's, every step) is read as it is, its clamp comparing as
    ``motor_outputs``'s; anything else as a float64 array of any shape (the batched
    environment's (N, 4) rows), clamped element by element with the same result (a NaN stays
    NaN)."""
    if type(command) is tuple:
        return np.array([ROTOR_SPEED_OFFSET_RAD_S + ROTOR_SPEED_SCALE_RAD_S
                         * (0.0 if c < 0.0 else 1.0 if c > 1.0 else c) for c in command],
                        dtype=np.float64)
    c = np.asarray(command, dtype=np.float64)
    return ROTOR_SPEED_OFFSET_RAD_S + ROTOR_SPEED_SCALE_RAD_S * np.minimum(np.maximum(c, 0.0), 1.0)


def actuator_control_target(t_us: int, rotor_speed_rad_s, target_system: int, target_component=1):
    """SET_ACTUATOR_CONTROL_TARGET, group 0, controls[0..3] = motors 1..4 (docs/design.md §2)."""
    controls = [0.0] * 8
    controls[:4] = [float(c) for c in command_from_rotor_speed(rotor_speed_rad_s)]
    return mavlink.MAVLink_set_actuator_control_target_message(
        t_us, 0, target_system, target_component, controls
    )


def command_long(target_system: int, cmd: int, params, attempt: int):
    """COMMAND_LONG to component 1; ``attempt`` 0 is the first send, each retransmission
    counts up in ``confirmation`` (uint8, so it stops at 255) as the command protocol asks."""
    p = [float(v) for v in params] + [0.0] * (7 - len(params))
    return mavlink.MAVLink_command_long_message(target_system, 1, cmd, min(attempt, 255), *p)


PARAM_TYPE_INT32 = 6
"""MAV_PARAM_TYPE_INT32."""
PARAM_TYPE_REAL32 = 9
"""MAV_PARAM_TYPE_REAL32."""
PARAM_INT32_MAX = 0x7F7FFFFF
"""Largest non-negative INT32 parameter value whose bytes are not a float NaN: above it the
bytes in param_value are a signalling NaN, which a float64 round trip (pymavlink's packing,
any Python peer) quiets, so the value changes on the way (2141720000 arrives as 2145914304)."""
_INTEGER_PARAM_TYPES = (1, 2, 3, 4, 5, 6)
"""MAV_PARAM_TYPE_UINT8 .. INT32: their param_value carries the integer's bytes (PX4)."""


def param_to_wire(value: float, integer: bool) -> tuple[float, int]:
    """(param_value, param_type) of a parameter: an integer INT32 bytewise, PX4 style."""
    if integer:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0], PARAM_TYPE_INT32
    return float(value), PARAM_TYPE_REAL32


def param_from_wire(param_value: float, param_type: int) -> float:
    """A parameter's value from PARAM_VALUE / PARAM_SET: integer types bytewise."""
    if param_type in _INTEGER_PARAM_TYPES:
        return float(struct.unpack("<i", struct.pack("<f", param_value))[0])
    return float(param_value)


def param_set(target_system: int, name: str, value: float, integer: bool):
    """PARAM_SET of one parameter to component 1 (param_to_wire's encoding)."""
    param_value, param_type = param_to_wire(value, integer)
    return mavlink.MAVLink_param_set_message(target_system, 1, name.encode(), param_value,
                                             param_type)


def decode_actuator_controls(msg, motors: int = 4) -> tuple[float, ...]:
    """The raw normalized commands of a SET_ACTUATOR_CONTROL_TARGET's first ``motors``
    controls (unclamped), as plain floats: the vehicle checks one every step."""
    return tuple([float(c) for c in msg.controls[:motors]])


class PositionTarget(NamedTuple):
    """A decoded SET_POSITION_TARGET_LOCAL_NED or _GLOBAL_INT; NaN where type_mask ignores."""

    frame: int
    """MAV_FRAME of the position (and, for the BODY frames, of velocity and acceleration)."""
    position: np.ndarray
    """Local: x, y, z (m). Global: latitude, longitude (deg), altitude (m, by frame)."""
    v_m_s: np.ndarray
    """Velocity (m/s) in the message's frame."""
    a_m_s2: np.ndarray
    """Acceleration (m/s²) in the message's frame."""
    yaw_rad: float
    """Heading."""
    yaw_rate_rad_s: float
    """Heading rate."""


def _masked(values, type_mask: int, first_bit: int) -> np.ndarray:
    """Three values, NaN where POSITION_TARGET_TYPEMASK bits first_bit.. say ignore."""
    return np.array([math.nan if type_mask & (1 << (first_bit + i)) else float(v)
                     for i, v in enumerate(values)])


def _position_target(msg, frame: int, position: np.ndarray) -> PositionTarget:
    """The fields both SET_POSITION_TARGET messages share."""
    mask = msg.type_mask
    return PositionTarget(
        frame, position, _masked((msg.vx, msg.vy, msg.vz), mask, 3),
        _masked((msg.afx, msg.afy, msg.afz), mask, 6),
        math.nan if mask & mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE else float(msg.yaw),
        math.nan if mask & mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
        else float(msg.yaw_rate))


def decode_position_target_local(msg) -> PositionTarget:
    """SET_POSITION_TARGET_LOCAL_NED -> PositionTarget (x, y, z in m)."""
    return _position_target(msg, msg.coordinate_frame,
                            _masked((msg.x, msg.y, msg.z), msg.type_mask, 0))


def decode_position_target_global(msg) -> PositionTarget:
    """SET_POSITION_TARGET_GLOBAL_INT -> PositionTarget (lat, lon in deg; alt in m)."""
    return _position_target(msg, msg.coordinate_frame,
                            _masked((msg.lat_int * 1e-7, msg.lon_int * 1e-7, msg.alt),
                                    msg.type_mask, 0))


def decode_attitude_target(msg) -> tuple[np.ndarray, np.ndarray, float]:
    """SET_ATTITUDE_TARGET -> (q_wxyz, body rates FRD rad/s, thrust), NaN where ignored."""
    mask = msg.type_mask
    q = np.full(4, math.nan) if mask & mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE \
        else np.asarray(msg.q, dtype=np.float64)
    rates = _masked((msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate), mask, 0)
    thrust = math.nan if mask & mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE \
        else float(msg.thrust)
    return q, rates, thrust


MAV_CMD_RESET = 31010
"""MAV_CMD_USER_1: the simulation's episode reset (docs/design.md §2)."""


def reset_command(p_ned_m, yaw_rad: float, v_ned_m_s=(0.0, 0.0, 0.0)) -> tuple[float, ...]:
    """The seven MAV_CMD_USER_1 params of a reset: north, east, down (m), yaw (deg), v (m/s)."""
    n, e, d = (float(v) for v in p_ned_m)
    return (n, e, d, math.degrees(yaw_rad), *(float(v) for v in v_ned_m_s))


def decode_reset_command(params) -> tuple[np.ndarray, float, np.ndarray]:
    """MAV_CMD_USER_1 params -> (p_ned_m, yaw_rad, v_ned_m_s); ValueError names a bad one.

    param1..3 north, east, down (m), param4 yaw (deg), params 5..7 velocity NED (m/s, NaN = 0).
    """
    pose = [float(v) for v in params[0:4]]
    if not all(math.isfinite(v) and abs(v) < 1e4 for v in pose):
        raise ValueError("Reset needs finite north, east, down (m) and yaw (deg)")
    velocity = np.array([v if math.isfinite(v) else 0.0 for v in params[4:7]], dtype=float)
    if np.any(np.abs(velocity) > 20.0):
        raise ValueError("Reset velocity beyond 20 m/s")
    return np.array(pose[0:3]), math.radians(pose[3]), velocity


# ---- geodetic -----------------------------------------------------------------------------

def geodetic_from_ned(p_ned_m, home_lat_deg: float, home_lon_deg: float, home_alt_m: float):
    """Local NED (m) about home -> (lat_deg, lon_deg, alt_amsl_m), flat-earth approximation."""
    lat = home_lat_deg + math.degrees(p_ned_m[0] / EARTH_RADIUS_M)
    lon = home_lon_deg + math.degrees(
        p_ned_m[1] / (EARTH_RADIUS_M * math.cos(math.radians(home_lat_deg)))
    )
    return lat, lon, home_alt_m - p_ned_m[2]


def ned_from_geodetic(lat_deg, lon_deg, alt_m, home_lat_deg, home_lon_deg, home_alt_m):
    """Inverse of geodetic_from_ned."""
    north = math.radians(lat_deg - home_lat_deg) * EARTH_RADIUS_M
    east = math.radians(lon_deg - home_lon_deg) * EARTH_RADIUS_M * math.cos(
        math.radians(home_lat_deg)
    )
    return np.array([north, east, home_alt_m - alt_m])


def degrees_e7(deg: float) -> int:
    """Degrees -> 1e-7 degrees (lat/lon fields)."""
    return int(round(deg * 1e7))


def degrees_from_e7(value: int) -> float:
    """1e-7 degrees (lat/lon fields) -> degrees."""
    return value * 1e-7


INT32_UNSET = 0x7FFFFFFF
"""INT32_MAX: a COMMAND_INT coordinate that is not set."""


def decode_command_int(msg) -> list[float]:
    """COMMAND_INT's seven params as COMMAND_LONG carries them: x, y latitude and longitude
    in degrees (NaN where INT32_MAX says unset), z the altitude in the message's frame."""
    return list(long_params((msg.param1, msg.param2, msg.param3, msg.param4), msg.x, msg.y,
                            msg.z))


def long_params(params: tuple[float, ...], x: int, y: int, z: float) -> tuple[float, ...]:
    """Four params and the int32 x, y (1e-7 units, INT32_MAX unset) and z of COMMAND_INT or
    MISSION_ITEM_INT as COMMAND_LONG's seven params (x, y: degrees, or a DO_SET_ACTUATOR's
    values, both scaled by 1e7; NaN where unset)."""
    def scaled(value: int) -> float:
        return math.nan if value == INT32_UNSET else degrees_from_e7(value)

    return (*params, scaled(x), scaled(y), z)


MISSION_LOCAL_SCALE = 1e4
"""MISSION_ITEM_INT's x, y per metre in a local frame (1e-7 degrees in a global one)."""


def mission_xy_int(x: float, y: float, global_frame: bool) -> tuple[int, int]:
    """MISSION_ITEM's float x, y -> MISSION_ITEM_INT's integers (1e-7 deg, or m * 1e4 in a
    local frame); a non-finite value is 0 (unset)."""
    scale = 1e7 if global_frame else MISSION_LOCAL_SCALE
    return tuple(int(round(v * scale)) if math.isfinite(v) else 0 for v in (x, y))


def mission_xy_float(x: int, y: int, global_frame: bool) -> tuple[float, float]:
    """MISSION_ITEM_INT's x, y -> MISSION_ITEM's floats (degrees, or m in a local frame)."""
    scale = 1e-7 if global_frame else 1.0 / MISSION_LOCAL_SCALE
    return x * scale, y * scale


def yaw_param_rad(yaw_deg: float) -> float:
    """A MAV_CMD's yaw param (deg) -> rad; NaN stays NaN (unset)."""
    return math.radians(yaw_deg) if math.isfinite(yaw_deg) else math.nan


def fraction_from_percent(percent: float) -> float:
    """A percentage param (DO_MOTOR_TEST's throttle) -> a fraction."""
    return percent / 100.0


def decode_manual_control(msg) -> tuple[float, float, float, float]:
    """MANUAL_CONTROL x, y, z, r (-1000..1000, z 0..1000) -> normalized forward, right,
    throttle, clockwise sticks (not clamped)."""
    return msg.x / 1000.0, msg.y / 1000.0, msg.z / 1000.0, msg.r / 1000.0


RC_CENTRE_US = 1500
"""A centred RC channel's pulse (PX4's virtual RC input)."""


def virtual_rc_us(pitch: float, roll: float, throttle: float, yaw: float) -> tuple[int, ...]:
    """Normalized MANUAL_CONTROL sticks (``decode_manual_control``) -> the four RC channels
    (µs) PX4's receiver makes of MANUAL_CONTROL as virtual RC input (mavlink_receiver.cpp
    handle_message_manual_control, input_rc): x, y and r as 1500 plus half their value (C's
    integer division), z as z / 0.9 + 800 within 1000..2000 in float32, truncated."""
    x, y, z, r = (round(v * 1000.0) for v in (pitch, roll, throttle, yaw))
    pulse = np.float32(z) / np.float32(0.9) + np.float32(800.0)
    return (RC_CENTRE_US + int(x / 2), RC_CENTRE_US + int(y / 2), RC_CENTRE_US + int(r / 2),
            int(min(max(pulse, np.float32(1000.0)), np.float32(2000.0))))


# ---- batteries other components report -------------------------------------------------------

BATTERY_CELLS = 10
"""BATTERY_STATUS's voltages[] (PX4's receiver reads these ten, not voltages_ext)."""
CELL_UNUSED_MV = 65535
"""UINT16_MAX: a cell the battery does not have; the first one ends the cells."""
TEMPERATURE_UNKNOWN_CDEG = 32767
"""INT16_MAX: BATTERY_STATUS's unknown temperature."""


class BatteryReport(NamedTuple):
    """A BATTERY_STATUS received from a component, in SI units (NaN where the sender says it does
    not know), as PX4's receiver fills battery_status from it (mavlink_receiver.cpp)."""

    system: int
    """Sender's system id."""
    component: int
    """Sender's component id."""
    battery_id: int
    """The battery's id as MAVLink numbers it (PX4's uORB id less 1)."""
    function: int
    """MAV_BATTERY_FUNCTION (PAYLOAD batteries are not the vehicle's)."""
    cell_voltages_v: tuple[float, ...]
    """The cells' voltages, up to the first unused one."""
    current_a: float
    """Pack current (NaN: not measured)."""
    remaining: float
    """Charge left, a fraction (NaN: not estimated)."""
    consumed_mah: float
    """Charge used (NaN: not estimated)."""
    temperature_c: float
    """Temperature, °C (NaN: unknown)."""


def decode_battery_status(msg) -> BatteryReport:
    """BATTERY_STATUS -> BatteryReport: mV, cA, %, cdegC to V, A, fraction, °C; each field's
    "unknown" (-1, INT16_MAX) to NaN."""
    cells = []
    for mv in msg.voltages[:BATTERY_CELLS]:
        if mv == CELL_UNUSED_MV:
            break
        cells.append(mv / 1000.0)
    return BatteryReport(
        msg.get_srcSystem(), msg.get_srcComponent(), msg.id, msg.battery_function, tuple(cells),
        math.nan if msg.current_battery == -1 else msg.current_battery / 100.0,
        math.nan if msg.battery_remaining == -1 else msg.battery_remaining / 100.0,
        math.nan if msg.current_consumed == -1 else float(msg.current_consumed),
        math.nan if msg.temperature == TEMPERATURE_UNKNOWN_CDEG else msg.temperature / 100.0)


def battery_status(report: BatteryReport, charge_state: int):
    """BATTERY_STATUS of a reported battery from the autopilot, as PX4's stream sends a
    battery_status instance (streams/BATTERY_STATUS.hpp): its own id, function ALL, type LIPO,
    the cells in mV (no cells: 0 in the first), NaN back to each field's "unknown"."""
    cells = [round(v * 1000.0) for v in report.cell_voltages_v] or [0]
    return mavlink.MAVLink_battery_status_message(
        report.battery_id, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO,
        (TEMPERATURE_UNKNOWN_CDEG if math.isnan(report.temperature_c)
         else round(report.temperature_c * 100.0)),
        cells + [CELL_UNUSED_MV] * (BATTERY_CELLS - len(cells)),
        -1 if math.isnan(report.current_a) else round(report.current_a * 100.0),
        -1 if math.isnan(report.consumed_mah) else round(report.consumed_mah), -1,
        -1 if math.isnan(report.remaining) else round(report.remaining * 100.0),
        charge_state=charge_state)


# ---- decoders and the companion's HEARTBEAT -----------------------------------------------

def m_from_cm(cm: float) -> float:
    """Centimetres (DISTANCE_SENSOR, OBSTACLE_DISTANCE) -> metres."""
    return cm / 100.0


def decode_distance_sensor(msg) -> float:
    """DISTANCE_SENSOR.current_distance -> m."""
    return m_from_cm(msg.current_distance)


OBSTACLE_NO_RETURN_CM = int(round(LASER_MAX_RANGE_M * 100)) + 1
"""OBSTACLE_DISTANCE's bin for a beam without return: max_distance + 1, as the message
specifies."""


def decode_obstacle_distance(msg) -> np.ndarray:
    """OBSTACLE_DISTANCE -> the 30 ranges in m, 5.0 (max range) for no return."""
    return ranges_from_cm(msg.distances[:N_LASERS], msg.max_distance)


def ranges_from_cm(distances_cm, max_distance_cm: float) -> np.ndarray:
    """OBSTACLE_DISTANCE's bins (cm) -> ranges in m, 5.0 (max range) beyond max_distance_cm."""
    cm = np.asarray(distances_cm, dtype=np.float64)
    ranges = m_from_cm(cm)
    ranges[cm > max_distance_cm] = LASER_MAX_RANGE_M
    return np.minimum(ranges, LASER_MAX_RANGE_M)


def decode_vision_speed(msg) -> np.ndarray:
    """VISION_SPEED_ESTIMATE -> v_ned_m_s."""
    return np.array([msg.x, msg.y, msg.z])


def decode_attitude_quaternion(msg) -> tuple[np.ndarray, np.ndarray]:
    """ATTITUDE_QUATERNION -> (q_wxyz, w_frd_rad_s)."""
    return (np.array([msg.q1, msg.q2, msg.q3, msg.q4]),
            np.array([msg.rollspeed, msg.pitchspeed, msg.yawspeed]))


def decode_odometry(msg) -> np.ndarray:
    """ODOMETRY (LOCAL_NED / BODY_FRD) -> the 13-D state with NED velocity."""
    q = np.array(msg.q, dtype=np.float64)
    v_body = np.array([msg.vx, msg.vy, msg.vz])
    v_ned = v_body if msg.child_frame_id != mavlink.MAV_FRAME_BODY_FRD else (
        quat_to_matrix(q) @ v_body
    )
    return np.concatenate([[msg.x, msg.y, msg.z], v_ned, q,
                           [msg.rollspeed, msg.pitchspeed, msg.yawspeed]])


def heartbeat(vehicle_type: int, autopilot: int, base_mode: int, custom_mode: int,
              system_status: int) -> Encoded:
    """HEARTBEAT of a MAVLink 2 vehicle."""
    return _encoded_fields(mavlink.MAVLink_heartbeat_message, vehicle_type, autopilot,
                           base_mode, custom_mode, system_status, 3)


STATUSTEXT_CHUNK = 50
"""Characters of one STATUSTEXT; a longer text comes as chunks sharing a non-zero id."""


class StatusTextAssembler:
    """Whole texts from STATUSTEXT messages: id 0 is a text by itself; chunks of a longer text
    share an id, and the first one shorter than STATUSTEXT_CHUNK ends it (MAVLink 2)."""

    def __init__(self):
        self._chunks: dict[int, list[str]] = {}

    def add(self, text_id: int, raw) -> str | None:
        """The complete text once its last chunk arrives, else None; raw is bytes or str."""
        text = raw.decode(errors="replace") if isinstance(raw, bytes | bytearray) else raw
        text = text.split("\x00", 1)[0]
        if text_id == 0:
            return text
        parts = self._chunks.setdefault(text_id, [])
        parts.append(text)
        if len(text) < STATUSTEXT_CHUNK:
            return "".join(self._chunks.pop(text_id))
        return None
