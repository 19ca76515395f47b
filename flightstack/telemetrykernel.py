"""The telemetry sent at the control rate, encoded and framed by one compiled kernel.

Every step the vehicle sends the API link's sensor frame (``flightstack.core.wire``'s
ONBOARD_FRAME and INSTRUMENTED_FRAME, docs/design.md §3), every other step the GCS link's
10 Hz streams (ATTITUDE, ATTITUDE_QUATERNION, LOCAL_POSITION_NED), and every fourth step the
5 Hz ones (GLOBAL_POSITION_INT, SYS_STATUS, EXTENDED_SYS_STATE; SERVO_OUTPUT_RAW at 2 Hz),
which read the vehicle's status (``status``) besides its state. Through the codec each
message takes several Python calls to lay out its payload and ``codec.frame_v2`` more to frame
it; here one numba kernel lays out the payloads, drops their trailing zeros, and writes their
MAVLink 2 headers and X.25 checksums. The payloads are the telemetry builders': every field
the kernel does not write comes from a template that ``telemetry.build`` made, and the fields
it writes follow the codec's conversions, so the bytes are the same (a unit test checks every
message against ``telemetry.build`` and ``codec.frame_v2`` for random states and readings;
only a value beyond its field's range differs, where the builders refuse it: a float beyond
float32's sent as ±inf, an integer field saturated, NaN sent as 0 in an integer field).
A signed link gets the signed flag in each header and each frame's signature appended here.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from numba import njit

from flightstack import telemetry
from flightstack.core.codec import EARTH_RADIUS_M, OBSTACLE_NO_RETURN_CM
from flightstack.core.layout import LASER_MAX_RANGE_M, N_LASERS
from flightstack.core.quaternion import quat_to_euler
from flightstack.sensors import (
    O_ACCEL,
    O_DOWN,
    O_GYRO,
    O_MAG,
    O_MOCAP,
    O_PRESSURE,
    O_PRESSURE_ALT,
    O_Q,
    O_RANGES,
    O_SIZE,
    O_VEL,
    RANGEFINDER_MAX_M,
    RANGEFINDER_MIN_M,
    SensorFrame,
)

(HIGHRES_IMU, ATTITUDE_QUATERNION, VISION_SPEED_ESTIMATE, DISTANCE_SENSOR, OBSTACLE_DISTANCE,
 ODOMETRY, ATTITUDE, LOCAL_POSITION_NED, GLOBAL_POSITION_INT, SYS_STATUS, EXTENDED_SYS_STATE,
 SERVO_OUTPUT_RAW) = range(12)
"""The kernel's number for each message it encodes."""
KINDS = ("HIGHRES_IMU", "ATTITUDE_QUATERNION", "VISION_SPEED_ESTIMATE", "DISTANCE_SENSOR",
         "OBSTACLE_DISTANCE", "ODOMETRY", "ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT",
         "SYS_STATUS", "EXTENDED_SYS_STATE", "SERVO_OUTPUT_RAW")
"""Message name of each number: what the kernel encodes."""
STATUS_MESSAGES = frozenset(("GLOBAL_POSITION_INT", "SYS_STATUS", "EXTENDED_SYS_STATE",
                             "SERVO_OUTPUT_RAW"))
"""The kernel's messages that read the status vector (``status``)."""
(S_ORIGIN, S_HOME_DOWN, S_HEALTH, S_VOLTS, S_AMPS, S_REMAINING, S_ERRORS_COMM, S_LANDED,
 S_COMMAND) = (0, 3, 4, 5, 6, 7, 8, 9, 10)
S_SIZE = 14
"""Offsets in the status vector: the local origin's latitude, longitude (deg) and altitude (m
AMSL), home's down (m), SYS_STATUS's health bits, the battery's voltage (V), current (A) and
remaining (%), errors_comm, MAV_LANDED_STATE, the four motor outputs in [0, 1]."""
HEADER_LEN = 10
"""MAVLink 2 header bytes before the payload."""


def status(origin, home_down_m: float, health: int, landed_state: int, errors_comm: int,
           command: list[float], armed: bool, consumed_mah: float) -> np.ndarray:
    """The status vector (offsets S_*) of what the builders read from a Snapshot's fields of
    these names (home_down_m: home_ned_m's down)."""
    volts, amps, remaining = telemetry.battery(consumed_mah, command, armed)
    return np.array([*origin, home_down_m, health, volts, amps, remaining,
                     min(errors_comm, 65535), landed_state, *command], np.float64)


def _template_snapshot() -> telemetry.Snapshot:
    """A snapshot whose readings are all zero: its messages hold only their constant fields."""
    zeros3 = np.zeros(3)
    readings = np.zeros(O_SIZE)
    readings[O_DOWN] = RANGEFINDER_MIN_M
    frame = SensorFrame(0.0, readings)
    return telemetry.Snapshot(
        t_s=0.0, x=np.zeros(13), frame=frame, command=[0.0] * 4, armed=False, custom_mode=0,
        base_mode_extra=0, system_status=0, landed_state=0, health=0, errors_comm=0,
        consumed_mah=0.0, origin=(0.0, 0.0, 0.0), home_ned_m=zeros3)


def _layout() -> tuple[np.ndarray, np.ndarray]:
    """(the templates' payloads joined, a row per message: template offset, payload length,
    message id, CRC extra)."""
    snap = _template_snapshot()
    payloads, rows, at = [], [], 0
    for kind in KINDS:
        encoded = telemetry.build(kind, snap)
        cls = encoded.msg_class
        rows.append((at, len(encoded.payload), cls.id, cls.crc_extra))
        payloads.append(encoded.payload)
        at += len(encoded.payload)
    return np.frombuffer(b"".join(payloads), dtype=np.uint8).copy(), np.array(rows, np.int64)


_TEMPLATES, _ROWS = _layout()
_NO_STATUS = np.zeros(S_SIZE)
"""The status vector passed with messages that do not read it."""


@njit(cache=True)
def _f32(out, at, value, scratch, scratch_bytes):
    """Write value as a little-endian float32 at out[at] (rounded to nearest, as struct's 'f')."""
    scratch[0] = value
    for k in range(4):
        out[at + k] = scratch_bytes[k]


@njit(cache=True)
def _uint(out, at, value, size):
    """Write a non-negative integer as a little-endian unsigned of ``size`` bytes at out[at]."""
    for k in range(size):
        out[at + k] = (value >> (8 * k)) & 0xFF


@njit(cache=True)
def _int(out, at, value, size, signed):
    """Write round(value) (half to even) as a little-endian integer of ``size`` bytes at
    out[at], saturated to the field's range (NaN: 0)."""
    if math.isnan(value):
        number = 0
    else:
        bits = 8 * size
        lo, hi = (-(2.0 ** (bits - 1)), 2.0 ** (bits - 1) - 1) if signed else (0.0, 2.0 ** bits - 1)
        number = int(min(max(np.rint(value), lo), hi))
    _uint(out, at, number, size)


@njit(cache=True)
def _x25(out, start, end, extra):
    """MAVLink's X.25 (MCRF4XX) checksum of out[start:end] followed by the CRC extra byte."""
    crc = 0xFFFF
    for i in range(start, end + 1):
        byte = out[i] if i < end else extra
        tmp = (byte ^ (crc & 0xFF)) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


@njit(cache=True)
def _payload(kind, out, at, readings, state, status, t_usec, t_ms, scratch, scratch_bytes):
    """Write the fields of message ``kind`` that change step to step into its payload at
    out[at] (wire order, the codec's conversions; the rest is the template's): the sensors'
    ``readings`` (offsets O_*), the true ``state`` (ATTITUDE, LOCAL_POSITION_NED,
    GLOBAL_POSITION_INT) or the ``status`` (offsets S_*)."""
    if kind == HIGHRES_IMU:  # <Q 9f f f f f H B: time, acc, gyro, mag, abs, diff, alt, temp
        _uint(out, at, t_usec, 8)
        for k in range(3):
            _f32(out, at + 8 + 4 * k, readings[O_ACCEL + k], scratch, scratch_bytes)
            _f32(out, at + 20 + 4 * k, readings[O_GYRO + k], scratch, scratch_bytes)
            _f32(out, at + 32 + 4 * k, readings[O_MAG + k], scratch, scratch_bytes)
        _f32(out, at + 44, readings[O_PRESSURE], scratch, scratch_bytes)
        _f32(out, at + 52, readings[O_PRESSURE_ALT], scratch, scratch_bytes)
    elif kind == ATTITUDE_QUATERNION:  # <I 4f 3f 4f: time, q (w >= 0), rates, offset
        _uint(out, at, t_ms, 4)
        sign = -1.0 if readings[O_Q] < 0 else 1.0
        for k in range(4):
            value = -readings[O_Q + k] if sign < 0 else readings[O_Q + k]
            _f32(out, at + 4 + 4 * k, value, scratch, scratch_bytes)
        for k in range(3):
            _f32(out, at + 20 + 4 * k, readings[O_GYRO + k], scratch, scratch_bytes)
    elif kind == VISION_SPEED_ESTIMATE:  # <Q 3f 9f B: time, v_ned, covariance, reset
        _uint(out, at, t_usec, 8)
        for k in range(3):
            _f32(out, at + 8 + 4 * k, readings[O_VEL + k], scratch, scratch_bytes)
    elif kind == DISTANCE_SENSOR:  # <I H H H ...: time, min, max, current (cm)
        _uint(out, at, t_ms, 4)
        current = min(max(readings[O_DOWN], RANGEFINDER_MIN_M), RANGEFINDER_MAX_M)
        _uint(out, at + 8, int(np.rint(current * 100)), 2)
    elif kind == OBSTACLE_DISTANCE:  # <Q 72H ...: time, the beams in cm, unused bins, tail
        _uint(out, at, t_usec, 8)
        for j in range(N_LASERS):
            r = readings[O_RANGES + j]
            cm = int(np.rint(max(r, 0.0) * 100)) if r < LASER_MAX_RANGE_M else (
                OBSTACLE_NO_RETURN_CM)
            _uint(out, at + 8 + 2 * j, cm, 2)
    elif kind == ATTITUDE:  # <I 3f 3f: time, roll, pitch, yaw, body rates
        _uint(out, at, t_ms, 4)
        euler = quat_to_euler(state[6:10])
        for k in range(3):
            _f32(out, at + 4 + 4 * k, euler[k], scratch, scratch_bytes)
            _f32(out, at + 16 + 4 * k, state[10 + k], scratch, scratch_bytes)
    elif kind == LOCAL_POSITION_NED:  # <I 3f 3f: time, position, velocity (NED)
        _uint(out, at, t_ms, 4)
        for k in range(6):
            _f32(out, at + 4 + 4 * k, state[k], scratch, scratch_bytes)
    elif kind == GLOBAL_POSITION_INT:  # <I 4i 3h H: time, lat, lon, alt, above home, v, hdg
        _uint(out, at, t_ms, 4)
        lat0 = status[S_ORIGIN]
        lat = lat0 + math.degrees(state[0] / EARTH_RADIUS_M)
        lon = status[S_ORIGIN + 1] + math.degrees(
            state[1] / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
        _int(out, at + 4, lat * 1e7, 4, True)
        _int(out, at + 8, lon * 1e7, 4, True)
        _int(out, at + 12, (status[S_ORIGIN + 2] - state[2]) * 1000, 4, True)
        _int(out, at + 16, (status[S_HOME_DOWN] - state[2]) * 1000, 4, True)
        for k in range(3):
            _int(out, at + 20 + 2 * k, state[3 + k] * 100, 2, True)
        yaw = quat_to_euler(state[6:10])[2]
        _uint(out, at + 26, int(np.rint(math.degrees(yaw) % 360.0 * 100)) % 36000, 2)
    elif kind == SYS_STATUS:  # <3I H H h H H 4H b 3I: sensors, load, battery, comm, remaining
        _uint(out, at + 8, int(status[S_HEALTH]), 4)
        _int(out, at + 14, status[S_VOLTS] * 1000, 2, False)
        _int(out, at + 16, status[S_AMPS] * 100, 2, True)
        _uint(out, at + 20, int(status[S_ERRORS_COMM]), 2)
        _uint(out, at + 30, int(status[S_REMAINING]), 1)
    elif kind == EXTENDED_SYS_STATE:  # <B B: vtol state, landed state
        out[at + 1] = int(status[S_LANDED])
    elif kind == SERVO_OUTPUT_RAW:  # <I 8H B 8H: time, PWM of the motors (µs), port, more
        _uint(out, at, t_usec & 0xFFFFFFFF, 4)
        for k in range(4):
            command = min(max(status[S_COMMAND + k], 0.0), 1.0)
            _int(out, at + 4 + 2 * k, 1000 + 1000 * command, 2, False)
    else:  # ODOMETRY <Q 3f 4f 3f 3f ...: time, position, q, body velocity, rates
        m = O_MOCAP
        _uint(out, at, t_usec, 8)
        for k in range(3):
            _f32(out, at + 8 + 4 * k, readings[m + k], scratch, scratch_bytes)
        for k in range(4):
            _f32(out, at + 20 + 4 * k, readings[m + 6 + k], scratch, scratch_bytes)
        w, x, y, z = readings[m + 6], readings[m + 7], readings[m + 8], readings[m + 9]
        n, e, d = readings[m + 3], readings[m + 4], readings[m + 5]
        body = ((w * w + x * x - y * y - z * z) * n + 2 * (x * y + w * z) * e
                + 2 * (x * z - w * y) * d,
                2 * (x * y - w * z) * n + (w * w - x * x + y * y - z * z) * e
                + 2 * (y * z + w * x) * d,
                2 * (x * z + w * y) * n + 2 * (y * z - w * x) * e
                + (w * w - x * x - y * y + z * z) * d)
        for k in range(3):
            _f32(out, at + 36 + 4 * k, body[k], scratch, scratch_bytes)
            _f32(out, at + 48 + 4 * k, readings[m + 10 + k], scratch, scratch_bytes)


@njit(cache=True)
def _encode(kinds, readings, state, status, t_s, seq, system_id, component_id, incompat,
            templates, rows, out, ends):
    """Frame messages ``kinds`` into ``out`` one after another; ends[i] is where frame i
    ends. Each: header, the payload without trailing zeros (at least one byte), checksum.
    Stamps as ``codec.time_usec`` and ``codec.time_boot_ms`` (rounded half to even)."""
    t_usec = int(np.rint(t_s * 1e6))
    t_ms = int(np.rint(t_s * 1e3))
    scratch = np.empty(1, np.float32)
    scratch_bytes = scratch.view(np.uint8)
    at = 0
    for i in range(kinds.shape[0]):
        kind = kinds[i]
        start, length, msg_id, extra = rows[kind, 0], rows[kind, 1], rows[kind, 2], rows[kind, 3]
        body = at + HEADER_LEN
        out[body:body + length] = templates[start:start + length]
        _payload(kind, out, body, readings, state, status, t_usec, t_ms, scratch, scratch_bytes)
        while length > 1 and out[body + length - 1] == 0:
            length -= 1
        out[at] = 0xFD
        out[at + 1] = length
        out[at + 2] = incompat
        out[at + 3] = 0
        out[at + 4] = (seq + i) & 0xFF
        out[at + 5] = system_id
        out[at + 6] = component_id
        _uint(out, at + 7, msg_id, 3)
        crc = _x25(out, at + 1, body + length, extra)
        _uint(out, body + length, crc, 2)
        at = body + length + 2
        ends[i] = at
    return at


class TelemetryKernel:
    """Encodes a vehicle's messages of KINDS: the API link's per-step sensor frame (a message
    set of ``flightstack.core.wire``) and runs of streamed ones."""

    def __init__(self, frame_names: tuple[str, ...]):
        self.frame_names = frame_names
        """The sensor frame's messages, in order."""
        self._kinds: dict[tuple[str, ...], np.ndarray] = {}
        self._out = np.empty(0, np.uint8)
        self._ends = np.empty(0, np.int64)

    def encode(self, names: tuple[str, ...], t_s: float, frame: SensorFrame, state: np.ndarray,
               mav, signer=None, status: np.ndarray | None = None) -> tuple[bytes, list[int]]:
        """Messages ``names`` (of KINDS) of the sensor frame ``frame``, the true ``state`` and
        the ``status`` vector (``status``; needed by STATUS_MESSAGES only) at t_s, numbered
        from ``mav``'s sequence (which then advances) with its ids, signed with a
        ``flightstack.core.signing.Signer`` when given: their frames joined, and where each
        ends."""
        kinds = self._kinds.get(names)
        if kinds is None:
            kinds = self._kinds[names] = self._plan(names)
        if status is None:
            if not STATUS_MESSAGES.isdisjoint(names):
                raise ValueError(f"{', '.join(sorted(STATUS_MESSAGES.intersection(names)))} "
                                 "need the status vector")
            status = _NO_STATUS
        seq = mav.seq
        mav.seq = (seq + len(names)) % 256
        end = _encode(kinds, frame.readings, state, status, t_s, seq, mav.srcSystem,
                      mav.srcComponent, 0 if signer is None else 1, _TEMPLATES, _ROWS, self._out,
                      self._ends)
        data = self._out[:end].tobytes()
        ends = self._ends[:len(names)].tolist()
        if signer is None:
            return data, ends
        signed, start = [], 0
        for stop in ends:
            unsigned = data[start:stop]
            signed.append(unsigned + signer.tail(unsigned))
            start = stop
        return b"".join(signed), list(itertools.accumulate(len(f) for f in signed))

    def _plan(self, names: tuple[str, ...]) -> np.ndarray:
        """The kernel's numbers of ``names``, with the output buffers grown to hold their
        frames (the kernel does not check bounds)."""
        kinds = np.array([KINDS.index(name) for name in names], np.int64)
        size = int(sum(_ROWS[k, 1] + HEADER_LEN + 2 for k in kinds))
        if size > len(self._out):
            self._out = np.empty(size, np.uint8)
        if len(kinds) > len(self._ends):
            self._ends = np.empty(len(kinds), np.int64)
        return kinds
