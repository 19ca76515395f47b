"""MAVLink FTP (FILE_TRANSFER_PROTOCOL) on one link, as PX4's mavlink_ftp.cpp serves it.

The vehicle has no file system: its files are ``@PARAM/param.pck`` (the parameter table,
flightstack/mavlink/parampck.py), read as a download and written as an upload, and the read-only
component metadata files (``files``: flightstack/mavlink/metadata.py, at their paths with or
without a leading ``/``); the root directory lists empty. Per link, as PX4 keeps one server per
MAVLink instance:

- Sessions: OpenFileRO / CreateFile / OpenFileWO open MAX_SESSIONS at most, each answering only
  its owner (system, component). The id is the one the request carries when no session has it,
  else the lowest free: MAVSDK sends session 0 whatever the ACK said, MAVProxy 1.8.75 picks its
  own and takes only replies with it (as ArduPilot keeps them); PX4 hands out ids of its own,
  which a spec-following client reads from the ACK either way. TerminateSession closes one,
  ResetSessions all, and IDLE_S of wall time without a request closes all (PX4's idle close).
- ListDirectory and ListDirectoryWithTime of the root: NAK EOF, PX4's answer for an empty
  directory.
- ReadFile reads up to the request's size at its offset; BurstReadFile answers at once with
  the blocks from its offset on, each an ACK with its offset, the burst ending with a NAK EOF
  at the end of the file or with ``burst_complete`` after BURST_BYTES (PX4's 35000-byte
  chunks).
- An upload's WriteFile bytes are kept; its TerminateSession applies the file's entries
  (``apply``) and is ACKed only when the file is well-formed, else NAKed and nothing is applied.
  PX4 applies each entry as it arrives, so a file that fails late keeps its first entries.
- CalcFileCRC32 answers for every file (MAVLink's CRC32 of the file an open would give now).
  PX4 computes it only of files on its disk and NAKs the virtual param.pck (FileNotFound).
- NAKs carry PX4's error codes: a size over DATA_BYTES InvalidDataSize; no such session
  InvalidSession; no free session NoSessionsAvailable; a bad param.pck query, a refused write,
  a malformed upload FailErrno with EINVAL; reading an upload FailErrno with EIO; the end of
  a file or listing EOF; a path with a ``..`` component, any write other than param.pck and
  every remove, rename, truncate, directory creation and removal FileProtected (PX4 writes only
  in its storage directory; a Rename without its second path FailErrno EINVAL); any other path
  FileNotFound; an unknown opcode UnknownCommand.
- A request whose sequence number is one below the last small reply's (a client's resend,
  its answer lost) gets that reply again without being executed (PX4's last-reply cache; a
  burst's packets are not kept, so a one-block burst's closing NAK never answers the client's
  next request, as PX4's can).

Every request payload, however malformed, gets replies, never an exception.
"""

from __future__ import annotations

import errno
import math
import struct
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

from flightstack.autopilot.paramtable import ParameterTable
from flightstack.core.codec import mavlink
from flightstack.mavlink import parampck

HEADER = struct.Struct("<HBBBBBBI")
"""seq, session, opcode, size, req_opcode, burst_complete, padding, offset; the data follow."""
PAYLOAD_BYTES = 251
"""FILE_TRANSFER_PROTOCOL.payload's length."""
DATA_BYTES = PAYLOAD_BYTES - HEADER.size
"""Data bytes of one payload (PX4's kMaxDataLength, 239): the block size of every transfer."""
MAX_SESSIONS = 2
"""Sessions open at once on a link (the stored mavlink_ftp.h's kMaxSession)."""
IDLE_S = 30.0
"""Wall time without a request after which every session closes (PX4's inactivity close)."""
BURST_BYTES = 35000
"""Bytes after which a burst ends with ``burst_complete`` and the client asks for the next."""
CACHED_REPLY_BYTES = 4
"""Replies with at most this many data bytes are kept for a resent request (PX4's rule)."""
LIST_DIRECTORY_WITH_TIME = 16
"""ListDirectoryWithTime, PX4's kCmdListDirectoryWithTime (16 in MAVSDK and MAVProxy; not in
MAVLink's MAV_FTP_OPCODE enum yet)."""
ROOT_PATHS = frozenset(("", "/", ".", "./"))
"""Paths of the root directory, which lists empty."""


class FtpPayload(NamedTuple):
    """FILE_TRANSFER_PROTOCOL.payload, decoded."""

    seq: int
    """Sequence number: a reply's is its request's plus one."""
    session: int
    """Session id."""
    opcode: int
    """MAV_FTP_OPCODE_* of a request, or ACK / NAK."""
    size: int
    """Bytes of ``data`` in use."""
    req_opcode: int
    """A reply's request opcode."""
    burst_complete: int
    """1 on the last reply of a burst."""
    offset: int
    """File or listing offset."""
    data: bytes
    """DATA_BYTES bytes (only ``size`` of them meant)."""

    @classmethod
    def decode(cls, payload: bytes) -> FtpPayload:
        """From the message's payload (MAVLink 2 may trim it: zeros pad it back)."""
        payload = bytes(payload[:PAYLOAD_BYTES]).ljust(PAYLOAD_BYTES, b"\0")
        seq, session, opcode, size, req_opcode, burst, _, offset = HEADER.unpack_from(payload)
        return cls(seq, session, opcode, size, req_opcode, burst, offset, payload[HEADER.size:])

    def encode(self) -> bytes:
        """The message's payload; data beyond ``size`` zeroed (PX4's reply trimming)."""
        return (HEADER.pack(self.seq, self.session, self.opcode, self.size, self.req_opcode,
                            self.burst_complete, 0, self.offset)
                + self.data[:self.size].ljust(DATA_BYTES, b"\0"))

    @property
    def text(self) -> str:
        """The data as a path: up to the first NUL within ``size`` (PX4's
        ``_data_as_cstring``), each byte a character."""
        return self.data[:min(self.size, DATA_BYTES - 1)].split(b"\0", 1)[0].decode("latin-1")


class _Nak(Exception):
    """A request answered with a NAK: PX4's error code, and errno for FailErrno."""

    def __init__(self, code: int, errno_value: int = 0):
        super().__init__(code)
        self.code = code
        self.errno_value = errno_value


@dataclass
class _Session:
    """An open file of one client."""

    id: int
    """The session id its requests carry."""
    owner: tuple[int, int]
    """(system, component) that opened it."""
    data: bytes = b""
    """A download's file, packed at open."""
    upload: parampck.PckUpload | None = None
    """An upload's bytes so far (None: a download)."""


@dataclass
class FtpServer:
    """The FTP server of one link (module docstring)."""

    params: ParameterTable
    """The table param.pck is made of."""
    apply: Callable[[list[parampck.PckEntry]], None]
    """Applies a completed upload's entries (before its TerminateSession is ACKed)."""
    clock: Callable[[], float] = time.monotonic
    """Wall time, for the idle close."""
    files: dict[str, bytes] = field(default_factory=dict)
    """Read-only files by path (no leading ``/``)."""
    _sessions: dict[int, _Session] = field(default_factory=dict)
    _last_reply: tuple[tuple[int, int], FtpPayload] | None = None
    _last_request_s: float = -math.inf

    def handle(self, request: FtpPayload, sender: tuple[int, int]) -> list[FtpPayload]:
        """The replies to one request from sender (system, component), in order."""
        now = self.clock()
        if now - self._last_request_s > IDLE_S:
            self._close_all()
        self._last_request_s = now
        if request.size > DATA_BYTES:
            return [self._reply(request, sender, _Nak(mavlink.MAV_FTP_ERR_INVALIDDATASIZE))]
        if self._last_reply is not None:
            owner, reply = self._last_reply
            if owner == sender and (request.seq + 1) & 0xFFFF == reply.seq:
                return [reply]
        if request.opcode == mavlink.MAV_FTP_OPCODE_BURSTREADFILE:
            return self._burst(request, sender)
        try:
            session, data = self._work(request, sender)
        except _Nak as nak:
            return [self._reply(request, sender, nak)]
        return [self._reply(request, sender, data, session)]

    def _work(self, request: FtpPayload, sender) -> tuple[int, bytes]:
        """(session id of the reply, ACK data) of a request other than a burst; _Nak else."""
        opcode = request.opcode
        if opcode == mavlink.MAV_FTP_OPCODE_NONE:
            return request.session, request.data[:request.size]
        if opcode == mavlink.MAV_FTP_OPCODE_TERMINATESESSION:
            self._terminate(self._session(request, sender))
            return request.session, b""
        if opcode == mavlink.MAV_FTP_OPCODE_RESETSESSION:
            self._close_all()
            return request.session, b""
        if opcode in (mavlink.MAV_FTP_OPCODE_LISTDIRECTORY, LIST_DIRECTORY_WITH_TIME):
            raise _Nak(mavlink.MAV_FTP_ERR_EOF if _checked(request.text) in ROOT_PATHS
                       else mavlink.MAV_FTP_ERR_FILENOTFOUND)
        if opcode in (mavlink.MAV_FTP_OPCODE_OPENFILERO, mavlink.MAV_FTP_OPCODE_CREATEFILE,
                      mavlink.MAV_FTP_OPCODE_OPENFILEWO):
            session = self._open(request, sender, opcode != mavlink.MAV_FTP_OPCODE_OPENFILERO)
            return session.id, struct.pack("<I", len(session.data))
        if opcode == mavlink.MAV_FTP_OPCODE_READFILE:
            return request.session, self._read(self._session(request, sender), request.offset,
                                               request.size)
        if opcode == mavlink.MAV_FTP_OPCODE_WRITEFILE:
            return request.session, self._write(self._session(request, sender), request)
        if opcode == mavlink.MAV_FTP_OPCODE_CALCFILECRC:
            return request.session, struct.pack("<I", _crc32(self._file(request.text)))
        if opcode == mavlink.MAV_FTP_OPCODE_RENAME and len(request.text) + 2 >= request.size:
            raise _Nak(mavlink.MAV_FTP_ERR_FAILERRNO, errno.EINVAL)  # no second path
        if opcode in (mavlink.MAV_FTP_OPCODE_REMOVEFILE, mavlink.MAV_FTP_OPCODE_CREATEDIRECTORY,
                      mavlink.MAV_FTP_OPCODE_REMOVEDIRECTORY, mavlink.MAV_FTP_OPCODE_TRUNCATEFILE,
                      mavlink.MAV_FTP_OPCODE_RENAME):
            raise _Nak(mavlink.MAV_FTP_ERR_FILEPROTECTED)
        raise _Nak(mavlink.MAV_FTP_ERR_UNKNOWNCOMMAND)

    def _reply(self, request: FtpPayload, sender, result: bytes | _Nak,
               session: int | None = None) -> FtpPayload:
        """The ACK with data or the NAK answering request (seq + 1, req_opcode, its offset),
        kept for a resend when small."""
        if isinstance(result, _Nak):
            code = bytes([result.code, result.errno_value]) if result.code == \
                mavlink.MAV_FTP_ERR_FAILERRNO else bytes([result.code])
            opcode, data = mavlink.MAV_FTP_OPCODE_NAK, code
        else:
            opcode, data = mavlink.MAV_FTP_OPCODE_ACK, result
        reply = FtpPayload((request.seq + 1) & 0xFFFF,
                           request.session if session is None else session, opcode, len(data),
                           request.opcode, request.burst_complete, request.offset, data)
        no_session = isinstance(result, _Nak) and \
            result.code == mavlink.MAV_FTP_ERR_NOSESSIONSAVAILABLE  # a retried open may succeed
        self._last_reply = (sender, reply) if len(data) <= CACHED_REPLY_BYTES and \
            not no_session else None
        return reply

    def _session(self, request: FtpPayload, sender) -> _Session:
        """The request's open session of this sender; InvalidSession else."""
        session = self._sessions.get(request.session)
        if session is None or session.owner != sender:
            raise _Nak(mavlink.MAV_FTP_ERR_INVALIDSESSION)
        return session

    def _open(self, request: FtpPayload, sender, write: bool) -> _Session:
        """A new session on the request's path, for reading or writing."""
        if len(self._sessions) >= MAX_SESSIONS:
            raise _Nak(mavlink.MAV_FTP_ERR_NOSESSIONSAVAILABLE)
        session_id = request.session if request.session not in self._sessions else min(
            set(range(MAX_SESSIONS + 1)) - set(self._sessions))
        if write:
            if not parampck.is_param_path(_checked(request.text)):
                raise _Nak(mavlink.MAV_FTP_ERR_FILEPROTECTED)
            session = _Session(session_id, sender, upload=parampck.PckUpload())
        else:
            session = _Session(session_id, sender, self._file(request.text))
        self._sessions[session.id] = session
        return session

    def _file(self, path: str) -> bytes:
        """The bytes of the file at path as an open reads them now."""
        data = self.files.get(_checked(path).removeprefix("/"))
        if data is not None:
            return data
        if not parampck.is_param_path(path):
            raise _Nak(mavlink.MAV_FTP_ERR_FILENOTFOUND)
        query = parampck.parse_query(path, len(self.params))
        if query is None:
            raise _Nak(mavlink.MAV_FTP_ERR_FAILERRNO, errno.EINVAL)
        return parampck.pack(self.params, query, DATA_BYTES)

    def _read(self, session: _Session, offset: int, size: int) -> bytes:
        """Up to size bytes of a download at offset; EOF past its end."""
        if session.upload is not None:
            raise _Nak(mavlink.MAV_FTP_ERR_FAILERRNO, errno.EIO)
        block = session.data[offset:offset + size]
        if not block:
            raise _Nak(mavlink.MAV_FTP_ERR_EOF)
        return block

    def _write(self, session: _Session, request: FtpPayload) -> bytes:
        """A WriteFile into an upload; the ACK's data: the bytes written."""
        if session.upload is None:
            raise _Nak(mavlink.MAV_FTP_ERR_FILEPROTECTED)
        if not session.upload.write(request.offset, request.data[:request.size]):
            raise _Nak(mavlink.MAV_FTP_ERR_FAILERRNO, errno.EINVAL)
        return struct.pack("<I", request.size)

    def _terminate(self, session: _Session) -> None:
        """Close a session; an upload's entries applied if the file is well-formed."""
        self._close(session.id)
        if session.upload is not None:
            try:
                entries = session.upload.entries()
            except parampck.PckError as exc:
                raise _Nak(mavlink.MAV_FTP_ERR_FAILERRNO, errno.EINVAL) from exc
            self.apply(entries)

    def _burst(self, request: FtpPayload, sender) -> list[FtpPayload]:
        """A BurstReadFile's replies: blocks from its offset, then the end of the burst."""
        try:
            session = self._session(request, sender)
        except _Nak as nak:
            return [self._reply(request, sender, nak)]
        self._last_reply = None  # a burst's packets answer no resend
        block_bytes = min(request.size, DATA_BYTES) or DATA_BYTES
        replies, offset, sent, seq = [], request.offset, 0, request.seq + 1
        while True:
            block = b"" if session.upload is not None else \
                session.data[offset:offset + block_bytes]
            if not block:
                code = bytes([mavlink.MAV_FTP_ERR_FAILERRNO, errno.EIO]) if session.upload \
                    else bytes([mavlink.MAV_FTP_ERR_EOF])
                replies.append(FtpPayload(seq & 0xFFFF, session.id, mavlink.MAV_FTP_OPCODE_NAK,
                                          len(code), mavlink.MAV_FTP_OPCODE_BURSTREADFILE, 1,
                                          offset, code))
                return replies
            sent += len(block)
            complete = int(sent > BURST_BYTES)
            replies.append(FtpPayload(seq & 0xFFFF, session.id, mavlink.MAV_FTP_OPCODE_ACK,
                                      len(block), mavlink.MAV_FTP_OPCODE_BURSTREADFILE, complete,
                                      offset, block))
            if complete:
                return replies
            offset, seq = offset + len(block), seq + 1

    def _close(self, session_id: int) -> None:
        """Close one session (and forget the reply kept for a resend, as PX4 does)."""
        self._sessions.pop(session_id, None)
        self._last_reply = None

    def _close_all(self) -> None:
        """Close every session of every client."""
        self._sessions.clear()
        self._last_reply = None


def _checked(path: str) -> str:
    """The path, unless a component is ``..`` (FileProtected: PX4's traversal check)."""
    if ".." in path.split("/"):
        raise _Nak(mavlink.MAV_FTP_ERR_FILEPROTECTED)
    return path


def _crc32(data: bytes) -> int:
    """MAVLink's CRC32 (zlib's polynomial, started at 0, no final inversion), as PX4's
    crc32part and MAVSDK's Crc32 compute it."""
    return ~zlib.crc32(data, 0xFFFFFFFF) & 0xFFFFFFFF
