"""ULog, PX4's flight log format (.ulg), written as the flight goes.

What PX4's logger writes and pyulog reads (PX4's docs "ULog File Format"; pyulog/core.py): a
16-byte header (magic, version, start time in µs), then the definitions section (flag bits 'B',
formats 'F', information 'I', parameters 'P'), then the data section: subscriptions 'A', data
'D', logged strings 'L', changed parameters 'P' and dropouts 'O'. Every message is a 3-byte
header (uint16 size of what follows, uint8 type) and its body, little-endian. The writer
appends messages to one buffer and writes it in one call (``flush``, a batch of data
messages last), so that a vehicle killed mid-flight leaves a file readable up to its last
complete message.

Formats are packed, without PX4's alignment padding (which a reader needs not: pyulog reads
the fields as listed).
"""

from __future__ import annotations

import struct
from typing import BinaryIO, NamedTuple

import numpy as np
from numba import njit

MAGIC = b"ULog\x01\x12\x35"
"""The header's first 7 bytes."""
VERSION = 1
"""The file format version (the flag bits message follows the header)."""
LOG_LEVELS = {"EMERG": 0, "ALERT": 1, "CRIT": 2, "ERR": 3, "WARNING": 4, "NOTICE": 5,
              "INFO": 6, "DEBUG": 7}
"""The logged strings' levels (syslog's, as PX4's and MAV_SEVERITY's)."""
TYPES = {"uint64_t": "<u8", "int64_t": "<i8", "uint32_t": "<u4", "int32_t": "<i4",
         "uint16_t": "<u2", "int16_t": "<i2", "uint8_t": "u1", "int8_t": "i1", "bool": "u1",
         "float": "<f4", "double": "<f8"}
"""ULog's field types and their numpy little-endian codes."""
STRUCT_CODES = {"uint64_t": "Q", "int64_t": "q", "uint32_t": "I", "int32_t": "i",
                "uint16_t": "H", "int16_t": "h", "uint8_t": "B", "int8_t": "b", "bool": "?",
                "float": "f", "double": "d"}
"""ULog's field types and their struct codes (packed, little-endian)."""

_HEADER = struct.Struct("<HB")
_DATA_HEADER = struct.Struct("<HBH")
_LOGGING = struct.Struct("<HBBQ")
_DROPOUT = struct.Struct("<HBH")


class Field(NamedTuple):
    """One field of a topic's format."""

    type: str
    """ULog type (a key of TYPES)."""
    name: str
    """PX4's field name."""
    count: int = 1
    """Array length (1: a scalar)."""

    def spec(self) -> str:
        """The field as the format message spells it ('float[3] xyz')."""
        array = f"[{self.count}]" if self.count > 1 else ""
        return f"{self.type}{array} {self.name}"


class Topic(NamedTuple):
    """A logged topic: PX4's uORB topic name and its fields (``timestamp`` first)."""

    name: str
    """The topic's name (also its format's)."""
    fields: tuple[Field, ...]
    """Its fields, in order."""

    @property
    def size(self) -> int:
        """Scalar values in one message."""
        return sum(f.count for f in self.fields)


class Block:
    """Several topics' data messages for many steps at once, from a matrix of values (a row
    per step) in which each field element is a column or a constant, and which of a step's
    topics are logged (each topic by one of a few flags). One compiled call writes the whole
    batch: each logged message is its template (header and constants, encoded once) with its
    variable elements cast in place, so a batch costs one call whatever its topics and
    steps."""

    def __init__(self, topics: tuple[Topic, ...], msg_ids: tuple[int, ...],
                 sources: dict[tuple[str, str], tuple[int | float, ...]],
                 flags: tuple[int, ...]):
        header = bytearray()
        spans, elements = [], []
        for topic, msg_id, flag in zip(topics, msg_ids, flags, strict=True):
            body = sum(np.dtype(TYPES[f.type]).itemsize * f.count for f in topic.fields)
            start = len(header)
            header += _DATA_HEADER.pack(body + 2, ord("D"), msg_id) + bytes(body)
            byte = _DATA_HEADER.size
            first = len(elements)
            for f in topic.fields:
                code = TYPES[f.type]
                width = np.dtype(code).itemsize
                source = sources[topic.name, f.name]
                if len(source) != f.count:
                    raise ValueError(f"{topic.name}.{f.name}: {len(source)} sources for "
                                     f"{f.count} values")
                for k, element in enumerate(source):
                    at = byte + k * width
                    if isinstance(element, int):
                        elements.append((at, element, _KERNEL_TYPES.index(code)))
                    else:
                        header[start + at:start + at + width] = np.array(element,
                                                                         code).tobytes()
                byte += width * f.count
            spans.append((start, len(header), first, len(elements), flag))
        self.size = len(header)
        """Bytes of one step's messages, every topic logged."""
        self._template = np.frombuffer(bytes(header), np.uint8).copy()
        self._spans = np.array(spans, np.int64).reshape(-1, 5)
        self._elements = np.array(elements, np.int64).reshape(-1, 3)
        self._out = np.empty(0, np.uint8)

    def encode(self, values: np.ndarray, logged: np.ndarray, n: int) -> memoryview:
        """The messages of the first n steps of ``values`` (steps by columns), step by step,
        of the topics whose flag (``flags``: a column of ``logged``, steps by flags) is set;
        NaN and out-of-range values of integer fields are the caller's to avoid. The bytes
        are valid until the next call."""
        if len(self._out) < n * self.size:
            self._out = np.empty(n * self.size, np.uint8)
        end = _encode(values, n, logged, self._template, self._spans, self._elements,
                      self._out)
        return memoryview(self._out[:end])


_KERNEL_TYPES = ("<u8", "<i8", "<u4", "<i4", "<u2", "<i2", "u1", "i1", "<f4", "<f8")
"""The numpy codes of TYPES in the order ``_encode`` numbers them."""


@njit(cache=True)
def _encode(values, n, logged, template, spans, elements, out):
    """Block.encode's loop: for each of the n steps, the templates of its logged topics
    copied, each run of topics adjacent in the template in one copy, then each variable
    element (byte offset, column, type: _KERNEL_TYPES) cast into them, its bytes stored one
    by one (the offsets are not aligned); the bytes' end. Byte indices are unsigned, so that
    numba leaves out its negative-index wraparound and the copies compile to block moves."""
    scratch = np.zeros(8, np.uint8)
    u8, i8 = scratch.view(np.uint64), scratch.view(np.int64)
    u4, i4, f4 = scratch[:4].view(np.uint32), scratch[:4].view(np.int32), \
        scratch[:4].view(np.float32)
    u2, i2 = scratch[:2].view(np.uint16), scratch[:2].view(np.int16)
    f8 = scratch.view(np.float64)
    end = 0
    for i in range(n):
        run_start = run_stop = 0
        at_out = end
        for t in range(spans.shape[0]):
            if not logged[i, spans[t, 4]]:
                continue
            if spans[t, 0] != run_stop:
                _copy(out, at_out, template, run_start, run_stop)
                at_out += run_stop - run_start
                run_start = spans[t, 0]
            run_stop = spans[t, 1]
        _copy(out, at_out, template, run_start, run_stop)
        row = values[i]
        for t in range(spans.shape[0]):
            if not logged[i, spans[t, 4]]:
                continue
            for e in range(spans[t, 2], spans[t, 3]):
                at, v, kind = np.uint64(end + elements[e, 0]), row[elements[e, 1]], elements[e, 2]
                if kind == 8:
                    f4[0] = np.float32(v)
                    width = 4
                elif kind == 9:
                    f8[0] = v
                    width = 8
                elif kind == 0:
                    u8[0] = np.uint64(v)
                    width = 8
                elif kind == 1:
                    i8[0] = np.int64(v)
                    width = 8
                elif kind == 2:
                    u4[0] = np.uint32(v)
                    width = 4
                elif kind == 3:
                    i4[0] = np.int32(v)
                    width = 4
                elif kind == 4:
                    u2[0] = np.uint16(v)
                    width = 2
                elif kind == 5:
                    i2[0] = np.int16(v)
                    width = 2
                elif kind == 6:
                    scratch[0] = np.uint8(v)
                    width = 1
                else:
                    scratch[0] = np.uint8(np.int8(v))
                    width = 1
                for k in range(np.uint64(width)):
                    out[at + k] = scratch[k]
            end += spans[t, 1] - spans[t, 0]
    return end


@njit(cache=True, inline="always")
def _copy(out, at, template, start, stop):
    """template[start:stop] to out from byte ``at`` (unsigned indices, as in ``_encode``)."""
    to, source = np.uint64(at), np.uint64(start)
    for j in range(np.uint64(stop - start)):
        out[to + j] = template[source + j]


class Packer:
    """One topic's data message packed by one struct from its values in field order
    (integers as int, arrays flattened): for the topics logged as they happen, one message
    at a time."""

    def __init__(self, topic: Topic, msg_id: int):
        codes = "".join(STRUCT_CODES[f.type] * f.count for f in topic.fields)
        self._struct = struct.Struct("<HBH" + codes)
        self._header = (self._struct.size - _HEADER.size, ord("D"), msg_id)

    def pack(self, *values) -> bytes:
        """The message of ``values``."""
        return self._struct.pack(*self._header, *values)


class UlogWriter:
    """Writes one .ulg: ``begin`` the definitions and subscriptions, then per step ``data``,
    ``text`` and ``parameter`` into a buffer that ``flush`` writes at once; a write that fails
    (a full disk) drops what was buffered and the next one that succeeds starts with a dropout
    message of the time lost."""

    def __init__(self, file: BinaryIO):
        self.file = file
        self.msg_ids: dict[str, int] = {}
        """Topic name -> its subscription's msg_id."""
        self.lost_since_us: int | None = None
        """When the first write that failed was (None: none failed since the last success)."""
        self._buffer = bytearray()

    def begin(self, start_us: int, info: dict[str, str | int],
              parameters: list[tuple[str, float, bool]], topics: tuple[Topic, ...]) -> None:
        """Header, flag bits, one format per topic, the information, every parameter (name,
        value, integer: int32_t or float as PX4's), then one subscription per topic."""
        out = bytearray(MAGIC + bytes((VERSION,)) + struct.pack("<Q", start_us))
        out += _message("B", bytes(16) + bytes(24))
        for topic in topics:
            spec = f"{topic.name}:" + "".join(f"{f.spec()};" for f in topic.fields)
            out += _message("F", spec.encode())
        for key, value in info.items():
            out += _message("I", _key_value(key, value))
        for name, value, integer in parameters:
            out += _message("P", _parameter(name, value, integer))
        for topic in topics:
            msg_id = self.msg_ids[topic.name] = len(self.msg_ids)
            out += _message("A", struct.pack("<BH", 0, msg_id) + topic.name.encode())
        self._buffer += out
        self.flush(start_us)

    def data(self, encoded: bytes | memoryview) -> None:
        """Data messages (``Block.encode``'s, ``Packer.pack``'s)."""
        self._buffer += encoded

    def text(self, level: int, t_us: int, text: str) -> None:
        """A logged string ('L': level, timestamp, text)."""
        body = text.encode()
        self._buffer += _LOGGING.pack(9 + len(body), ord("L"), level, t_us) + body

    def parameter(self, name: str, value: float, integer: bool) -> None:
        """A parameter's new value ('P' in the data section)."""
        self._buffer += _message("P", _parameter(name, value, integer))

    def flush(self, t_us: int, last: bytes | memoryview = b"") -> None:
        """Write what is buffered, then ``last`` (data messages: written as they are, without a
        copy, when nothing is buffered), in one call and push it to the OS; after failed
        writes, a dropout message of the time since the first of them goes first."""
        if self.lost_since_us is not None:
            lost_ms = min((t_us - self.lost_since_us) // 1000, 0xFFFF)
            self._buffer[:0] = _DROPOUT.pack(2, ord("O"), lost_ms)
        if self._buffer:
            self._buffer += last
        try:
            self.file.write(self._buffer or last)
            self.file.flush()
        except OSError:
            if self.lost_since_us is None:
                self.lost_since_us = t_us
        else:
            self.lost_since_us = None
        self._buffer.clear()

    def close(self) -> None:
        """Close the file."""
        self.file.close()


def _message(kind: str, body: bytes) -> bytes:
    """A message: its 3-byte header and its body."""
    return _HEADER.pack(len(body), ord(kind)) + body


def _key_value(key: str, value: str | int) -> bytes:
    """An information message's body: 'char[n] key' and the text, or 'int32_t key' and the
    number."""
    if isinstance(value, str):
        data = value.encode()
        spec, raw = f"char[{len(data)}] {key}", data
    else:
        spec, raw = f"int32_t {key}", struct.pack("<i", value)
    spec_bytes = spec.encode()
    return bytes((len(spec_bytes),)) + spec_bytes + raw


def _parameter(name: str, value: float, integer: bool) -> bytes:
    """A parameter message's body, as PX4's: 'int32_t NAME' or 'float NAME' and the value."""
    spec = f"{'int32_t' if integer else 'float'} {name}".encode()
    raw = struct.pack("<i", int(value)) if integer else struct.pack("<f", value)
    return bytes((len(spec),)) + spec + raw
