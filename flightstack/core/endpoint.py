"""What the vehicle's two API-link peers share: the ground station's ``VehicleClient``
(groundstation/client.py) and deploy's ``OnboardLink`` (deploy/onboardlink.py).

One UDP socket bound where the vehicle's API link sends (port 0: one the OS picks), the
vehicle's address learned from its first HEARTBEAT and its state from the latest, MAVLink 2
signing of every frame sent and a check of every frame received (docs/design.md §2, signing),
STATUSTEXTs reassembled from their chunks, COMMAND_LONG sent again until its COMMAND_ACK
(core/commandprotocol.py), and the lockstep motor command kept, so that a frame the vehicle repeats
because the answer was lost gets the same bytes again (docs/design.md §3).

Each peer walks its datagrams its own way (the client decodes lazily, deploy checks all it
receives as onboard input), so receiving stays in the subclasses: they hand what they decode to
``_heartbeat``, ``_text`` and ``_ack``, and implement ``_wait_until``, which ``command`` waits with.
"""

from __future__ import annotations

import logging
import socket
from collections import deque
from dataclasses import dataclass

from flightstack.core import codec, ports, wire
from flightstack.core.codec import mavlink
from flightstack.core.commandprotocol import until_acked
from flightstack.core.signing import Signer, Verifier

log = logging.getLogger(__name__)

RECEIVE_BUFFER_BYTES = 1 << 20
"""The socket's receive buffer: seconds of telemetry queue up while a peer is busy."""


class VehicleError(RuntimeError):
    """The vehicle did not answer as the link needs."""


class VehicleLost(VehicleError):
    """The vehicle stopped sending (process gone, link down)."""


class VehicleTimeout(VehicleError, TimeoutError):
    """The vehicle is alive but what we waited for (heartbeat, frame, ack) did not come."""


class PortTaken(VehicleError):
    """The port to bind is taken (the message names it and who holds it)."""


def bind_udp(host: str, port: int, what: str, others: str) -> socket.socket:
    """A UDP socket bound to ``host:port`` (0: a port the OS picks) with a large receive
    buffer. A taken port raises PortTaken naming it, ``what`` it was for and who holds it
    (the OS's answer, else the guess ``others``)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        held = ports.holder(port) or f" ({others} holds it?)"
        raise PortTaken(f"cannot bind udp {host}:{port} for {what}: {exc.strerror}"
                        f"{held}") from exc
    return sock


@dataclass
class VehicleState:
    """What the vehicle's HEARTBEATs say (updated as they arrive)."""

    heartbeats: int = 0
    """HEARTBEATs received so far: a change means new information."""
    armed: bool = False
    """MAV_MODE_FLAG_SAFETY_ARMED of the latest HEARTBEAT."""
    custom_mode: int = 0
    """PX4 custom mode (main << 16 | sub << 24) of the latest HEARTBEAT."""
    system_status: int = 0
    """MAV_STATE of the latest HEARTBEAT (EMERGENCY after a crash)."""


@dataclass
class EndpointStats:
    """The counters every peer keeps (each adds its own)."""

    datagrams: int = 0
    """UDP datagrams received."""
    frames: int = 0
    """Control-step frames completed."""
    skipped_frames: int = 0
    """Completed frames superseded by a newer one before they were used (never in lockstep;
    a real-time vehicle runs ahead of a slow peer)."""
    sent: int = 0
    """Frames sent (motor commands and COMMAND_LONGs)."""
    resent_commands: int = 0
    """Motor commands sent again for a repeated frame already answered (a lost answer)."""


class VehicleEndpoint:
    """A peer of one vehicle's API link; subclasses receive (see the module docstring)."""

    stats: EndpointStats

    def __init__(self, sock: socket.socket, system_id: int, source_system: int,
                 source_component: int, signing_key: bytes | None, recent_texts: int):
        self.system_id = system_id
        """The vehicle's MAVLink system id."""
        self.state = VehicleState()
        """The vehicle's latest HEARTBEAT."""
        self.recent_texts: deque[str] = deque(maxlen=recent_texts)
        """The vehicle's latest STATUSTEXTs, oldest first (why a command was denied)."""
        self.vehicle_address: tuple[str, int] | None = None
        """Where the vehicle's API link sends from; commands go there."""
        self.port: int = sock.getsockname()[1]
        """The bound udp port, where the vehicle sends (kept after the socket is closed)."""
        self.signer = Signer(signing_key) if signing_key is not None else None
        """Signs every frame sent (None: unsigned)."""
        self.verifier = Verifier(signing_key) if signing_key is not None else None
        """Accepts only frames signed with the vehicle's key (None: any)."""
        self._sock = sock
        self._mav = mavlink.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        self._acks: dict[int, int] = {}
        self._texts_in = codec.StatusTextAssembler()
        self._last_command: tuple[int, bytes, list[float]] | None = None

    def close(self) -> None:
        """Close the socket (idempotent)."""
        self._sock.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ---- what the subclasses decode ----------------------------------------------------------

    def _heartbeat(self, msg, address: tuple[str, int]) -> None:
        """Our vehicle's HEARTBEAT: its state; the first one gives its address."""
        state = self.state
        state.heartbeats += 1
        state.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        state.custom_mode = msg.custom_mode
        state.system_status = msg.system_status
        if self.vehicle_address is None:
            self.vehicle_address = address

    def _text(self, msg) -> None:
        """STATUSTEXT: whole, or the last chunk of a longer text (codec.StatusTextAssembler)."""
        text = self._texts_in.add(msg.id, msg.text)
        if text is not None:
            log.info("vehicle %d: %s", self.system_id, text)
            self.recent_texts.append(text)
            self._texted(text)

    def _texted(self, text: str) -> None:
        """A complete STATUSTEXT, for the subclass to hand on with its next frame."""

    def _ack(self, msg) -> None:
        """COMMAND_ACK addressed to us (or to everyone): the command's latest result."""
        if msg.target_system in (0, self._mav.srcSystem):
            self._acks[msg.command] = msg.result

    # ---- sending -----------------------------------------------------------------------------

    def command(self, cmd: int, *params: float, timeout_s: float) -> int | None:
        """COMMAND_LONG to (system_id, 1); the COMMAND_ACK's final MAV_RESULT, None on timeout.

        Sent again every ``codec.COMMAND_RESEND_S`` without an ack (the command protocol's
        retransmission: a LAND must not be lost with one datagram). What arrives meanwhile is
        received as usual (in lockstep the vehicle answers between frames without advancing).
        """
        if len(params) > 7:
            raise ValueError(f"COMMAND_LONG takes at most 7 params, got {len(params)}")
        self._acks.pop(cmd, None)
        return until_acked(
            lambda attempt: self._send(codec.command_long(self.system_id, cmd, params, attempt)),
            lambda: self._acks.get(cmd), self._wait_until, timeout_s)

    def _wait_until(self, until: float) -> None:
        """Receive until the monotonic time ``until`` or an ack, whichever first."""
        raise NotImplementedError

    def _send_rotor_speeds(self, time_usec: int, rotor_speed_rad_s) -> None:
        """SET_ACTUATOR_CONTROL_TARGET for the frame stamped ``time_usec`` (motors 1..4, rad/s),
        kept for ``_answer_again``."""
        mav = self._mav
        seq = mav.seq
        mav.seq = (seq + 1) % 256
        speeds = [float(w) for w in rotor_speed_rad_s]
        buf = wire.rotor_speed_frame(time_usec, speeds, self.system_id, seq,
                                     mav.srcSystem, mav.srcComponent, self.signer)
        self._last_command = (int(time_usec), buf, speeds)
        self._send_bytes(buf)

    def _answer_again(self, stamp: int) -> bool:
        """The vehicle repeats the frame stamped ``stamp``: if we answered it, our answer was
        lost or late, so it goes again (True): the same bytes, or on a signed link a new frame
        with its own signature, since the same signed bytes twice are a replay the vehicle must
        refuse when the first copy did arrive. Either copy answers the same frame, which the
        vehicle steps once."""
        last = self._last_command
        if last is None or last[0] != stamp:
            return False
        self.stats.resent_commands += 1
        if self.signer is None:
            self._send_bytes(last[1])
        else:
            self._send_rotor_speeds(stamp, last[2])
        return True

    def _send(self, msg) -> None:
        """Pack a pymavlink message (signed when we sign) and send it."""
        self._send_bytes(wire.pack(msg, self._mav, self.signer))

    def _send_bytes(self, buf: bytes) -> None:
        """Send one frame to the vehicle (a send error is left to the loss check)."""
        try:
            self._sock.sendto(buf, self.vehicle_address)
        except OSError as exc:
            log.debug("send failed: %s", exc)
        self.stats.sent += 1
