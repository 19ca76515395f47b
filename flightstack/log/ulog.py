"""ULog, PX4's flight log format (.ulg), written as the flight goes.

What PX4's logger writes and pyulog reads (PX4's docs "ULog File Format"; pyulog/core.py): a
16-byte header (magic, version, start time in µs), then the definitions section (flag bits 'B',
formats 'F', information 'I', parameters 'P'), then the data section: subscriptions 'A', data
'D', logged strings 'L', changed parameters 'P' and dropouts 'O'. Every message is a 3-byte
header (uint16 size of what follows, uint8 type) and its body, little-endian. The writer
appends messages to one buffer and writes it in one call (``flush``), so that a
vehicle killed mid-flight leaves a file readable up to its last complete message.

Formats are packed, without PX4's alignment padding (which a reader needs not: pyulog reads
the fields as listed).
"""

from __future__ import annotations

import struct
from typing import BinaryIO, NamedTuple

import numpy as np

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
    """Several topics' data messages encoded from one float64 vector of values (each topic's
    fields' values in order, topics in order): per ULog type, one gather and one cast, so a
    step's messages cost a few numpy calls whatever their number."""

    def __init__(self, topics: tuple[Topic, ...], msg_ids: tuple[int, ...]):
        self.topics = topics
        self.size = sum(t.size for t in topics)
        """Length of the values vector."""
        self.offsets: dict[tuple[str, str], slice] = {}
        """(topic, field) -> its values' slice."""
        header, kinds, at, byte = bytearray(), {}, 0, 0
        for topic, msg_id in zip(topics, msg_ids, strict=True):
            body = sum(np.dtype(TYPES[f.type]).itemsize * f.count for f in topic.fields)
            start = len(header)
            header += _DATA_HEADER.pack(body + 2, ord("D"), msg_id) + bytes(body)
            byte = start + _DATA_HEADER.size
            for f in topic.fields:
                self.offsets[topic.name, f.name] = slice(at, at + f.count)
                code = TYPES[f.type]
                width = np.dtype(code).itemsize
                slots, starts = kinds.setdefault(code, ([], []))
                slots.extend(range(at, at + f.count))
                starts.extend(range(byte, byte + width * f.count, width))
                at, byte = at + f.count, byte + width * f.count
        self._template = np.frombuffer(bytes(header), np.uint8).copy()
        self._groups = [(np.dtype(code), np.array(slots, np.intp),
                         (np.array(starts, np.intp)[:, None]
                          + np.arange(np.dtype(code).itemsize)).ravel())
                        for code, (slots, starts) in kinds.items()]

    def fix(self, values: np.ndarray, slots) -> None:
        """Encode the values at ``slots`` once, for good: they are the same every step (a
        constant's), and ``encode`` leaves them out."""
        self.encode(values)
        fixed = np.zeros(self.size, bool)
        fixed[list(slots)] = True
        groups = []
        for dtype, slot, at in self._groups:
            keep = ~fixed[slot]
            if keep.any():
                width = dtype.itemsize
                groups.append((dtype, slot[keep], at.reshape(-1, width)[keep].ravel()))
        self._groups = groups

    def encode(self, values: np.ndarray) -> bytes:
        """The topics' data messages of ``values`` (NaN and out-of-range values of integer
        fields are the caller's to avoid)."""
        out = self._template
        for dtype, slots, at in self._groups:
            out[at] = values[slots].astype(dtype).view(np.uint8)
        return out.tobytes()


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

    def data(self, encoded: bytes) -> None:
        """Data messages (``Block.encode``)."""
        self._buffer += encoded

    def text(self, level: int, t_us: int, text: str) -> None:
        """A logged string ('L': level, timestamp, text)."""
        body = text.encode()
        self._buffer += _LOGGING.pack(9 + len(body), ord("L"), level, t_us) + body

    def parameter(self, name: str, value: float, integer: bool) -> None:
        """A parameter's new value ('P' in the data section)."""
        self._buffer += _message("P", _parameter(name, value, integer))

    def flush(self, t_us: int) -> None:
        """Write what is buffered in one call and push it to the OS; after failed writes, a
        dropout message of the time since the first of them goes first."""
        if self.lost_since_us is not None:
            lost_ms = min((t_us - self.lost_since_us) // 1000, 0xFFFF)
            self._buffer[:0] = _DROPOUT.pack(2, ord("O"), lost_ms)
        try:
            self.file.write(self._buffer)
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
