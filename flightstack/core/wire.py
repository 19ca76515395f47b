"""The MAVLink wire layer every endpoint shares: where the frames of a datagram are, a fast
decoder of one message type, the motor-command frame, and the message sets of each link.

The vehicle's links, the ground station's client, the onboard deploy link and the benchmark's
hover controller all walk datagrams with ``scan`` (one frame, a stretch of garbage, or a torn
tail at a time), so a corrupt byte is handled the same way everywhere: skipped to the next
magic byte. Pure: no sockets.
"""

from __future__ import annotations

import functools
from collections import namedtuple

from fastcrc import crc16

from flightstack.core import codec
from flightstack.core.codec import mavlink

V2_MAGIC = 0xFD
"""First byte of a MAVLink 2 frame."""
V1_MAGIC = 0xFE
"""First byte of a MAVLink 1 frame."""
V2_OVERHEAD = 12
"""MAVLink 2 header (10) and checksum (2) bytes around the payload."""
V1_OVERHEAD = 8
"""MAVLink 1 header (6) and checksum (2) bytes around the payload."""
SIGNATURE_LEN = 13
"""Trailing signature of a signed MAVLink 2 frame (incompat flag bit 0)."""
VEHICLE_COMPONENT = 1
"""The autopilot's component id (docs/design.md §1)."""

ID_ODOMETRY = mavlink.MAVLINK_MSG_ID_ODOMETRY
ID_OBSTACLE = mavlink.MAVLINK_MSG_ID_OBSTACLE_DISTANCE
ID_SPEED = mavlink.MAVLINK_MSG_ID_VISION_SPEED_ESTIMATE
ID_ATTITUDE = mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION
ID_DISTANCE = mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR
ID_HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT
ID_TEXT = mavlink.MAVLINK_MSG_ID_STATUSTEXT
ID_ACK = mavlink.MAVLINK_MSG_ID_COMMAND_ACK
ID_PARAM_VALUE = mavlink.MAVLINK_MSG_ID_PARAM_VALUE
"""The ids of the messages the API-link peers decode (groundstation/client.py,
deploy/onboardlink.py), by short name."""

FRAME, FRAME_V1, GARBAGE, TORN = range(4)
"""What ``scan`` finds: a whole MAVLink 2 frame, a whole MAVLink 1 frame, bytes before the next
magic, a frame cut short by the end of the datagram."""

ONBOARD_FRAME = ("HIGHRES_IMU", "ATTITUDE_QUATERNION", "VISION_SPEED_ESTIMATE",
                 "DISTANCE_SENSOR", "OBSTACLE_DISTANCE")
"""The per-step sensor frame of the API link (onboard sensors only), in order."""
INSTRUMENTED_FRAME = ONBOARD_FRAME + ("ODOMETRY",)
"""The per-step frame with motion capture added; ODOMETRY closes it."""
ONBOARD_ALLOWED = frozenset(
    ("HEARTBEAT", "SYS_STATUS", "COMMAND_ACK", "STATUSTEXT") + ONBOARD_FRAME
)
"""Every message type the API link may carry in ``onboard`` mode: no position (docs/design.md
§1)."""


def scan(data: bytes, i: int, accept_v1: bool = False) -> tuple[int, int, int, int]:
    """What starts at offset i of a datagram: (kind, start, end, msg_id).

    FRAME / FRAME_V1: a whole frame data[start:end] by its header's length (its CRC is not
    checked here; MAVLink 1 only with ``accept_v1``). GARBAGE: data[start:end] holds no magic
    byte (end is the next magic, or the datagram's end). TORN: a frame whose header or body
    runs past the datagram's end.
    """
    n = len(data)
    magic = data[i]
    if magic == V2_MAGIC:
        if i + V2_OVERHEAD > n:
            return TORN, i, n, -1
        end = i + V2_OVERHEAD + data[i + 1] + (SIGNATURE_LEN if data[i + 2] & 1 else 0)
        if end > n:
            return TORN, i, n, -1
        return FRAME, i, end, data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
    if magic == V1_MAGIC and accept_v1:
        if i + V1_OVERHEAD > n or i + V1_OVERHEAD + data[i + 1] > n:
            return TORN, i, n, -1
        return FRAME_V1, i, i + V1_OVERHEAD + data[i + 1], data[i + 5]
    return GARBAGE, i, resync(data, i, accept_v1), -1


def resync(data: bytes, i: int, accept_v1: bool = False) -> int:
    """Offset of the next magic byte after offset i (the datagram's length if none)."""
    found = [p for p in (data.find(b"\xfd", i + 1),
                         data.find(b"\xfe", i + 1) if accept_v1 else -1) if p >= 0]
    return min(found) if found else len(data)


def split_frames(data: bytes) -> list[bytes]:
    """The whole MAVLink 2 (or 1) frames of a datagram, by their headers (garbage and a torn
    tail dropped)."""
    frames, i, n = [], 0, len(data)
    while i < n:
        kind, start, end, _ = scan(data, i, accept_v1=True)
        if kind in (FRAME, FRAME_V1):
            frames.append(data[start:end])
        i = end
    return frames


class FastDecoder:
    """Decode one message type from pymavlink's definition: CRC, zero-padding, unpack, fields.

    Returns a named tuple with the message's field names (arrays as tuples), so the codec's
    decoders read it as they read a pymavlink message. A test checks it against pymavlink.
    """

    def __init__(self, msg_class):
        self.msg_class = msg_class
        """The pymavlink message class."""
        self._unpack = msg_class.unpacker.unpack
        self._size = msg_class.unpacker.size
        self._crc_extra = bytes((msg_class.crc_extra,))
        self._view = namedtuple(f"{msg_class.msgname.title()}View", msg_class.fieldnames)
        spans = []
        for order in msg_class.orders:  # message order -> (start, length) in the wire tuple
            spans.append((sum(msg_class.lengths[:order]), msg_class.lengths[order]))
        self._spans = tuple(spans)

    def decode(self, frame: bytes):
        """The message of one unsigned or signed MAVLink 2 frame; ValueError on a bad CRC."""
        signed = SIGNATURE_LEN if frame[2] & 1 else 0
        crc_at = len(frame) - 2 - signed
        crc = crc16.mcrf4xx(frame[1:crc_at] + self._crc_extra, 0xFFFF)
        if crc != frame[crc_at] | frame[crc_at + 1] << 8:
            raise ValueError(f"bad CRC in {self.msg_class.msgname}")
        payload = frame[10:crc_at]
        if len(payload) < self._size:
            payload += bytes(self._size - len(payload))
        values = self._unpack(payload[:self._size])
        return self._view(*[values[a] if n == 1 else values[a:a + n] for a, n in self._spans])


def _frame_payload(msg, seq, system_id, component_id, signer, _mav, crc_extra, payload,
                   force_mavlink1=False):
    """Stand-in for pymavlink's ``_pack``: frame the payload it laid out (MAVLink 2 only)."""
    return codec.frame_v2(msg._header.msgId, crc_extra, payload, seq, system_id, component_id,
                          signer)


def pack(msg, mav, signer=None) -> bytes:
    """Frame a message with ``mav``'s sequence number (which then advances) and ids, signed
    with a ``flightstack.core.signing.Signer`` when given.

    A ``codec.Encoded`` message is framed as it is; for a pymavlink message its generated
    ``pack`` lays out the payload and ``codec.frame_v2`` frames it in place of pymavlink's
    slower ``_pack``.
    """
    seq = mav.seq
    mav.seq = (seq + 1) % 256
    if isinstance(msg, codec.Encoded):
        return msg.frame(seq, mav.srcSystem, mav.srcComponent, signer)
    msg._pack = functools.partial(_frame_payload, msg, seq, mav.srcSystem, mav.srcComponent,
                                  signer)
    return msg.pack(mav)


_COMMAND_CLASS = mavlink.MAVLink_set_actuator_control_target_message


def rotor_speed_frame(time_usec: int, rotor_speed_rad_s, target_system: int, seq: int,
                      source_system: int, source_component: int, signer=None) -> bytes:
    """The MAVLink 2 frame of SET_ACTUATOR_CONTROL_TARGET, group 0, motors 1..4 (docs/design.md §2).

    The same bytes as packing ``codec.actuator_control_target`` with pymavlink (a test
    checks), laid out directly: the unit conversion is the codec's, the framing
    ``codec.frame_v2``.
    """
    controls = codec.command_from_rotor_speed(rotor_speed_rad_s).tolist()
    payload = _COMMAND_CLASS.unpacker.pack(int(time_usec), *controls, 0.0, 0.0, 0.0, 0.0, 0,
                                           target_system, VEHICLE_COMPONENT)
    return codec.frame_v2(_COMMAND_CLASS.id, _COMMAND_CLASS.crc_extra, payload, seq,
                          source_system, source_component, signer)
