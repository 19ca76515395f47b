"""Every message the vehicle streams, encoded and framed from its status record by one
compiled call.

The layout the kernel writes is flightstack/core/messages.py's, derived from the message table
and pymavlink's definitions: per message its template (the constant fields), id, CRC extra,
and per element read from the status record (``flightstack.core.layout.STATUS``) its byte
offset, type and Unit. The kernel derives the record's derived fields (``messages.derive``),
copies each template, writes each element through ``messages.convert``, drops the payload's
trailing zeros (MAVLink 2), and writes the header and the X.25 checksum; a signed link gets
the signed flag in each header and each frame's signature appended here. The bytes are
pymavlink's packing of the table's builders (a unit test checks every message over random
records; only a value beyond its field's range differs, where pymavlink refuses it: a float
beyond float32's sent as ±inf, an integer field saturated, NaN sent as 0 in an integer field).

``messages.derive`` is compiled into the kernel, and numba's on-disk cache of the kernel is
keyed by this file alone: a change of ``derive`` comes with a change of this file, or a
cached kernel would go on deriving as before.
"""

from __future__ import annotations

import itertools

import numpy as np
from numba import njit

from flightstack.core import messages
from flightstack.core.messages import DERIVE_AT, FLOAT32, FLOAT64, LAYOUTS, derive

KINDS = tuple(LAYOUTS)
"""Message name of each of the kernel's numbers: every message of the table."""
HEADER_LEN = 10
"""MAVLink 2 header bytes before the payload."""
(M_TEMPLATE, M_LENGTH, M_ID, M_CRC_EXTRA, M_FIRST, M_END) = range(6)
"""Columns of the message rows: template offset, payload length, id, CRC extra, the first and
past-the-last of its element rows."""
E_OFFSET, E_CODE, E_INDEX = range(3)
"""Columns of the element rows: payload offset, type code, record offset (their Unit's
``convert`` arguments in the same row of the float table)."""


def _tables() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(templates joined, message rows, element rows, element Units' arguments), in KINDS
    order, from the message table's layouts."""
    templates, rows, elements, units, at = [], [], [], [], 0
    for kind in KINDS:
        layout = LAYOUTS[kind]
        cls = layout.message.msg_class
        rows.append((at, len(layout.template), cls.id, cls.crc_extra, len(elements),
                     len(elements) + len(layout.variables)))
        elements += [(v.offset, v.code, v.index) for v in layout.variables]
        units += [v.unit.params for v in layout.variables]
        templates.append(layout.template)
        at += len(layout.template)
    return (np.frombuffer(b"".join(templates), dtype=np.uint8).copy(), np.array(rows, np.int64),
            np.array(elements, np.int64).reshape(-1, 3),
            np.array(units, np.float64).reshape(-1, len(messages.Unit("", "").params)))


_TEMPLATES, _ROWS, _ELEMENTS, _UNITS = _tables()
_convert = messages.convert_compiled


@njit(cache=True)
def _uint(out, at, value, size):
    """Write an integer as the little-endian two's complement of ``size`` bytes at out[at]."""
    for k in range(size):
        out[at + k] = (value >> (8 * k)) & 0xFF


@njit(cache=True)
def _int(out, at, value, size, signed):
    """Write an integral float as a little-endian integer of ``size`` bytes at out[at],
    saturated to the field's range (NaN: 0)."""
    if value != value:
        number = 0
    else:
        bits = min(8 * size, 63)
        lo, hi = (-(2.0 ** (bits - 1)), 2.0 ** (bits - 1) - 1) if signed else (0.0, 2.0 ** bits - 1)
        number = int(min(max(value, lo), hi))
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
def _encode(kinds, record, derive_at, seq, system_id, component_id, incompat, templates, rows,
            elements, units, out, ends):
    """Derive the record (``messages.derive`` at ``derive_at``), then frame messages
    ``kinds`` into ``out`` one after another; ends[i] is where frame i ends. Each: header,
    the payload without trailing zeros (at least one byte), checksum. The layout comes as
    arguments, never compiled in: a changed table never meets a stale cached kernel."""
    derive(record, derive_at)
    f32 = np.empty(1, np.float32)
    f32_bytes = f32.view(np.uint8)
    f64 = np.empty(1, np.float64)
    f64_bytes = f64.view(np.uint8)
    at = 0
    for i in range(kinds.shape[0]):
        row = rows[kinds[i]]
        length = row[M_LENGTH]
        body = at + HEADER_LEN
        out[body:body + length] = templates[row[M_TEMPLATE]:row[M_TEMPLATE] + length]
        for e in range(row[M_FIRST], row[M_END]):
            code = elements[e, E_CODE]
            where = body + elements[e, E_OFFSET]
            u = units[e]
            value = _convert(record[elements[e, E_INDEX]], u[0], u[1], u[2], u[3], u[4], u[5],
                             u[6], u[7], code != FLOAT32 and code != FLOAT64)
            if code == FLOAT32:
                f32[0] = value
                out[where:where + 4] = f32_bytes
            elif code == FLOAT64:
                f64[0] = value
                out[where:where + 8] = f64_bytes
            else:
                _int(out, where, value, abs(code), code < 0)
        while length > 1 and out[body + length - 1] == 0:
            length -= 1
        out[at] = 0xFD
        out[at + 1] = length
        out[at + 2] = incompat
        out[at + 3] = 0
        out[at + 4] = (seq + i) & 0xFF
        out[at + 5] = system_id
        out[at + 6] = component_id
        _uint(out, at + 7, row[M_ID], 3)
        crc = _x25(out, at + 1, body + length, row[M_CRC_EXTRA])
        _uint(out, body + length, crc, 2)
        at = body + length + 2
        ends[i] = at
    return at


class TelemetryKernel:
    """Encodes a vehicle's messages (any of KINDS) from its status record: the API link's
    per-step sensor frame (a message set of ``flightstack.core.wire``) and the streams."""

    def __init__(self, frame_names: tuple[str, ...]):
        self.frame_names = frame_names
        """The sensor frame's messages, in order."""
        self._plans: dict[tuple[str, ...], tuple[np.ndarray, bool]] = {}
        self._out = np.empty(0, np.uint8)
        self._ends = np.empty(0, np.int64)

    def reads_vehicle(self, names: tuple[str, ...]) -> bool:
        """Some of the messages ``names`` read the vehicle's status (``messages.reads_vehicle``):
        it must be in the record before they are encoded."""
        return self._plan(names)[1]

    def encode(self, names: tuple[str, ...], record: np.ndarray, mav,
               signer=None) -> tuple[bytes, list[int]]:
        """Messages ``names`` of the status record (its derived fields written here),
        numbered from ``mav``'s sequence (which then advances) with its ids, signed with a
        ``flightstack.core.signing.Signer`` when given: their frames joined, and where each
        ends."""
        kinds = self._plan(names)[0]
        seq = mav.seq
        mav.seq = (seq + len(names)) % 256
        end = _encode(kinds, record, DERIVE_AT, seq, mav.srcSystem, mav.srcComponent,
                      0 if signer is None else 1, _TEMPLATES, _ROWS, _ELEMENTS, _UNITS,
                      self._out, self._ends)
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

    def _plan(self, names: tuple[str, ...]) -> tuple[np.ndarray, bool]:
        """The kernel's numbers of ``names`` and whether they read the vehicle's status, with
        the output buffers grown to hold their frames (the kernel does not check bounds)."""
        plan = self._plans.get(names)
        if plan is None:
            kinds = np.array([KINDS.index(name) for name in names], np.int64)
            plan = self._plans[names] = (kinds, any(map(messages.reads_vehicle, names)))
            size = int(sum(_ROWS[k, M_LENGTH] + HEADER_LEN + 2 for k in kinds))
            if size > len(self._out):
                self._out = np.empty(size, np.uint8)
            if len(kinds) > len(self._ends):
                self._ends = np.empty(len(kinds), np.int64)
        return plan
