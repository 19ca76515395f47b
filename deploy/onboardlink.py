"""The onboard link: the deploy process's MAVLink 2 connection to the vehicle's API link.

``with OnboardLink.connect(api_port, system_id) as link:`` binds ``udpin:host:api_port`` (where
the vehicle sends its API link, 14540+I) and waits for a HEARTBEAT of component 1 of
``system_id``; commands then go to the address that heartbeat came from. The process sends as
the vehicle's own companion computer: system ``system_id``, MAV_COMP_ID_ONBOARD_COMPUTER.

Only what onboard sensors produce is accepted (docs/design.md §1, ``onboard`` mode): HEARTBEAT,
SYS_STATUS, HIGHRES_IMU, ATTITUDE_QUATERNION, VISION_SPEED_ESTIMATE, OBSTACLE_DISTANCE,
DISTANCE_SENSOR, COMMAND_ACK, STATUSTEXT. Each datagram is walked frame by frame; every
message with a good CRC is counted by type in ``stats.received``, and everything that cannot be
used is dropped and counted by reason in ``stats.dropped`` (logged at most once a second per
reason): bytes that are no MAVLink 2 frame or a torn frame (``malformed``), a bad checksum
(``bad_crc``), an id outside the dialect (``unknown_id``), a well-formed message of another
type (``not_onboard:TYPE``), another system or component (``foreign:TYPE``), a NaN or infinite
measurement (``nonfinite:TYPE``; covariances are exempt, NaN there is MAVLink's "unknown"), a
laser fan with another layout than docs/design.md §4 (``bad_layout:OBSTACLE_DISTANCE``).

HIGHRES_IMU and SYS_STATUS, which the policy does not use, are checked and counted only after
the step's command is out (``settle``, called before the link waits or receives again): the
frame's command does not wait for them. The latest HIGHRES_IMU is kept (``imu``): its
barometric altitude sets a takeoff's.

The per-step sensor frame ends with OBSTACLE_DISTANCE: it closes a ``MessageFrame`` with the
latest VISION_SPEED_ESTIMATE, ATTITUDE_QUATERNION and DISTANCE_SENSOR; the watchdog compares
the stamps of those the policy reads with the frame's. The downward range is in every frame,
whatever the policy reads: the runner tells the ground from the air by it and records each
flight's altitude.

A vehicle that sends nothing for LOST_AFTER_S is reported lost; when it is heard again it is
back, and an OBSTACLE_DISTANCE stamped well before the previous one marks a new boot (a
restarted vehicle on the same ports: its clock starts again at 0).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import select
import socket
import struct
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from operator import itemgetter

from flightstack.core import codec, wire
from flightstack.core.codec import LASER_ANGLE_OFFSET_DEG, LASER_INCREMENT_DEG, mavlink
from flightstack.core.endpoint import EndpointStats, VehicleEndpoint, VehicleTimeout, bind_udp
from flightstack.core.layout import CONTROL_PERIOD_S
from flightstack.core.wire import (
    ID_ACK,
    ID_ATTITUDE,
    ID_DISTANCE,
    ID_HEARTBEAT,
    ID_OBSTACLE,
    ID_SPEED,
    ID_TEXT,
    ONBOARD_ALLOWED,
    VEHICLE_COMPONENT,
    FastDecoder,
)

log = logging.getLogger(__name__)
HELLO_INTERVAL_S = 0.5
"""How often ``connect`` with a vehicle port says HEARTBEAT until the vehicle answers."""

ONBOARD_MESSAGES = ONBOARD_ALLOWED
"""Every message type the onboard link uses: the vehicle's onboard allow-list (docs/design.md §1);
any other is dropped."""
LOST_AFTER_S = 3.0
"""No message from the vehicle for this long (wall time) means it is lost. A vehicle waiting
in lockstep still sends a HEARTBEAT every second, so this silence is never normal."""
NEW_BOOT_REGRESSION_US = 3 * codec.time_usec(CONTROL_PERIOD_S)
"""A frame stamped this much before the previous one comes from a new boot (a frame a little
older is an out-of-order or repeated one)."""
COMMAND_TIMEOUT_S = 1.0
"""Default wait for a COMMAND_ACK on the onboard link: shorter than a ground station's
(flightstack/core/commandprotocol.py), since the control loop waits on it (a watchdog's LAND to a
vehicle that stopped answering must not hold the loop for long)."""
DROP_LOG_INTERVAL_S = 1.0
"""At most one log line per drop reason in this much wall time."""
COMPANION_COMPONENT = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
"""The component id this process sends as."""
LAYOUT_TOLERANCE_DEG = 1e-3
"""How far OBSTACLE_DISTANCE's angle_offset and increment_f may be from docs/design.md §4's fan."""



def _finite_check(msg_class) -> Callable[[tuple], bool] | None:
    """A test that every float field but the covariances of a decoded message is finite.

    The message is FastDecoder's named tuple (fields in ``fieldnames`` order, arrays as
    tuples). The sum of the fields is finite exactly when every field is (float32 values
    cannot overflow a float64 sum of a few dozen terms). None for a message without floats.
    """
    kinds = dict(zip(msg_class.fieldnames, msg_class.fieldtypes, strict=True))
    lengths = dict(zip(msg_class.ordered_fieldnames, msg_class.array_lengths, strict=True))
    checked = [(i, lengths[name] > 0) for i, name in enumerate(msg_class.fieldnames)
               if kinds[name] in ("float", "double") and "covariance" not in name]
    if not checked:
        return None
    scalars = [i for i, is_array in checked if not is_array]
    arrays = [i for i, is_array in checked if is_array]
    get_scalars = _tuple_getter(scalars)

    def finite(msg: tuple) -> bool:
        total = sum(get_scalars(msg))
        for i in arrays:
            total += sum(msg[i])
        return math.isfinite(total)

    return finite


def _tuple_getter(indices: list[int]) -> Callable[[tuple], tuple]:
    """``itemgetter`` that returns a tuple whatever the number of indices."""
    if len(indices) > 1:
        return itemgetter(*indices)
    return lambda values: tuple(values[i] for i in indices)


_ONBOARD_IDS = frozenset(getattr(mavlink, f"MAVLINK_MSG_ID_{name}") for name in ONBOARD_MESSAGES)
ID_IMU = mavlink.MAVLINK_MSG_ID_HIGHRES_IMU
_CHECK_LATER = frozenset((ID_IMU, mavlink.MAVLINK_MSG_ID_SYS_STATUS))
"""Onboard messages only checked and counted, after the step's command (``settle``)."""
_DECODERS: dict[int, FastDecoder] = {
    msg_id: FastDecoder(mavlink.mavlink_map[msg_id]) for msg_id in _ONBOARD_IDS}
"""Decoders of the onboard messages; others are added when first seen (to check and count)."""
_FINITE = {msg_id: check for msg_id in _ONBOARD_IDS
           if (check := _finite_check(mavlink.mavlink_map[msg_id])) is not None}
"""Finiteness tests of the onboard messages that carry float measurements."""


def _decoder(msg_id: int) -> FastDecoder | None:
    """The decoder of a message id, None if the dialect does not know it."""
    decoder = _DECODERS.get(msg_id)
    if decoder is None and msg_id in mavlink.mavlink_map:
        decoder = _DECODERS[msg_id] = FastDecoder(mavlink.mavlink_map[msg_id])
    return decoder


def fan_layout_ok(obstacle) -> bool:
    """OBSTACLE_DISTANCE lays out the fan as docs/design.md §4: BODY_FRD, -90 deg, 180/29 deg
    apart."""
    return (obstacle.frame == mavlink.MAV_FRAME_BODY_FRD
            and abs(obstacle.angle_offset - LASER_ANGLE_OFFSET_DEG) < LAYOUT_TOLERANCE_DEG
            and abs(obstacle.increment_f - LASER_INCREMENT_DEG) < LAYOUT_TOLERANCE_DEG)


@dataclass(frozen=True, eq=False, slots=True)
class MessageFrame:
    """One control step's onboard sensor messages, closed by its OBSTACLE_DISTANCE."""

    time_usec: int
    """The step's stamp (OBSTACLE_DISTANCE.time_usec, simulated µs since boot); a command
    answers it with this value."""
    obstacle: object
    """The decoded OBSTACLE_DISTANCE (laser fan)."""
    speed: object | None
    """The latest VISION_SPEED_ESTIMATE (None if none yet), maybe of an older step."""
    attitude: object | None
    """The latest ATTITUDE_QUATERNION (None if none yet), maybe of an older step."""
    distance: object | None
    """The latest DISTANCE_SENSOR (downward range; None if none yet), maybe of an older
    step."""
    received_ns: int
    """perf_counter_ns() when the datagram carrying the OBSTACLE_DISTANCE was received."""
    texts: tuple[str, ...]
    """STATUSTEXTs completed since the previous frame."""
    new_boot: bool
    """The stamps went back: the vehicle restarted before this frame."""

    @property
    def speed_usec(self) -> int | None:
        """The VISION_SPEED_ESTIMATE's stamp, µs."""
        return None if self.speed is None else self.speed.usec

    @property
    def attitude_usec(self) -> int | None:
        """The ATTITUDE_QUATERNION's stamp converted to µs (it is sent in ms)."""
        return None if self.attitude is None else codec.usec_from_boot_ms(
            self.attitude.time_boot_ms)

    @property
    def distance_usec(self) -> int | None:
        """The DISTANCE_SENSOR's stamp converted to µs (it is sent in ms)."""
        return None if self.distance is None else codec.usec_from_boot_ms(
            self.distance.time_boot_ms)


@dataclass
class OnboardLinkStats(EndpointStats):
    """Counters of the onboard link."""

    received: Counter = field(default_factory=Counter)
    """Messages with a good checksum, by type name (whatever happened to them next)."""
    dropped: Counter = field(default_factory=Counter)
    """Dropped input by reason (see the module docstring), 'reason' or 'reason:TYPE'."""


@dataclass(frozen=True)
class LinkEvent:
    """A change of the connection: 'lost', 'back' or 'new-boot'."""

    wall_s: float
    """Wall time since the link was opened, s."""
    kind: str
    """'lost', 'back' or 'new-boot'."""
    detail: str
    """What was observed."""


class OnboardLink(VehicleEndpoint):
    """The onboard MAVLink link to one vehicle. Create it with ``OnboardLink.connect``."""

    def __init__(self, sock: socket.socket, system_id: int, signing_key: bytes | None = None):
        """The process sends as system ``system_id`` (the vehicle's own)."""
        super().__init__(sock, system_id, system_id, COMPANION_COMPONENT, signing_key,
                         recent_texts=20)
        self.stats = OnboardLinkStats()
        """Link counters."""
        self.events: list[LinkEvent] = []
        """Connection changes, in order."""
        self.lost = False
        """Nothing from the vehicle for LOST_AFTER_S (until it is heard again)."""
        self.imu = None
        """The latest HIGHRES_IMU (None before the first)."""
        self._poll = select.poll()
        self._poll.register(sock, select.POLLIN)
        self._opened = time.monotonic()
        self._last_heard = self._opened
        self._frames: deque[MessageFrame] = deque()
        self._speed = None
        self._attitude = None
        self._distance = None
        self._texts: list[str] = []
        self._last_stamp: int | None = None
        self._new_boot = False
        self._rx_ns = 0
        self._rx_addr: tuple[str, int] | None = None
        self._drop_logged: dict[str, float] = {}
        self._later: list[tuple[int, bytes, tuple[str, int]]] = []

    # ---- lifetime ----------------------------------------------------------------------------

    @classmethod
    def connect(cls, api_port: int, system_id: int, *, host: str = "127.0.0.1",
                timeout_s: float = 30.0, should_stop: Callable[[], bool] = lambda: False,
                signing_key: bytes | None = None,
                vehicle_port: int | None = None) -> OnboardLink:
        """Bind ``host:api_port`` (0: a port the OS picks) and wait for the vehicle's HEARTBEAT
        (component 1); with ``signing_key`` every
        frame sent is signed and every frame received must be (MAVLink 2 signing). Once the
        vehicle's address is known, datagrams from any other address are dropped unread (until
        the vehicle is lost: a restarted vehicle may come back from elsewhere).

        With ``vehicle_port`` (the vehicle's own API port) a HEARTBEAT goes there every
        HELLO_INTERVAL_S while waiting, as a ``udpout`` client does: the vehicle answers
        whoever sends to it, so its API link needs no remote port agreed beforehand.

        Raises VehicleTimeout without one within ``timeout_s``, PortTaken (core/endpoint.py)
        naming the port and its holder if it cannot be bound; returns early (without a
        vehicle address) when ``should_stop()`` turns true.
        """
        sock = bind_udp(host, api_port, "the vehicle's API link",
                        "another deploy, ground station or mavsdk_server")
        try:
            sock.setblocking(False)
            link = cls(sock, system_id, signing_key)
            deadline = time.monotonic() + timeout_s
            hello_at = time.monotonic()
            while link.state.heartbeats == 0 and not should_stop():
                now = time.monotonic()
                remaining = deadline - now
                if remaining <= 0:
                    raise VehicleTimeout(f"no HEARTBEAT from system {system_id} component "
                                         f"{VEHICLE_COMPONENT} on udp {host}:"
                                         f"{sock.getsockname()[1]} within {timeout_s:g} s")
                if vehicle_port is not None and now >= hello_at:
                    link._hello((host, vehicle_port))
                    hello_at = now + HELLO_INTERVAL_S
                link._receive_one(min(remaining, 0.1, max(hello_at - now, 0.0)))
        except BaseException:
            sock.close()
            raise
        if link.vehicle_address is not None:
            log.info("connected to vehicle %d at %s:%d", system_id, *link.vehicle_address)
        return link

    def _hello(self, address: tuple[str, int]) -> None:
        """One HEARTBEAT of an onboard controller to ``address`` (signed when the link signs)."""
        msg = codec.heartbeat(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID,
                              0, 0, mavlink.MAV_STATE_ACTIVE)
        try:
            self._sock.sendto(wire.pack(msg, self._mav, self.signer), address)
        except OSError as exc:
            log.debug("hello to %s failed: %s", address, exc)

    # ---- receiving ---------------------------------------------------------------------------

    def next_frame(self, timeout_s: float) -> MessageFrame | None:
        """The newest sensor frame, or None if none completed within ``timeout_s``.

        What is already queued is processed first, so a controller that fell behind a
        real-time vehicle gets the newest frame (the superseded frames' texts and new-boot
        marks are kept). Then it waits, and returns as soon as a datagram completes a frame:
        nothing else is received between a frame's arrival and its command.
        """
        self.settle()
        while self._receive_one(0.0):
            pass
        deadline = time.monotonic() + timeout_s
        while not self._frames:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self._check_lost()
                return None
            if not self._receive_one(min(remaining, 0.1)):
                self._check_lost()
        frame = self._frames.popleft()
        if self._frames:
            frame = self._merge_newest(frame)
        return frame

    def _merge_newest(self, oldest: MessageFrame) -> MessageFrame:
        """The newest queued frame, carrying the texts and new-boot marks of the older ones."""
        older = [oldest, *list(self._frames)[:-1]]
        newest = self._frames[-1]
        self._frames.clear()
        self.stats.skipped_frames += len(older)
        texts = tuple(t for f in older for t in f.texts) + newest.texts
        new_boot = newest.new_boot or any(f.new_boot for f in older)
        return dataclasses.replace(newest, texts=texts, new_boot=new_boot)

    def _check_lost(self) -> None:
        """Mark the vehicle lost after LOST_AFTER_S without a message from it."""
        silent_s = time.monotonic() - self._last_heard
        if not self.lost and silent_s >= LOST_AFTER_S:
            self.lost = True
            self._event("lost", f"no message from vehicle {self.system_id} for "
                        f"{silent_s:.1f} s", logging.WARNING)

    def _receive_one(self, wait_s: float) -> bool:
        """Wait up to wait_s for one datagram and process it; False if none came.

        The socket is non-blocking: with ``wait_s`` 0 this is one recvfrom, otherwise a poll
        and a recvfrom (no per-call timeout set-up on the socket).
        """
        self.settle()
        if wait_s > 0 and not self._poll.poll(wait_s * 1e3):
            return False
        try:
            data, addr = self._sock.recvfrom(65535)
        except (BlockingIOError, InterruptedError):
            return False
        except OSError as exc:  # e.g. ICMP port unreachable surfaced by the kernel
            log.debug("receive failed: %s", exc)
            return False
        self._rx_ns = time.perf_counter_ns()
        self.stats.datagrams += 1
        if self.vehicle_address is not None and addr != self.vehicle_address and not self.lost:
            self._drop("foreign_address")  # not the vehicle: never parsed
            return True
        self._rx_addr = addr
        self._walk(data)
        return True

    def _walk(self, data: bytes) -> None:
        """Check, count and use each MAVLink 2 frame of one datagram (wire.scan),
        resynchronising on the next magic byte after a frame that fails its CRC."""
        i, n = 0, len(data)
        while i < n:
            kind, start, end, msg_id = wire.scan(data, i)
            if kind != wire.FRAME:
                self._drop("malformed")
                i = end
                continue
            if self.verifier is not None:
                refused = self.verifier.check(data[start:end])
                if refused:
                    self._drop(refused)
                    i = end
                    continue
            if msg_id in _CHECK_LATER:
                self._later.append((msg_id, data[start:end], self._rx_addr))
                i = end
                continue
            decoder = _decoder(msg_id)
            if decoder is None:
                self._drop("unknown_id")
                i = end
                continue
            try:
                msg = decoder.decode(data[start:end])
            except (ValueError, struct.error):
                self._drop("bad_crc")
                i = wire.resync(data, start)
                continue
            self._accept(msg_id, decoder.msg_class.msgname, msg, data[start + 5],
                         data[start + 6])
            i = end

    def settle(self) -> None:
        """Check and count the messages kept for later (HIGHRES_IMU, SYS_STATUS); the link
        calls it before it receives again, a summary before reading ``stats``."""
        later, self._later = self._later, []
        received_addr = self._rx_addr
        for msg_id, frame, addr in later:
            self._rx_addr = addr
            try:
                msg = _DECODERS[msg_id].decode(frame)
            except (ValueError, struct.error):
                self._drop("bad_crc")
                continue
            self._accept(msg_id, _DECODERS[msg_id].msg_class.msgname, msg, frame[5], frame[6])
        self._rx_addr = received_addr

    def _accept(self, msg_id: int, name: str, msg, system: int, component: int) -> None:
        """Count a well-formed message; use it if it is an onboard message of our vehicle."""
        self.stats.received[name] += 1
        if msg_id not in _ONBOARD_IDS:
            self._drop(f"not_onboard:{name}")
            return
        if system != self.system_id or component != VEHICLE_COMPONENT:
            self._drop(f"foreign:{name}")
            return
        finite = _FINITE.get(msg_id)
        if finite is not None and not finite(msg):
            self._drop(f"nonfinite:{name}")
            return
        self._heard()
        if msg_id == ID_OBSTACLE:
            if fan_layout_ok(msg):
                self._close_frame(msg)
            else:
                self._drop(f"bad_layout:{name}")
        elif msg_id == ID_ATTITUDE:
            self._attitude = msg
        elif msg_id == ID_SPEED:
            self._speed = msg
        elif msg_id == ID_DISTANCE:
            self._distance = msg
        elif msg_id == ID_IMU:
            self.imu = msg
        elif msg_id == ID_HEARTBEAT:
            self._heartbeat(msg, self._rx_addr)
        elif msg_id == ID_TEXT:
            self._text(msg)
        elif msg_id == ID_ACK:
            self._ack(msg)

    def _heard(self) -> None:
        """A valid message of our vehicle: it is not lost (any more)."""
        self._last_heard = time.monotonic()
        if self.lost:
            self.lost = False
            self.vehicle_address = self._rx_addr
            self._event("back", f"vehicle {self.system_id} heard again from "
                        f"{self._rx_addr[0]}:{self._rx_addr[1]}", logging.WARNING)

    def _texted(self, text: str) -> None:
        """A complete STATUSTEXT goes with the next frame."""
        self._texts.append(text)

    def _close_frame(self, obstacle) -> None:
        """OBSTACLE_DISTANCE ends the step's frame."""
        stamp = obstacle.time_usec
        last = self._last_stamp
        if stamp == last and self._answer_again(stamp):
            return
        new_boot = last is not None and stamp < last - NEW_BOOT_REGRESSION_US
        if new_boot:
            self.vehicle_address = self._rx_addr
            self._event("new-boot", f"stamps went back from {last} to {stamp} µs: vehicle "
                        f"{self.system_id} restarted", logging.WARNING)
        self._last_stamp = stamp
        self.stats.frames += 1
        self._frames.append(MessageFrame(stamp, obstacle, self._speed, self._attitude,
                                        self._distance, self._rx_ns, tuple(self._texts),
                                        new_boot))
        self._texts.clear()

    def _drop(self, reason: str) -> None:
        """Count one dropped input; log it unless this reason was logged in the last second."""
        self.stats.dropped[reason] += 1
        now = time.monotonic()
        if now - self._drop_logged.get(reason, -math.inf) >= DROP_LOG_INTERVAL_S:
            self._drop_logged[reason] = now
            log.warning("dropped %s from %s (%d so far)", reason, self._rx_addr,
                        self.stats.dropped[reason])

    def _event(self, kind: str, detail: str, level: int) -> None:
        """Record and log a connection change."""
        self.events.append(LinkEvent(round(time.monotonic() - self._opened, 3), kind, detail))
        log.log(level, "link %s: %s", kind, detail)

    # ---- sending -----------------------------------------------------------------------------

    def send_rotor_speeds(self, time_usec: int, rotor_speed_rad_s) -> int:
        """SET_ACTUATOR_CONTROL_TARGET for the frame stamped ``time_usec`` (motors 1..4, rad/s,
        as c = (w - 100) / 1000); perf_counter_ns() when sendto returned."""
        self._send_rotor_speeds(time_usec, rotor_speed_rad_s)
        return time.perf_counter_ns()

    def command(self, cmd: int, *params: float,
                timeout_s: float = COMMAND_TIMEOUT_S) -> int | None:
        """COMMAND_LONG to (system_id, 1), resent until acked (VehicleEndpoint.command); the
        COMMAND_ACK's MAV_RESULT, None on timeout. Frames that arrive meanwhile are kept for
        ``next_frame``."""
        self.settle()
        return super().command(cmd, *params, timeout_s=timeout_s)

    def _wait_until(self, until: float) -> None:
        """Receive one datagram, waiting until ``until`` at most."""
        self._receive_one(until - time.monotonic())
