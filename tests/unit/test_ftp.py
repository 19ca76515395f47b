"""The MAVLink FTP server of a link (flightstack/mavlink/ftp.py), request by request as MAVSDK's
mavlink_ftp_client.cpp and PX4's mavlink_ftp.cpp exchange them: sessions, reads, bursts,
uploads, NAK codes, the resend cache, the idle close, and random payloads."""

from __future__ import annotations

import errno
import struct
import zlib

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from flightstack.autopilot.paramtable import ParameterTable, param_specs
from flightstack.mavlink import parampck
from flightstack.mavlink.ftp import (
    BURST_BYTES,
    DATA_BYTES,
    IDLE_S,
    LIST_DIRECTORY_WITH_TIME,
    MAX_SESSIONS,
    PAYLOAD_BYTES,
    FtpPayload,
    FtpServer,
)

CLIENT = (245, 190)
"""MAVSDK's system and component as a ground station."""
PATH = "@PARAM/param.pck?withdefaults=1"
ACK, NAK = mavlink.MAV_FTP_OPCODE_ACK, mavlink.MAV_FTP_OPCODE_NAK


class Vehicle:
    """A table, a server and what it applied."""

    def __init__(self):
        self.params = ParameterTable(param_specs(system_id=1, seed=0))
        self.applied: list[list[parampck.PckEntry]] = []
        self.now_s = 100.0
        self.server = FtpServer(self.params, self.applied.append, clock=lambda: self.now_s)
        self.seq = 0

    def ask(self, opcode, data=b"", session=0, offset=0, size=None, sender=CLIENT, seq=None):
        """The replies to one request (sequence numbers as MAVSDK counts them)."""
        if seq is None:
            self.seq += 1
            seq = self.seq
        request = FtpPayload(seq, session, opcode, len(data) if size is None else size, 0, 0,
                             offset, data.ljust(DATA_BYTES, b"\0"))
        return self.server.handle(FtpPayload.decode(request.encode()), sender)

    def one(self, *args, **kwargs) -> FtpPayload:
        replies = self.ask(*args, **kwargs)
        assert len(replies) == 1, replies
        return replies[0]


def path(text: str) -> bytes:
    return text.encode() + b"\0"


def nak(reply: FtpPayload) -> tuple[int, ...]:
    assert reply.opcode == NAK, reply
    return tuple(reply.data[:reply.size])


@pytest.fixture
def v() -> Vehicle:
    return Vehicle()


def test_payload_round_trip_and_mavlink_frame():
    p = FtpPayload(65535, 1, 5, 3, 4, 1, 123456, b"abc".ljust(DATA_BYTES, b"\0"))
    assert len(p.encode()) == PAYLOAD_BYTES and FtpPayload.decode(p.encode()) == p
    assert FtpPayload.decode(p.encode()[:14]).data[:3] == b"ab\0"  # trimmed: zero-padded
    msg = mavlink.MAVLink_file_transfer_protocol_message(0, 245, 190, list(p.encode()))
    frame = msg.pack(mavlink.MAVLink(None, 1, 1))
    assert bytes(mavlink.MAVLink(None).decode(bytearray(frame)).payload) == p.encode()


def test_download_by_reads_is_the_packed_table(v):
    opened = v.one(mavlink.MAV_FTP_OPCODE_OPENFILERO, path(PATH))
    expected = parampck.pack(v.params, parampck.PckQuery(0, 0, True), DATA_BYTES)
    assert (opened.opcode, opened.req_opcode, opened.session, opened.seq) == (
        ACK, mavlink.MAV_FTP_OPCODE_OPENFILERO, 0, v.seq + 1)
    assert struct.unpack("<I", opened.data[:4])[0] == len(expected)
    got = b""
    while True:
        reply = v.one(mavlink.MAV_FTP_OPCODE_READFILE, session=0, offset=len(got),
                      size=DATA_BYTES)
        if reply.opcode == NAK:
            assert nak(reply) == (mavlink.MAV_FTP_ERR_EOF,)
            break
        assert reply.offset == len(got) and reply.seq == v.seq + 1
        got += reply.data[:reply.size]
    assert got == expected
    assert v.one(mavlink.MAV_FTP_OPCODE_TERMINATESESSION).opcode == ACK
    assert nak(v.one(mavlink.MAV_FTP_OPCODE_READFILE, size=10)) == (
        mavlink.MAV_FTP_ERR_INVALIDSESSION,)


def test_burst_sends_the_rest_then_eof(v):
    v.one(mavlink.MAV_FTP_OPCODE_OPENFILERO, path(PATH))
    expected = parampck.pack(v.params, parampck.PckQuery(0, 0, True), DATA_BYTES)
    start = 3 * DATA_BYTES + 5
    replies = v.ask(mavlink.MAV_FTP_OPCODE_BURSTREADFILE, offset=start, size=DATA_BYTES)
    *blocks, end = replies
    assert b"".join(r.data[:r.size] for r in blocks) == expected[start:]
    assert [r.offset for r in blocks] == list(range(start, len(expected), DATA_BYTES))
    assert [r.seq for r in replies] == list(range(v.seq + 1, v.seq + 1 + len(replies)))
    assert all(r.req_opcode == mavlink.MAV_FTP_OPCODE_BURSTREADFILE for r in replies)
    assert not any(r.burst_complete for r in blocks)
    assert nak(end) == (mavlink.MAV_FTP_ERR_EOF,) and end.burst_complete == 1
    assert end.offset == len(expected)


def test_a_long_burst_ends_with_burst_complete(v):
    v.one(mavlink.MAV_FTP_OPCODE_OPENFILERO, path(PATH))
    v.server._sessions[0].data = bytes(range(256)) * 400  # a file past BURST_BYTES
    replies = v.ask(mavlink.MAV_FTP_OPCODE_BURSTREADFILE, size=DATA_BYTES)
    assert replies[-1].opcode == ACK and replies[-1].burst_complete == 1
    assert sum(r.size for r in replies) == (BURST_BYTES // DATA_BYTES + 1) * DATA_BYTES


def test_sessions_as_asked_else_lowest_free_per_owner(v):
    assert v.one(mavlink.MAV_FTP_OPCODE_OPENFILERO, path(PATH), session=186).session == 186
    assert v.one(mavlink.MAV_FTP_OPCODE_TERMINATESESSION, session=186).opcode == ACK
    for expected in range(MAX_SESSIONS):  # every open asks for 0, as MAVSDK's do
        assert v.one(mavlink.MAV_FTP_OPCODE_OPENFILERO, path(PATH)).session == expected
    assert nak(v.one(mavlink.MAV_FTP_OPCODE_OPENFILERO, path(PATH))) == (
        mavlink.MAV_FTP_ERR_NOSESSIONSAVAILABLE,)
    assert nak(v.one(mavlink.MAV_FTP_OPCODE_READFILE, session=1, size=4, sender=(1, 195))) == (
        mavlink.MAV_FTP_ERR_INVALIDSESSION,)  # another client's session
    assert v.one(mavlink.MAV_FTP_OPCODE_TERMINATESESSION, session=0).opcode == ACK
    assert v.one(mavlink.MAV_FTP_OPCODE_OPENFILERO, path(PATH)).session == 0
    assert v.one(mavlink.MAV_FTP_OPCODE_RESETSESSION).opcode == ACK
    assert not v.server._sessions


def test_idle_close(v):
    v.one(mavlink.MAV_FTP_OPCODE_OPENFILERO, path(PATH))
    v.now_s += IDLE_S + 1
    assert nak(v.one(mavlink.MAV_FTP_OPCODE_READFILE, size=4)) == (
        mavlink.MAV_FTP_ERR_INVALIDSESSION,)


def upload_file(entries) -> bytes:
    body = b"".join(bytes([4, (len(name) - 1) << 4]) + name.encode() + struct.pack("<f", value)
                    for name, value in entries)
    return struct.pack("<HHH", 0x671B, len(entries), 6 + len(body)) + body


def test_upload_applied_at_terminate(v):
    data = upload_file([("MPC_XY_P", 1.5), ("NO_SUCH_PARAM", 2.0)])
    created = v.one(mavlink.MAV_FTP_OPCODE_CREATEFILE, path("@PARAM/param.pck"))
    assert created.opcode == ACK and struct.unpack("<I", created.data[:4])[0] == 0
    for offset in range(0, len(data), 10):
        written = v.one(mavlink.MAV_FTP_OPCODE_WRITEFILE, data[offset:offset + 10],
                        offset=offset)
        assert written.opcode == ACK
        assert struct.unpack("<I", written.data[:4])[0] == len(data[offset:offset + 10])
    assert v.applied == []
    assert v.one(mavlink.MAV_FTP_OPCODE_TERMINATESESSION).opcode == ACK
    assert v.applied == [[parampck.PckEntry("MPC_XY_P", 4, 1.5),
                          parampck.PckEntry("NO_SUCH_PARAM", 4, 2.0)]]


def test_corrupt_upload_is_nakked_and_applies_nothing(v):
    data = upload_file([("MPC_XY_P", 1.5)])
    v.one(mavlink.MAV_FTP_OPCODE_OPENFILEWO, path("@PARAM/param.pck"))
    v.one(mavlink.MAV_FTP_OPCODE_WRITEFILE, data[:-1])
    assert nak(v.one(mavlink.MAV_FTP_OPCODE_TERMINATESESSION)) == (
        mavlink.MAV_FTP_ERR_FAILERRNO, errno.EINVAL)
    v.one(mavlink.MAV_FTP_OPCODE_CREATEFILE, path("@PARAM/param.pck"))
    assert nak(v.one(mavlink.MAV_FTP_OPCODE_WRITEFILE, data, offset=9)) == (
        mavlink.MAV_FTP_ERR_FAILERRNO, errno.EINVAL)  # a hole
    assert nak(v.one(mavlink.MAV_FTP_OPCODE_READFILE, size=4)) == (
        mavlink.MAV_FTP_ERR_FAILERRNO, errno.EIO)
    assert nak(v.one(mavlink.MAV_FTP_OPCODE_TERMINATESESSION))[0] == \
        mavlink.MAV_FTP_ERR_FAILERRNO
    assert v.applied == []


def test_naks_with_px4s_codes(v):
    cases = [
        (mavlink.MAV_FTP_OPCODE_OPENFILERO, "/etc/passwd", mavlink.MAV_FTP_ERR_FILENOTFOUND),
        (mavlink.MAV_FTP_OPCODE_OPENFILERO, "@PARAM/param.pck?withdefaults=2",
         mavlink.MAV_FTP_ERR_FAILERRNO),
        (mavlink.MAV_FTP_OPCODE_OPENFILERO, "../@PARAM/param.pck",
         mavlink.MAV_FTP_ERR_FILEPROTECTED),
        (mavlink.MAV_FTP_OPCODE_CREATEFILE, "/fs/microsd/x", mavlink.MAV_FTP_ERR_FILEPROTECTED),
        (mavlink.MAV_FTP_OPCODE_LISTDIRECTORY, "/", mavlink.MAV_FTP_ERR_EOF),
        (mavlink.MAV_FTP_OPCODE_LISTDIRECTORY, "/fs", mavlink.MAV_FTP_ERR_FILENOTFOUND),
        (mavlink.MAV_FTP_OPCODE_LISTDIRECTORY, "/..", mavlink.MAV_FTP_ERR_FILEPROTECTED),
        (mavlink.MAV_FTP_OPCODE_REMOVEFILE, "@PARAM/param.pck",
         mavlink.MAV_FTP_ERR_FILEPROTECTED),
        (mavlink.MAV_FTP_OPCODE_CREATEDIRECTORY, "/x", mavlink.MAV_FTP_ERR_FILEPROTECTED),
        (mavlink.MAV_FTP_OPCODE_CALCFILECRC, "/x", mavlink.MAV_FTP_ERR_FILENOTFOUND),
        (LIST_DIRECTORY_WITH_TIME, "/", mavlink.MAV_FTP_ERR_EOF),
        (LIST_DIRECTORY_WITH_TIME, "/fs", mavlink.MAV_FTP_ERR_FILENOTFOUND),
        (200, "", mavlink.MAV_FTP_ERR_UNKNOWNCOMMAND),
    ]
    for opcode, text, code in cases:
        reply = v.one(opcode, path(text))
        assert reply.req_opcode == opcode and nak(reply)[0] == code, (opcode, text)
    assert nak(v.one(mavlink.MAV_FTP_OPCODE_READFILE, size=DATA_BYTES + 1)) == (
        mavlink.MAV_FTP_ERR_INVALIDDATASIZE,)
    assert v.one(mavlink.MAV_FTP_OPCODE_NONE).opcode == ACK


def test_crc32_of_the_file_an_open_reads(v):
    reply = v.one(mavlink.MAV_FTP_OPCODE_CALCFILECRC, path(PATH))
    data = parampck.pack(v.params, parampck.PckQuery(0, 0, True), DATA_BYTES)
    assert reply.opcode == ACK
    assert struct.unpack("<I", reply.data[:4])[0] == ~zlib.crc32(data, 0xFFFFFFFF) & 0xFFFFFFFF


def test_a_resent_request_gets_the_same_reply_unexecuted(v):
    v.one(mavlink.MAV_FTP_OPCODE_OPENFILERO, path(PATH))
    ack = v.one(mavlink.MAV_FTP_OPCODE_TERMINATESESSION)
    again = v.one(mavlink.MAV_FTP_OPCODE_TERMINATESESSION, seq=v.seq)  # its ACK was lost
    assert again == ack and again.opcode == ACK
    assert nak(v.one(mavlink.MAV_FTP_OPCODE_TERMINATESESSION)) == (
        mavlink.MAV_FTP_ERR_INVALIDSESSION,)  # a new request is executed


def test_random_payloads_always_get_replies():
    v = Vehicle()
    rng = np.random.default_rng(2026)
    opened = 0
    for _ in range(3000):
        payload = rng.integers(0, 256, PAYLOAD_BYTES, dtype=np.uint8).tobytes()
        request = FtpPayload.decode(payload)
        if rng.random() < 0.5:  # plausible opcodes and sizes, to reach the handlers
            request = request._replace(opcode=int(rng.integers(0, 17)), session=int(
                rng.integers(0, 3)), size=int(rng.integers(0, DATA_BYTES + 2)))
        if rng.random() < 0.2:
            request = request._replace(data=path(PATH).ljust(DATA_BYTES, b"\0"),
                                       size=len(path(PATH)))
        replies = v.server.handle(request, CLIENT)
        assert replies, request
        for reply in replies:
            assert reply.opcode in (ACK, NAK) and len(reply.encode()) == PAYLOAD_BYTES
        opened += any(r.req_opcode == mavlink.MAV_FTP_OPCODE_OPENFILERO and r.opcode == ACK
                      for r in replies)
    assert opened > 10  # the random requests reached the file too
