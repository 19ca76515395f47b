"""MAVLink 2 message signing (https://mavlink.io/en/guide/message_signing.html), both sides.

A signed frame sets incompat flag bit 0 and carries 13 more bytes: link id (1), timestamp (6,
little-endian, in 10 µs since 2015-01-01 00:00 UTC) and the first 6 bytes of
SHA-256(key + header + payload + CRC + link id + timestamp). ``Signer`` signs what an endpoint
sends; ``Verifier`` judges what it receives: the signature first (so a forged frame cannot
move a stream's clock), then the timestamp, which must grow per stream (link id, system,
component) and, for a stream not seen before, be no more than a minute behind the newest
timestamp seen. Unsigned frames are refused except RADIO_STATUS, which the spec lets radios
send unsigned. Keys are 32 bytes, in a file as 64 hexadecimal digits (or 32 raw bytes).
"""

from __future__ import annotations

import hashlib
import struct
import time
from pathlib import Path

from flightstack.core.errors import ConfigError

KEY_BYTES = 32
"""Length of a signing key."""
EPOCH_UNIX_S = 1420070400
"""2015-01-01 00:00:00 UTC, the signing timestamp's origin."""
TICKS_PER_S = 100_000
"""Timestamp units per second (10 µs)."""
NEW_STREAM_LAG_TICKS = 60 * TICKS_PER_S
"""How far behind the newest timestamp a new stream may start."""
SIGNATURE_BYTES = 13
"""Link id, timestamp and signature."""
UNSIGNED_ALLOWED = frozenset((109,))
"""Message ids accepted unsigned: RADIO_STATUS (the spec's exception for radio modems)."""
_STAMP = struct.Struct("<Q")


def load_key(path: str | Path) -> bytes:
    """The 32-byte key of a key file (64 hex digits, or 32 raw bytes); ConfigError otherwise."""
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise ConfigError(f"signing key {path}: {exc.strerror}") from exc
    text = raw.strip()
    if len(text) == 2 * KEY_BYTES:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    if len(raw) == KEY_BYTES:
        return raw
    raise ConfigError(f"signing key {path}: expected 64 hexadecimal digits or 32 bytes, got "
                      f"{len(raw)} bytes")


def now_ticks() -> int:
    """The signing clock now: 10 µs units since 2015-01-01."""
    return int((time.time() - EPOCH_UNIX_S) * TICKS_PER_S)


def signature(key: bytes, signed_part: bytes) -> bytes:
    """The 6-byte signature of header + payload + CRC + link id + timestamp."""
    return hashlib.sha256(key + signed_part).digest()[:6]


class Signer:
    """Signs an endpoint's outgoing frames with one key and link id, timestamps strictly
    increasing."""

    def __init__(self, key: bytes, link_id: int = 0) -> None:
        if len(key) != KEY_BYTES:
            raise ValueError(f"a signing key has {KEY_BYTES} bytes, got {len(key)}")
        self.key = key
        self.link_id = link_id & 0xFF
        self._last = 0

    def tail(self, unsigned_part: bytes) -> bytes:
        """The 13 bytes that follow a frame whose header already has the signed flag set:
        link id, timestamp, signature over ``unsigned_part`` (header, payload, CRC) and them."""
        self._last = max(now_ticks(), self._last + 1)
        head = bytes((self.link_id,)) + _STAMP.pack(self._last)[:6]
        return head + signature(self.key, unsigned_part + head)


class Verifier:
    """Judges received frames against one key (module docstring); counts what it refuses."""

    def __init__(self, key: bytes) -> None:
        self.key = key
        self._streams: dict[tuple[int, int, int], int] = {}
        self._newest = now_ticks()

    def check(self, frame: bytes) -> str:
        """'' to accept a whole MAVLink 2 frame, else why not: 'unsigned', 'bad_signature'
        or 'replayed'."""
        msg_id = frame[7] | frame[8] << 8 | frame[9] << 16
        if not frame[2] & 1:
            return "" if msg_id in UNSIGNED_ALLOWED else "unsigned"
        body, tail = frame[:-SIGNATURE_BYTES], frame[-SIGNATURE_BYTES:]
        if signature(self.key, body + tail[:7]) != tail[7:]:
            return "bad_signature"
        stamp = int.from_bytes(tail[1:7], "little")
        stream = (tail[0], frame[5], frame[6])
        last = self._streams.get(stream)
        if (last is not None and stamp <= last) or (
                last is None and stamp + NEW_STREAM_LAG_TICKS < self._newest):
            return "replayed"
        self._streams[stream] = stamp
        self._newest = max(self._newest, stamp)
        return ""
