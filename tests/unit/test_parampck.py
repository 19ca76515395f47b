"""The packed parameter file (flightstack/mavlink/parampck.py) against a decoder written from
PX4's MavlinkFtpParamTest.cpp and test_param_ftp.py: names, types, values and defaults bit for
bit, the query, the padding, and the upload's rules."""

from __future__ import annotations

import struct
from typing import NamedTuple

import pytest

from flightstack.autopilot.paramtable import ParameterTable, param_specs
from flightstack.mavlink import parampck
from flightstack.mavlink.parampck import PckEntry, PckError, PckQuery, PckUpload

BLOCK = 239


class Decoded(NamedTuple):
    """One entry as a client reads it."""

    name: str
    pck_type: int
    value_bits: int
    default_bits: int | None
    common: int
    value_offset: int


def decode(data: bytes) -> tuple[int, int, int, list[Decoded]]:
    """(magic, num, total, entries): zero bytes where a header byte is due are padding."""
    magic, num, total = struct.unpack_from("<HHH", data)
    entries, previous, i = [], "", 6
    while i < len(data):
        if data[i] == 0:
            i += 1
            continue
        pck_type, has_default = data[i] & 0x0F, bool(data[i] & 0x10)
        common, name_len = data[i + 1] & 0x0F, (data[i + 1] >> 4) + 1
        assert common <= len(previous) and common + name_len <= 16
        name = previous[:common] + data[i + 2:i + 2 + name_len].decode("ascii")
        i += 2 + name_len
        value_offset = i
        (value,) = struct.unpack_from("<I", data, i)
        i += 4
        default = None
        if has_default:
            (default,) = struct.unpack_from("<I", data, i)
            i += 4
        entries.append(Decoded(name, pck_type, value, default, common, value_offset))
        previous = name
    assert len(entries) == num
    return magic, num, total, entries


def bits(value: float, integer: bool) -> int:
    return struct.unpack("<I", struct.pack("<i" if integer else "<f",
                                           int(value) if integer else value))[0]


@pytest.fixture
def table() -> ParameterTable:
    return ParameterTable(param_specs(system_id=1, seed=0))


def test_download_is_the_table_in_order_bit_for_bit(table):
    magic, num, total, entries = decode(parampck.pack(table, PckQuery(0, 0, False), BLOCK))
    assert (magic, num, total) == (0x671B, len(table), len(table))
    assert [e.name for e in entries] == [spec.name for spec in table.specs]
    for entry, spec in zip(entries, table.specs, strict=True):
        assert entry.pck_type == (3 if spec.integer else 4), spec.name
        assert entry.value_bits == bits(table[spec.name], spec.integer), spec.name
        assert entry.default_bits is None
    assert max(e.common for e in entries) > 0  # names share their prefixes


def test_withdefaults_flags_exactly_the_changed_parameters(table):
    assert table.set("MPC_XY_P", 1.5) == "" and table.set("RTL_TYPE", 2) == ""
    magic, _, _, entries = decode(parampck.pack(table, PckQuery(0, 0, True), BLOCK))
    assert magic == 0x671C
    flagged = {e.name: e for e in entries if e.default_bits is not None}
    assert set(flagged) == {"MPC_XY_P", "RTL_TYPE"}
    assert flagged["MPC_XY_P"].value_bits == bits(1.5, False)
    assert flagged["MPC_XY_P"].default_bits == bits(0.95, False)
    assert flagged["RTL_TYPE"].default_bits == bits(0, True)
    _, _, _, plain = decode(parampck.pack(table, PckQuery(0, 0, False), BLOCK))
    assert all(e.default_bits is None for e in plain)


@pytest.mark.parametrize("query", [PckQuery(0, 0, False), PckQuery(0, 0, True)])
@pytest.mark.parametrize("block", [16, BLOCK])
def test_no_value_straddles_a_block(table, query, block):
    for name in ("MPC_XY_P", "COM_OF_LOSS_T", "GF_ACTION", "SIM_SEED"):
        spec = table.spec(table.index(name))
        table.set(name, spec.default + 1)
    _, _, _, entries = decode(parampck.pack(table, query, block))
    for e in entries:
        end = e.value_offset + (8 if e.default_bits is not None else 4) - 1
        assert e.value_offset // block == end // block, (e.name, block)


def test_start_and_count_select_a_slice(table):
    _, num, total, entries = decode(parampck.pack(table, PckQuery(2, 3, False), BLOCK))
    assert (num, total) == (3, len(table))
    assert [e.name for e in entries] == [spec.name for spec in table.specs[2:5]]
    assert entries[0].common == 0
    _, num, _, entries = decode(parampck.pack(table, PckQuery(len(table) - 1, 0, False), BLOCK))
    assert num == 1 and entries[0].name == table.specs[-1].name


@pytest.mark.parametrize("path, expected", [
    ("@PARAM/param.pck", PckQuery(0, 0, False)),
    ("@PARAM/param.pck?withdefaults=1", PckQuery(0, 0, True)),
    ("@PARAM/param.pck?start=1&count=2&withdefaults=1", PckQuery(1, 2, True)),
    ("@PARAM/param.pck?unknown=1", PckQuery(0, 0, False)),
    ("@PARAM/param.pck?start=abc", PckQuery(0, 0, False)),
    ("@PARAM/param.pck?withdefaults=2", None),
    ("@PARAM/param.pck?count=65535", None),
    ("@PARAM/param.pck?start=100000", None),
    ("@PARAM/param.pck?start=10", None),
])
def test_query_as_px4_reads_it(path, expected):
    assert parampck.parse_query(path, used=10) == expected


def test_param_path():
    assert parampck.is_param_path("@PARAM/param.pck")
    assert parampck.is_param_path("@PARAM/param.pck?withdefaults=1")
    assert not parampck.is_param_path("@PARAM/param.pckx")
    assert not parampck.is_param_path("@PARAM/other")
    assert not parampck.is_param_path("/fs/microsd/param.pck")


def encode(entries: list[tuple[int, str, bytes]], magic: int = 0x671B) -> bytes:
    """An upload: (type, name, value bytes) entries, names prefix-compressed."""
    body, previous = b"", ""
    for pck_type, name, value in entries:
        common = 0
        while common < min(len(name), len(previous)) and name[common] == previous[common]:
            common += 1
        body += bytes([pck_type, common | (len(name) - common - 1) << 4])
        body += name[common:].encode() + value
        previous = name
    return struct.pack("<HHH", magic, len(entries), 6 + len(body)) + body


def upload(data: bytes, chunk: int = BLOCK) -> PckUpload:
    u = PckUpload()
    for offset in range(0, len(data), chunk):
        u.write(offset, data[offset:offset + chunk])
    return u


def test_upload_entries_of_every_type_and_prefixes():
    data = encode([(4, "MPC_XY_P", struct.pack("<f", 1.5)), (1, "MPC_XY_Q", b"\xff"),
                   (2, "SYS_HITL", struct.pack("<h", -300)),
                   (3, "SYS_AUTOSTART", struct.pack("<i", 4002))])
    assert upload(data, 8).entries() == [
        PckEntry("MPC_XY_P", 4, 1.5), PckEntry("MPC_XY_Q", 1, -1),
        PckEntry("SYS_HITL", 2, -300), PckEntry("SYS_AUTOSTART", 3, 4002)]


def test_upload_accepts_a_retried_write_and_padding():
    data = encode([(4, "ABCDEFGHIJKLMNOP", struct.pack("<f", 8.0))])
    padded = data[:6] + b"\0\0" + data[6:]
    padded = padded[:4] + struct.pack("<H", len(padded)) + padded[6:]
    u = PckUpload()
    assert u.write(0, padded[:6]) and u.write(0, padded[:6])  # the header again
    assert u.write(6, padded[6:])
    assert u.entries() == [PckEntry("ABCDEFGHIJKLMNOP", 4, 8.0)]


@pytest.mark.parametrize("corrupt", [
    lambda d: d[:-3],                                          # truncated: length mismatch
    lambda d: d[:2] + struct.pack("<H", 3) + d[4:],            # count says 3
    lambda d: d[:6] + bytes([0x14]) + d[7:],                   # a flag set
    lambda d: d[:6] + bytes([0x07]) + d[7:],                   # type 7
    lambda d: d[:7] + bytes([0x0F | d[7] & 0xF0]) + d[8:],     # common beyond the previous name
    lambda d: d[:4],                                           # no header
])
def test_upload_malformed_is_refused(corrupt):
    data = encode([(3, "SYS_HITL", struct.pack("<i", 2)), (3, "SYS_AUTOSTART", b"\1\0\0\0")])
    u = upload(corrupt(data))
    with pytest.raises(PckError):
        u.entries()


def test_upload_refuses_defaults_magic_holes_and_overrun():
    data = encode([(4, "MPC_XY_P", struct.pack("<f", 1.0))], magic=0x671C)
    u = PckUpload()
    assert not u.write(0, data) and "magic" in u.failed
    with pytest.raises(PckError):
        u.entries()
    u = PckUpload()
    assert not u.write(3, data)  # a hole
    assert not u.write(0, data)  # failed for good
    good = encode([(4, "MPC_XY_P", struct.pack("<f", 1.0))])
    assert not PckUpload().write(0, good + b"\0")  # beyond the declared length


def test_entry_values_convert_as_px4_converts_them():
    assert parampck.entry_value(PckEntry("X", 4, -2.75), integer=True) == -2.0
    assert parampck.entry_value(PckEntry("X", 3, 16777217), integer=False) == 16777216.0
    assert parampck.entry_value(PckEntry("X", 1, -1), integer=True) == -1.0
    nan = parampck.entry_value(PckEntry("X", 4, float("nan")), integer=True)
    assert nan != nan
