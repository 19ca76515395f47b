"""The ground station's MAVLink 2 control link to one SITL vehicle (docs/design.md §1: API link).

``with VehicleClient.connect(api_port, system_id) as vehicle:`` binds ``udpin:127.0.0.1:
api_port`` (the port the vehicle sends its API link to), waits for a HEARTBEAT from component 1
of ``system_id`` and answers to the address it came from. In ``instrumented`` lockstep
(docs/design.md §3) the vehicle publishes one frame per control step — HIGHRES_IMU,
ATTITUDE_QUATERNION, VISION_SPEED_ESTIMATE, DISTANCE_SENSOR, OBSTACLE_DISTANCE, then ODOMETRY,
which closes it — and waits for the SET_ACTUATOR_CONTROL_TARGET stamped with that frame's
``time_usec``. ``next_frame`` returns the frame as arrays: x (13,) from ODOMETRY and o (40,)
from the frame's onboard messages, with the STATUSTEXTs and HEARTBEAT seen since the previous
frame.

Parsing is lazy: each datagram is walked frame by frame through the MAVLink 2 headers and only
the message ids this client uses are decoded (CRC checked); every other frame is skipped by its
length. The four messages of every frame are decoded by ``FastDecoder`` from pymavlink's own
message definitions (its struct, field order and CRC extra) into named tuples — the same field
values as pymavlink's ``decode`` at a fraction of its cost; the rare HEARTBEAT, STATUSTEXT and
COMMAND_ACK go through pymavlink itself. A vehicle that sends nothing for ``LOST_AFTER_S`` raises
``VehicleLost``. Optionally every frame received (well-formed by its header) and every frame sent is
appended to a ``.tlog``, one record per frame: 8-byte big-endian unix time in µs, then the raw
frame, the layout pymavlink's tlog readers expect.
"""

from __future__ import annotations

import logging
import math
import socket
import struct
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flightstack.core import codec, wire
from flightstack.core.codec import mavlink
from flightstack.core.commandprotocol import COMMAND_TIMEOUT_S
from flightstack.core.endpoint import (
    EndpointStats,
    VehicleEndpoint,
    VehicleError,
    VehicleLost,
    VehicleTimeout,
    bind_udp,
)
from flightstack.core.observation import observation_from_messages
from flightstack.core.wire import (
    ID_ACK,
    ID_ATTITUDE,
    ID_DISTANCE,
    ID_HEARTBEAT,
    ID_OBSTACLE,
    ID_ODOMETRY,
    ID_PARAM_VALUE,
    ID_SPEED,
    ID_TEXT,
)

log = logging.getLogger(__name__)

LOST_AFTER_S = 3.0
"""No datagram at all for this long (wall time) means the vehicle is gone. A vehicle waiting
in lockstep still sends a HEARTBEAT every second of wall time, so silence is never normal."""
FRAME_TIMEOUT_S = 5.0
"""Default wait for the next frame (lockstep answers within milliseconds)."""
STAMP_MS_US = 1000
"""A time_boot_ms stamp is of the frame's time_usec when within this many µs (one ms)."""

DECODED_IDS = frozenset((ID_ODOMETRY, ID_OBSTACLE, ID_SPEED, ID_ATTITUDE, ID_DISTANCE,
                         ID_HEARTBEAT, ID_TEXT, ID_ACK, ID_PARAM_VALUE))
"""The only message ids this client decodes; all others are skipped by their header."""
_ONBOARD_IDS = (ID_OBSTACLE, ID_SPEED, ID_ATTITUDE, ID_DISTANCE)


_FAST = {msg_id: wire.FastDecoder(mavlink.mavlink_map[msg_id])
         for msg_id in (ID_ODOMETRY, *_ONBOARD_IDS)}
"""The per-step messages, decoded without pymavlink's generic (slow) decode."""

@dataclass(frozen=True, eq=False)
class Frame:
    """One lockstep control step as the vehicle reported it."""

    time_usec: int
    """The step's stamp (simulated µs since boot); answer it with this value."""
    x: np.ndarray
    """(13,) true state from ODOMETRY (motion capture): p_ned_m, v_ned_m_s, q_wxyz,
    w_frd_rad_s."""
    o: np.ndarray
    """(41,) observation from the same step's OBSTACLE_DISTANCE, VISION_SPEED_ESTIMATE,
    ATTITUDE_QUATERNION and DISTANCE_SENSOR (OBSERVATION_WITH_RANGE: the paper's 40-D
    observation first, docs/design.md §4); a frame missing one of them is never delivered."""
    texts: tuple[str, ...]
    """STATUSTEXTs received since the previous frame (chunked texts reassembled)."""
    armed: bool
    """Armed, from the latest HEARTBEAT."""
    custom_mode: int
    """PX4 custom mode (main << 16 | sub << 24), from the latest HEARTBEAT."""
    system_status: int
    """MAV_STATE from the latest HEARTBEAT (EMERGENCY after a crash)."""
    heartbeats: int
    """HEARTBEATs received since the previous frame (0: the heartbeat fields are older)."""

    @property
    def t_s(self) -> float:
        """The stamp in simulated seconds."""
        return codec.seconds_from_usec(self.time_usec)

    @property
    def crash_text(self) -> str:
        """The vehicle's ``CRASH: ...`` report in this frame, '' if none."""
        return next((text for text in self.texts if text.startswith("CRASH:")), "")


@dataclass
class ControlLinkStats(EndpointStats):
    """Counters of the control link (receive side unless noted)."""

    decoded: int = 0
    """Messages decoded (the DECODED_IDS of our vehicle)."""
    skipped_messages: int = 0
    """Frames walked over by their header without decoding."""
    malformed: int = 0
    """Bytes that were not a MAVLink 2 frame, truncated frames, bad CRCs."""
    foreign: int = 0
    """Decodable messages from another system or component, ignored."""
    foreign_datagrams: int = 0
    """Datagrams from an address other than the vehicle's, once it is known: dropped unread."""
    refused_signatures: int = 0
    """Frames refused by the signing check (unsigned, wrongly signed, replayed)."""
    duplicate_frames: int = 0
    """Frames repeated with the stamp of the previous one (the vehicle re-sends a frame its
    controller has not answered: a frame or command was lost), dropped."""
    incomplete_frames: int = 0
    """Frames whose onboard messages were missing or stale: not delivered, waited for again."""


@dataclass
class _Pending:
    """What has arrived since the last completed frame."""

    onboard: dict = field(default_factory=dict)
    """Latest onboard message per id."""
    texts: list[str] = field(default_factory=list)
    """Complete STATUSTEXTs."""
    heartbeats: int = 0
    """HEARTBEATs."""


class VehicleClient(VehicleEndpoint):
    """The control link to one vehicle. Create it with ``VehicleClient.connect``."""

    def __init__(self, sock: socket.socket, system_id: int, source_system: int,
                 source_component: int, signing_key: bytes | None = None, tlog=None):
        super().__init__(sock, system_id, source_system, source_component, signing_key,
                         recent_texts=50)
        self.stats = ControlLinkStats()
        """Link counters."""
        self._tlog = tlog
        self._last_rx = time.monotonic()
        self._pending = _Pending()
        self._frames: deque[Frame] = deque()
        self._last_stamp: int | None = None
        self._param_values: dict[str, float] = {}
        """The last PARAM_VALUE of each parameter name, decoded (INT32 PX4-bytewise)."""

    # ---- lifetime ----------------------------------------------------------------------------

    @classmethod
    def connect(cls, api_port: int, system_id: int = 1, timeout_s: float = 30.0,
                **kwargs) -> VehicleClient:
        """Bind ``udpin:host:api_port`` and wait for the vehicle's HEARTBEAT (component 1);
        ``bind`` and ``wait_for_vehicle`` in one (their options; VehicleTimeout when no
        heartbeat of ``system_id`` arrives within ``timeout_s``)."""
        client = cls.bind(api_port, system_id, **kwargs)
        try:
            client.wait_for_vehicle(timeout_s)
        except BaseException:
            client.close()
            raise
        return client

    @classmethod
    def bind(cls, api_port: int, system_id: int = 1, *, host: str = "127.0.0.1",
             tlog_path: str | Path | None = None, source_system: int = 255,
             source_component: int = 190, signing_key: bytes | None = None) -> VehicleClient:
        """Bind ``udpin:host:api_port`` (0: a port the OS picks, then ``port``), where the
        vehicle's API link sends; a launcher binds first, then starts the vehicle with
        ``--api-remote-port`` set to ``port``, then waits (``wait_for_vehicle``).

        ``tlog_path``: append everything sent and received there. The source ids default to
        a ground station's (255, MAV_COMP_ID_MISSIONPLANNER). With ``signing_key`` every frame
        sent is signed and every frame received must be (MAVLink 2 signing, for a vehicle
        started with ``--signing-key``). Once the vehicle's address is known, datagrams from
        any other address are dropped unread.
        Raises PortTaken (a VehicleError) naming the port when it is taken.
        """
        sock = bind_udp(host, api_port, "the vehicle's API link",
                        "another ground station, mavsdk_server or deploy")
        tlog = None
        try:
            if tlog_path is not None:
                Path(tlog_path).parent.mkdir(parents=True, exist_ok=True)
                tlog = open(tlog_path, "ab")  # noqa: SIM115 - closed by close()
            client = cls(sock, system_id, source_system, source_component, signing_key, tlog)
        except BaseException:
            if tlog is not None:
                tlog.close()
            sock.close()
            raise
        return client

    def close(self) -> None:
        """Close the socket and the tlog (idempotent)."""
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None
        super().close()

    def log_to(self, tlog_path: str | Path | None) -> None:
        """Close the current tlog and append from now on to ``tlog_path`` (None: no log).

        One connection flies many episodes (training); each episode's traffic gets its own
        ``.tlog`` beside its rollout (docs/design.md §5) without reconnecting.
        """
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None
        if tlog_path is not None:
            Path(tlog_path).parent.mkdir(parents=True, exist_ok=True)
            self._tlog = open(tlog_path, "ab")  # noqa: SIM115 - closed by close() or log_to()

    def wait_for_vehicle(self, timeout_s: float) -> None:
        """Receive until the first HEARTBEAT of our vehicle (no loss check: it may be booting);
        VehicleTimeout after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while self.state.heartbeats == 0:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise VehicleTimeout(f"no HEARTBEAT from system {self.system_id} component "
                                     f"{wire.VEHICLE_COMPONENT} on udp port {self.port} within "
                                     f"{timeout_s:g} s")
            self._receive_one(remaining)
        log.info("connected to vehicle %d at %s:%d", self.system_id, *self.vehicle_address)

    # ---- receiving ---------------------------------------------------------------------------

    def next_frame(self, timeout_s: float = FRAME_TIMEOUT_S) -> Frame:
        """The next control step's frame (the newest one, if several completed meanwhile).

        Raises VehicleLost if the vehicle sends nothing for LOST_AFTER_S, VehicleTimeout if
        datagrams arrive but no frame completes within ``timeout_s``.
        """
        deadline = time.monotonic() + timeout_s
        while not self._frames:
            self._receive_until(deadline, "frame")
        frame = self._frames.pop()
        if self._frames:  # superseded frames: keep their texts and heartbeat counts
            older = list(self._frames)
            self._frames.clear()
            self.stats.skipped_frames += len(older)
            texts = tuple(t for f in older for t in f.texts) + frame.texts
            beats = sum(f.heartbeats for f in older) + frame.heartbeats
            frame = Frame(frame.time_usec, frame.x, frame.o, texts, frame.armed,
                          frame.custom_mode, frame.system_status, beats)
        return frame

    def drain(self) -> None:
        """Process every datagram already queued, without waiting.

        After an idle spell (a worker between GPS iterations) the socket holds seconds of old
        telemetry; the next ``next_frame`` then returns the newest frame, not the oldest.
        """
        while self._receive_one(0.0):
            pass

    def _receive_until(self, deadline: float, what: str, wake_at: float = math.inf) -> None:
        """Process a datagram before the deadline, or raise; returns without one at wake_at."""
        now = time.monotonic()
        if now >= deadline:  # checked first: a steady stream of other messages must not hide it
            raise VehicleTimeout(f"vehicle {self.system_id}: no {what} before the timeout "
                                 f"(datagrams still arriving)")
        silent_until = self._last_rx + LOST_AFTER_S
        wait = min(deadline, silent_until, wake_at) - now
        if self._receive_one(max(wait, 0.0)):
            return
        now = time.monotonic()
        if now >= self._last_rx + LOST_AFTER_S:
            raise VehicleLost(f"vehicle {self.system_id} lost: no datagram for "
                              f"{now - self._last_rx:.1f} s (waiting for a {what})")
        if now >= deadline:
            raise VehicleTimeout(f"vehicle {self.system_id}: no {what} before the timeout "
                                 f"(datagrams still arriving)")

    def _receive_one(self, wait_s: float) -> bool:
        """Wait up to wait_s for one datagram and process it; False if none came."""
        try:
            self._sock.settimeout(wait_s if wait_s > 0 else 0.0)
            data, addr = self._sock.recvfrom(65535)
        except (TimeoutError, BlockingIOError, InterruptedError):
            return False
        except OSError as exc:  # e.g. ICMP port unreachable surfaced by the kernel
            log.debug("receive failed: %s", exc)
            return False
        self.stats.datagrams += 1
        if self.vehicle_address is not None and addr != self.vehicle_address:
            self.stats.foreign_datagrams += 1  # not the vehicle: never parsed
            return True
        self._last_rx = time.monotonic()
        self._walk(data, addr)
        return True

    def _walk(self, data: bytes, addr) -> None:
        """Go through the MAVLink 2 frames of one datagram (wire.scan); decode only
        DECODED_IDS, resynchronising on the next magic byte after a frame that fails."""
        stats = self.stats
        i, n = 0, len(data)
        while i < n:
            kind, start, end, msg_id = wire.scan(data, i)
            if kind != wire.FRAME:
                stats.malformed += 1
                i = end
                continue
            if self._tlog is not None:
                self._log(data[start:end])
            if self.verifier is not None and self.verifier.check(data[start:end]):
                stats.refused_signatures += 1
                i = end
                continue
            if msg_id not in DECODED_IDS:
                stats.skipped_messages += 1
                i = end
                continue
            if data[start + 5] != self.system_id or data[start + 6] != wire.VEHICLE_COMPONENT:
                stats.foreign += 1
                i = end
                continue
            fast = _FAST.get(msg_id)
            try:
                if fast is not None:
                    msg = fast.decode(data[start:end])
                else:
                    msg = self._mav.decode(bytearray(data[start:end]))
            except (mavlink.MAVError, struct.error, ValueError, IndexError, TypeError):
                stats.malformed += 1
                i = wire.resync(data, start)
                continue
            stats.decoded += 1
            self._handle(msg_id, msg, addr)
            i = end

    def _handle(self, msg_id: int, msg, addr) -> None:
        """Keep what a decoded message says."""
        if msg_id == ID_ODOMETRY:
            self._close_frame(msg)
        elif msg_id in _ONBOARD_IDS:
            self._pending.onboard[msg_id] = msg
        elif msg_id == ID_HEARTBEAT:
            self._heartbeat(msg, addr)
            self._pending.heartbeats += 1
        elif msg_id == ID_TEXT:
            self._text(msg)
        elif msg_id == ID_ACK:
            self._ack(msg)
        elif msg_id == ID_PARAM_VALUE:
            name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) \
                else bytes(msg.param_id).rstrip(b"\x00").decode(errors="replace")
            self._param_values[name] = codec.param_from_wire(msg.param_value, msg.param_type)

    def _texted(self, text: str) -> None:
        """A complete STATUSTEXT goes with the next frame."""
        self._pending.texts.append(text)

    def _close_frame(self, odometry) -> None:
        """ODOMETRY closes the step: build the frame from it and the step's onboard messages."""
        stamp = odometry.time_usec
        if stamp == self._last_stamp:
            self.stats.duplicate_frames += 1
            self._answer_again(stamp)
            return
        pending = self._pending
        onboard = pending.onboard
        obstacle, speed, att, distance = (onboard.get(i) for i in _ONBOARD_IDS)
        fresh = (obstacle is not None and speed is not None and att is not None
                 and distance is not None and obstacle.time_usec == stamp
                 and speed.usec == stamp
                 and abs(codec.usec_from_boot_ms(att.time_boot_ms) - stamp) < STAMP_MS_US
                 and abs(codec.usec_from_boot_ms(distance.time_boot_ms) - stamp) < STAMP_MS_US)
        if not fresh:
            # A message of the frame was lost or corrupt: wait for the frame again (in
            # lockstep the vehicle repeats an unanswered frame; in real time the next comes).
            self.stats.incomplete_frames += 1
            if self.stats.incomplete_frames == 1:
                log.warning("vehicle %d: frame at %d µs lacks some of its onboard messages "
                            "(lost, or the API link is not instrumented); waiting for it again",
                            self.system_id, stamp)
            return
        self._pending = _Pending()
        self._last_stamp = stamp
        o = observation_from_messages(obstacle, speed, att, distance)
        self.stats.frames += 1
        self._frames.append(Frame(stamp, codec.decode_odometry(odometry), o,
                                  tuple(pending.texts), self.state.armed,
                                  self.state.custom_mode, self.state.system_status,
                                  pending.heartbeats))

    # ---- sending -----------------------------------------------------------------------------

    def send_rotor_speeds(self, time_usec: int, rotor_speed_rad_s) -> None:
        """SET_ACTUATOR_CONTROL_TARGET for the frame stamped ``time_usec`` (motors 1..4, rad/s).

        Refuses (ValueError) a non-finite speed: a NaN must never reach the vehicle.
        """
        speeds = np.asarray(rotor_speed_rad_s, dtype=np.float64)
        if speeds.shape != (4,) or not np.all(np.isfinite(speeds)):
            raise ValueError(f"rotor speeds must be 4 finite values, got {speeds!r}")
        self._send_rotor_speeds(time_usec, speeds)

    def command(self, cmd: int, *params: float, timeout_s: float = COMMAND_TIMEOUT_S) -> int:
        """COMMAND_LONG to (system_id, 1), resent until acked (VehicleEndpoint.command); the
        COMMAND_ACK's MAV_RESULT. Frames that arrive while waiting are kept for
        ``next_frame``. Raises VehicleTimeout without an ack, VehicleLost when the vehicle
        goes silent.
        """
        result = super().command(cmd, *params, timeout_s=timeout_s)
        if result is None:
            raise VehicleTimeout(f"no COMMAND_ACK of command {cmd} within {timeout_s:g} s")
        return result

    def _wait_until(self, until: float) -> None:
        """Receive until ``until`` (VehicleLost when the vehicle goes silent meanwhile)."""
        self._receive_until(math.inf, "COMMAND_ACK", wake_at=until)

    def set_parameter(self, name: str, value: float, integer: bool,
                      timeout_s: float = COMMAND_TIMEOUT_S) -> None:
        """PARAM_SET, sent again every ``codec.COMMAND_RESEND_S`` until the vehicle's
        PARAM_VALUE echo shows the value (PX4's parameter protocol; an integer goes INT32
        bytewise). An echo of another value may be a late answer to an earlier set, so it
        only counts as a refusal if no echo of the value comes before the timeout: then
        VehicleError naming the value the vehicle holds. VehicleLost as ``command``."""
        self._param_values.pop(name, None)
        deadline = time.monotonic() + timeout_s
        resend_at = 0.0
        while self._param_values.get(name) != value:
            if time.monotonic() >= resend_at:
                self._send(codec.param_set(self.system_id, name, value, integer))
                resend_at = time.monotonic() + codec.COMMAND_RESEND_S
            try:
                self._receive_until(deadline, f"PARAM_VALUE of {name}", wake_at=resend_at)
            except VehicleTimeout:
                held = self._param_values.get(name)
                if held is None:
                    raise
                raise VehicleError(f"vehicle {self.system_id} refused {name} = {value:g} (it "
                                   f"holds {held:g})") from None

    def _send_bytes(self, buf: bytes) -> None:
        """Send one frame to the vehicle, log it."""
        super()._send_bytes(buf)
        if self._tlog is not None:
            self._log(buf)

    def _log(self, frame: bytes) -> None:
        """One tlog record: 8-byte big-endian unix time in µs, then the frame's bytes."""
        self._tlog.write(codec.tlog_record(frame, time.time()))
