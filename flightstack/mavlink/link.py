"""One MAVLink 2 link over UDP: socket, packer, per-datagram parser, peers and its .tlog.

As PX4 SITL does, the vehicle binds the link's local port and sends to its remote port, where
clients listen (``udpin:0.0.0.0:14540``); it also answers every address that sends to the local
port. Each datagram is parsed on its own, so a truncated or corrupt frame never poisons the
next one; every reject is counted by kind.
"""

from __future__ import annotations

import logging
import socket
import time
from collections import Counter
from pathlib import Path

from flightstack.core import codec, ports, wire
from flightstack.core.codec import STATUSTEXT_CHUNK, mavlink
from flightstack.core.signing import Signer, Verifier
from flightstack.core.wire import split_frames

log = logging.getLogger(__name__)

PEER_TIMEOUT_S = 10.0
"""Forget a peer that has been silent this long (wall time)."""
MAX_PEERS = 8
"""At most this many answering peers besides the remote address."""
MAX_COMPONENTS = 16
"""At most this many (system, component) pairs heard are remembered, as PX4's receiver keeps
(mavlink_receiver.h MAX_REMOTE_COMPONENTS)."""
RECEIVE_BATCH = 64
"""Datagrams one ``receive`` reads at most."""
DATAGRAM_BYTES = 1400
"""Queued frames are sent together in datagrams of at most this size, as PX4 batches its
MAVLink output on UDP; a frame is never split across datagrams."""


class Link:
    """A bound UDP socket speaking MAVLink 2 as system ``system_id``, component 1."""

    def __init__(self, name: str, bind: tuple[str, int], remote: tuple[str, int] | None,
                 system_id: int, tlog_path: Path | None, allowed: frozenset[str] | None = None,
                 signing: tuple[Signer, Verifier] | None = None):
        self.name = name
        self.remote = remote
        self.allowed = allowed
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        try:
            self.sock.bind(bind)
        except OSError as exc:
            self.sock.close()
            raise OSError(exc.errno, f"the {name} link cannot bind udp {bind[0]}:{bind[1]}: "
                                     f"{exc.strerror}{ports.holder(bind[1])}; --{name}-port P "
                                     f"or --instance I binds another") from exc
        self.sock.setblocking(False)
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=1)
        self.mav.robust_parsing = True
        self.peers: dict[tuple[str, int], float] = {}
        self.components: set[tuple[int, int]] = set()
        """The (system, component) pairs this link has received a message from."""
        self.rejects: Counter[str] = Counter()
        self.received = 0
        self.sent = 0
        self.withheld = 0
        self._text_id = 0
        self._queue: list[bytes] = []
        self._queued_bytes = 0
        self._tlog = open(tlog_path, "wb") if tlog_path else None  # noqa: SIM115
        self.tlog_path = tlog_path
        self.signer: Signer | None = None
        self.verifier: Verifier | None = None
        if signing is not None:
            self.sign_with(*signing)

    def sign_with(self, signer: Signer, verifier: Verifier) -> None:
        """Sign what goes out with signer and accept only the frames verifier accepts (MAVLink
        2 signing, flightstack/core/signing.py; one verifier for all of a vehicle's links, so
        a frame replayed on another link is refused too)."""
        self.signer = signer
        self.verifier = verifier

    @property
    def local_port(self) -> int:
        """The bound port."""
        return self.sock.getsockname()[1]

    def send(self, msg) -> None:
        """Pack and queue for the remote address and every live peer; log to the tlog.

        Queued frames leave with the next ``transmit``. A link with an allow-list (the API
        link in ``onboard`` mode) withholds every other message type: the guarantee that no
        position ever leaves it (docs/design.md §1).
        """
        if self.allowed is not None and msg.get_type() not in self.allowed:
            self.withheld += 1
            return
        self._enqueue(wire.pack(msg, self.mav, self.signer))

    def send_frame(self, frame: bytes, kind: str) -> None:
        """Queue an already framed message of type ``kind`` as it is (a forwarded message keeps
        its sender's ids and sequence); the allow-list applies as in ``send``."""
        if self.allowed is not None and kind not in self.allowed:
            self.withheld += 1
            return
        self._enqueue(frame)

    def send_frames(self, data: bytes, ends: list[int], kinds: tuple[str, ...]) -> None:
        """Queue already framed messages joined in ``data`` (frame i, of type kinds[i], ends at
        ends[i]) as ``send_frame`` would one by one; in one piece when the link keeps no tlog,
        withholds none of them and the datagram being filled has room for all."""
        if (self._tlog is None and self._queued_bytes + len(data) <= DATAGRAM_BYTES
                and (self.allowed is None or self.allowed.issuperset(kinds))):
            self._queue.append(data)
            self._queued_bytes += len(data)
            self.sent += len(ends)
            return
        start = 0
        for end, kind in zip(ends, kinds, strict=True):
            self.send_frame(data[start:end], kind)
            start = end

    def _enqueue(self, frame: bytes) -> None:
        """Queue one frame (sending the queue first if the frame would not fit) and log it."""
        if self._queued_bytes + len(frame) > DATAGRAM_BYTES:
            self.transmit()
        self._queue.append(frame)
        self._queued_bytes += len(frame)
        self.sent += 1
        if self._tlog is not None:
            self._log(frame)

    def pack(self, msg) -> bytes:
        """Frame a message with the link's sequence number (which then advances), signed when
        the link signs (``wire.pack``)."""
        return wire.pack(msg, self.mav, self.signer)

    def transmit(self) -> None:
        """Send the queued frames as one datagram to each target."""
        if not self._queue:
            return
        datagram = b"".join(self._queue)
        self._queue.clear()
        self._queued_bytes = 0
        for addr in self._targets():
            try:
                self.sock.sendto(datagram, addr)
            except OSError as exc:  # e.g. ECONNREFUSED surfaced on UDP; the peer is gone
                log.debug("%s: send to %s failed: %s", self.name, addr, exc)

    def send_text(self, severity: int, text: str) -> None:
        """STATUSTEXT, chunked as MAVLink 2 specifies when longer than 50 characters."""
        chunks = [text[i:i + STATUSTEXT_CHUNK] for i in range(0, len(text), STATUSTEXT_CHUNK)]
        if len(chunks) == 1:
            self.send(mavlink.MAVLink_statustext_message(severity, text.encode(), 0, 0))
            return
        self._text_id = self._text_id % 65535 + 1
        for seq, chunk in enumerate(chunks):
            self.send(mavlink.MAVLink_statustext_message(severity, chunk.encode(),
                                                         self._text_id, seq))
        if len(chunks[-1]) == STATUSTEXT_CHUNK:
            self.send(mavlink.MAVLink_statustext_message(severity, b"", self._text_id,
                                                         len(chunks)))

    def receive(self) -> list:
        """Read what the socket holds, at most RECEIVE_BATCH datagrams: the valid messages
        received, with their sender in ``_sender``. The bound keeps a flood of datagrams from
        starving the vehicle's steps and heartbeats; what is left waits for the next call (or
        is dropped by the kernel when its buffer is full)."""
        out = []
        for _ in range(RECEIVE_BATCH):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError as exc:
                log.debug("%s: receive failed: %s", self.name, exc)
                return out
            frames = split_frames(data)
            for frame in frames:
                self._log(frame)
            if self.verifier is not None:
                data = self._signed_only(frames)
                if not data:
                    continue  # nothing signed with our key: not a peer, nothing to parse
            self._note_peer(addr)
            components = self.components
            for msg in self._parse(data):
                msg._sender = addr
                out.append(msg)
                if len(components) < MAX_COMPONENTS:
                    components.add((msg.get_srcSystem(), msg.get_srcComponent()))
        return out

    def heard(self, system: int, component: int) -> bool:
        """Whether a message to (system, component) has someone here: any component heard for
        system 0 (a broadcast), else one of that system, of that component unless it is 0
        (PX4's ``MavlinkReceiver::component_was_seen``)."""
        if system == 0:
            return bool(self.components)
        return any(s == system and component in (0, c) for s, c in self.components)

    def _signed_only(self, frames: list[bytes]) -> bytes:
        """The frames the verifier accepts, joined; each refusal counted by its reason."""
        kept = []
        for frame in frames:
            why = self.verifier.check(frame) if frame[0] == 0xFD else "unsigned"
            if why:
                self.rejects[why] += 1
            else:
                kept.append(frame)
        return b"".join(kept)

    def _parse(self, data: bytes) -> list:
        """Messages of one datagram; rejects are counted, never raised.

        A datagram that is one whole valid frame (a lockstep command) is decoded at once;
        anything else goes through pymavlink's byte-wise parser, which counts what is wrong.
        """
        if wire.scan(data, 0)[:3] == (wire.FRAME, 0, len(data)):
            try:
                msg = self.mav.decode(bytearray(data))
            except Exception:  # noqa: BLE001 - counted by the parser below
                pass
            else:
                self.received += 1
                return [msg]
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception as exc:  # pymavlink raises on some malformed input even when robust
            self.rejects["malformed"] += 1
            log.debug("%s: parse error %s", self.name, exc)
            msgs = []
        if self.mav.buf_len() > 0:
            self.rejects["truncated"] += 1
        self._reset_parser()
        good = []
        for msg in msgs:
            kind = msg.get_type()
            if kind == "BAD_DATA":
                reason = getattr(msg, "reason", "")
                self.rejects["bad_crc" if "CRC" in reason else "bad_data"] += 1
            elif kind.startswith("UNKNOWN"):
                self.rejects["unknown_id"] += 1
            else:
                self.received += 1
                good.append(msg)
        return good

    def _reset_parser(self) -> None:
        """Drop any partial frame so the next datagram parses from scratch."""
        self.mav.buf = bytearray()
        self.mav.buf_index = 0
        self.mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        self.mav.have_prefix_error = False

    def _note_peer(self, addr) -> None:
        """Remember who talks to us, so they get answers too."""
        now = time.monotonic()
        if addr != self.remote and (addr in self.peers or len(self.peers) < MAX_PEERS):
            self.peers[addr] = now
        for peer, seen in list(self.peers.items()):
            if now - seen > PEER_TIMEOUT_S:
                del self.peers[peer]

    def _targets(self):
        """Remote address first (if the link has one), then peers."""
        if self.remote is not None:
            yield self.remote
        yield from self.peers

    def _log(self, buf: bytes) -> None:
        """Append one frame to the tlog: 8-byte big-endian unix time in µs, then its bytes.

        One record per frame, as pymavlink's tlog reader expects.
        """
        if self._tlog is not None:
            self._tlog.write(codec.tlog_record(bytes(buf), time.time()))

    def flush(self) -> None:
        """Push the tlog to disk."""
        if self._tlog is not None:
            self._tlog.flush()

    def close(self) -> None:
        """Send what is queued, close socket and tlog."""
        self.transmit()
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None
        self.sock.close()


def sign_links(links: list[Link], key: bytes) -> None:
    """Every link signs with key (link ids in order) and all share one verifier of it
    (MAVLink 2 signing, docs/design.md §2)."""
    verifier = Verifier(key)
    for link_id, link in enumerate(links):
        link.sign_with(Signer(key, link_id), verifier)
