"""The packed parameter file ``@PARAM/param.pck``, as PX4's mavlink_ftp_param.cpp serves it over
MAVLink FTP (ArduPilot's AP_Filesystem_Param format; docs/mavlink-peers.md §14).

A download is the parameter table in its index order (PX4's ``param_for_index`` over the used
parameters: here every parameter PARAM_REQUEST_LIST sends), packed at open as one snapshot, so
a parameter set during the transfer cannot change a later block. The query ``?start=N&count=N
&withdefaults=0|1`` selects a slice (count 0: to the end) and asks for the defaults of the
parameters that differ from theirs. All little-endian::

    header  u16 magic (0x671B, 0x671C with defaults)  u16 entries  u16 parameters in the table
    entry   [zero padding]  u8 type | flags << 4  u8 common | (suffix length - 1) << 4
            suffix (the name is the previous name's first `common` characters + suffix)
            value (4 bytes)  [default (4 bytes) when flag 0x10]

The padding keeps an entry's value (and default) inside one FTP data block. An upload is one
such file without defaults whose third header field is the file's length; its entries may also
be int8 and int16 (type 1, 2), which are widened as PX4 widens them.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from typing import NamedTuple

from flightstack.autopilot.paramtable import ParameterTable

PATH = "@PARAM/param.pck"
"""The file's path (PX4's ``kPath``); a query may follow after ``?``."""
MAGIC = 0x671B
"""Header magic of a file without defaults (the only one an upload may carry)."""
MAGIC_WITH_DEFAULTS = 0x671C
"""Header magic of a download with ``withdefaults=1``."""
HEADER = struct.Struct("<HHH")
"""magic, entries in the file, parameters in the table (a download) or file length (an upload)."""
TYPE_INT8, TYPE_INT16, TYPE_INT32, TYPE_FLOAT = 1, 2, 3, 4
"""Entry types (the low nibble of an entry's first byte); a download holds INT32 and FLOAT."""
VALUE_FORMATS = {TYPE_INT8: "<b", TYPE_INT16: "<h", TYPE_INT32: "<i", TYPE_FLOAT: "<f"}
"""How each entry type's value is laid out."""
FLAG_DEFAULT = 0x10
"""Entry flag: the parameter's default follows its value."""
NAME_MAX = 16
"""Longest parameter name (MAVLink's param_id)."""
COUNT_LIMIT = 65535
"""A query's count must stay below this (PX4's UINT16_MAX check)."""


class PckQuery(NamedTuple):
    """What a download's path asks for."""

    start: int
    """Index of the first parameter."""
    count: int
    """Parameters in the file (0: to the end of the table)."""
    with_defaults: bool
    """Add each non-default parameter's default."""


class PckEntry(NamedTuple):
    """One parameter of an uploaded file."""

    name: str
    """Its id (decoded as Latin-1, so any byte is a character)."""
    pck_type: int
    """TYPE_INT8 .. TYPE_FLOAT."""
    value: float
    """As the entry carries it (an int for the integer types)."""


class PckError(ValueError):
    """An uploaded file that is not a well-formed param.pck (the reason)."""


def is_param_path(path: str) -> bool:
    """``@PARAM/param.pck`` exactly, or followed by a query."""
    return path == PATH or path.startswith(PATH + "?")


def parse_query(path: str, used: int) -> PckQuery | None:
    """The query of a param.pck path, or None where PX4 refuses to open it: start beyond the
    table, count of COUNT_LIMIT or more, withdefaults other than 0 or 1 (unknown keys are
    ignored, a value that is no number reads as 0, as C's strtoul reads it)."""
    fields = {"start": 0, "count": 0, "withdefaults": 0}
    if "?" in path:
        for token in path.split("?", 1)[1].split("&"):
            key, equals, text = token.partition("=")
            if key in fields and equals:
                digits = text[:len(text) - len(text.lstrip("0123456789"))]
                fields[key] = int(digits) if digits else 0
    if (fields["start"] >= used or fields["count"] >= COUNT_LIMIT
            or fields["withdefaults"] > 1):
        return None
    return PckQuery(fields["start"], fields["count"], fields["withdefaults"] == 1)


def pack(params: ParameterTable, query: PckQuery, block_bytes: int) -> bytes:
    """The file a download of ``query`` reads now, its values padded so that none straddles a
    ``block_bytes`` block (PX4's ``pack``)."""
    end = len(params) if query.count == 0 else min(len(params), query.start + query.count)
    specs = params.specs[query.start:end]
    out = bytearray(HEADER.pack(MAGIC_WITH_DEFAULTS if query.with_defaults else MAGIC,
                                len(specs), len(params)))
    previous = ""
    for spec in specs:
        value = _value_bytes(params[spec.name], spec.integer)
        default = _value_bytes(spec.default, spec.integer)
        with_default = query.with_defaults and value != default
        common, suffix = _name_parts(previous, spec.name)
        entry = (bytes([(TYPE_INT32 if spec.integer else TYPE_FLOAT)
                        | (FLAG_DEFAULT if with_default else 0),
                        common | (len(suffix) - 1) << 4])
                 + suffix.encode("ascii") + value + (default if with_default else b""))
        data_bytes = len(value) + (len(default) if with_default else 0)
        overhang = (len(out) + len(entry)) % block_bytes
        if 0 < overhang < data_bytes:
            out += bytes(data_bytes - overhang)
        out += entry
        previous = spec.name
    return bytes(out)


def _value_bytes(value: float, integer: bool) -> bytes:
    """A value's four bytes as PARAM_VALUE carries them (int32 or float32)."""
    return struct.pack("<i", int(value)) if integer else struct.pack("<f", value)


def _name_parts(previous: str, name: str) -> tuple[int, str]:
    """(characters shared with the previous name, the rest); the rest is never empty, so a
    name that is a prefix of the previous one shares one character less (PX4's ``pack``)."""
    common = 0
    while common < min(len(previous), len(name)) and previous[common] == name[common]:
        common += 1
    if common == len(name):
        common -= 1
    return common, name[common:]


@dataclass
class PckUpload:
    """An upload being written: its bytes so far, with PX4's write rules (a rewrite of bytes
    already written is accepted, a hole is not, nor a header other than ``MAGIC`` or bytes
    beyond the length the header declares); the first refused write fails the upload."""

    data: bytearray = field(default_factory=bytearray)
    """The file's bytes received in order."""
    failed: str = ""
    """Why a write was refused ('' while none was)."""

    def write(self, offset: int, chunk: bytes) -> bool:
        """Take a WriteFile's bytes at offset; False once the upload has failed."""
        if self.failed:
            return False
        end = offset + len(chunk)
        if end > len(self.data):
            if offset > len(self.data):
                self.failed = f"a write at {offset} leaves a hole after {len(self.data)} bytes"
                return False
            self.data += chunk[len(self.data) - offset:]
        if len(self.data) >= HEADER.size:
            magic, _, length = HEADER.unpack_from(self.data)
            if magic != MAGIC:
                self.failed = f"magic 0x{magic:04X}, not 0x{MAGIC:04X} (no defaults)"
            elif len(self.data) > length:
                self.failed = f"more than the {length} bytes its header declares"
        return not self.failed

    def entries(self) -> list[PckEntry]:
        """The complete file's entries; PckError unless it is well-formed (PX4's
        ``finish_write``: every entry whole, no flags, as many as the header says, as long as
        it says)."""
        if self.failed:
            raise PckError(self.failed)
        data = bytes(self.data)
        if len(data) < HEADER.size:
            raise PckError(f"{len(data)} bytes, shorter than the header")
        _, count, length = HEADER.unpack_from(data)
        if length != len(data):
            raise PckError(f"{len(data)} bytes, the header declares {length}")
        entries: list[PckEntry] = []
        previous, i = "", HEADER.size
        while i < len(data):
            if data[i] == 0:
                i += 1
                continue
            entry, i = _entry_at(data, i, previous)
            entries.append(entry)
            previous = entry.name
        if len(entries) != count:
            raise PckError(f"{len(entries)} entries, the header declares {count}")
        return entries


def _entry_at(data: bytes, i: int, previous: str) -> tuple[PckEntry, int]:
    """The entry starting at data[i] (not padding) and the offset after it."""
    if i + 2 > len(data):
        raise PckError(f"entry at {i} truncated")
    pck_type, flags = data[i] & 0x0F, data[i] >> 4
    common, name_len = data[i + 1] & 0x0F, (data[i + 1] >> 4) + 1
    if flags or pck_type not in VALUE_FORMATS:
        raise PckError(f"entry at {i}: type byte 0x{data[i]:02X}")
    if common > len(previous) or common + name_len > NAME_MAX:
        raise PckError(f"entry at {i}: name of {common} + {name_len} characters")
    value_format = VALUE_FORMATS[pck_type]
    start = i + 2 + name_len
    end = start + struct.calcsize(value_format)
    if end > len(data):
        raise PckError(f"entry at {i} truncated")
    name = previous[:common] + data[i + 2:start].decode("latin-1")
    return PckEntry(name, pck_type, struct.unpack_from(value_format, data, start)[0]), end


def entry_value(entry: PckEntry, integer: bool) -> float:
    """An uploaded entry's value for a parameter of that type, as PX4's ``apply_entry``
    converts it: a float truncated toward zero for an integer parameter, an integer rounded
    to float32 for a float one (a non-finite float stays so, for the table to refuse)."""
    value = entry.value
    if integer:
        return float(math.trunc(value)) if math.isfinite(value) else value
    return struct.unpack("<f", struct.pack("<f", value))[0]
