"""The vehicle's answer to each message it receives (docs/design.md §1–§2).

``MessageHandlers`` decodes what arrives into the records of flightstack/mavlink/inbox.py (motor
commands, setpoints, sticks, MAV_CMDs, parameter updates, other components' batteries, a follow
target's reports) and puts them in the vehicle's inbox, which the server drains into the
commander, the navigator, the flight control and the reported batteries; it touches no vehicle
state. What the MAVLink layer answers by itself, as PX4's mavlink module does, it answers on the
link: parameters, signing, time sync, ping, MAVLink FTP (flightstack/mavlink/ftp.py, one server
per link, serving param.pck and the component metadata of flightstack/mavlink/metadata.py),
REQUEST_EVENT (flightstack/mavlink/eventsender.py) and the mission protocol
(flightstack/autopilot/mission.py). ``handle`` first forwards
a received message to the other links as PX4's links started with ``-f`` do (``forward``), then
dispatches it to ``_on_<message name>`` (or the mission service's handler) after the address
check, and turns bad content into a counted reject.
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from flightstack.autopilot import offboard
from flightstack.autopilot.followtarget import TargetFix
from flightstack.autopilot.manual import Sticks
from flightstack.autopilot.mission import MissionService
from flightstack.autopilot.paramtable import ParameterTable
from flightstack.core import codec, modes
from flightstack.core.codec import mavlink
from flightstack.mavlink import metadata, parampck
from flightstack.mavlink.eventsender import EventSender
from flightstack.mavlink.ftp import FtpPayload, FtpServer
from flightstack.mavlink.inbox import CommandRequest, Inbox, MotorCommand, ParameterUpdate
from flightstack.mavlink.link import Link, sign_links

TEXT_MIN_INTERVAL_S = 1.0
"""Rate limit of repeated reject reports (wall time)."""


@dataclass
class RejectLog:
    """Counts of bad input that is not a link-level parse failure."""

    counts: dict[str, int] = field(default_factory=dict)
    """Rejects by kind."""
    last_text: dict[str, float] = field(default_factory=dict)
    """Wall time of the last report of each kind."""

    def add(self, kind: str) -> bool:
        """Count one; True when a report is due (rate-limited)."""
        self.counts[kind] = self.counts.get(kind, 0) + 1
        now = time.monotonic()
        if now - self.last_text.get(kind, -math.inf) >= TEXT_MIN_INTERVAL_S:
            self.last_text[kind] = now
            return True
        return False


@dataclass
class MessageHandlers:
    """The message handlers of the vehicle process (module docstring)."""

    system_id: int
    """The vehicle's MAVLink system id (the address check's)."""
    links: list[Link]
    """The vehicle's links (what one receives is forwarded to the others; signing is theirs)."""
    inbox: Inbox
    """Where the decoded records go."""
    params: ParameterTable
    """The parameter table PARAM_* read and set."""
    missions: MissionService
    """The mission protocol's side of the vehicle."""
    rejects: RejectLog
    """Counts of bad input."""
    say: Callable[[int, str], None]
    """STATUSTEXT on every link now."""
    clock: Callable[[], float]
    """The simulated time (TIMESYNC's)."""
    motors: int = 4
    """The airframe's motors: a motor command's controls 1..motors."""
    events: EventSender = field(default_factory=EventSender)
    """The vehicle's sent events, which REQUEST_EVENT asks for again."""
    event_links: frozenset[str] = frozenset()
    """The links that carry events (the server's choice, docs/design.md §1)."""
    ftp: dict[str, FtpServer] = field(init=False)
    """Each link's MAVLink FTP server, by link name."""

    def __post_init__(self) -> None:
        self.ftp = {link.name: FtpServer(self.params, self._apply_upload, files=metadata.FILES)
                    for link in self.links}

    def _addressed_to_us(self, msg) -> bool:
        """Commands for system 0 or ours, component 0 or 1."""
        system = getattr(msg, "target_system", 0)
        component = getattr(msg, "target_component", 0)
        return system in (0, self.system_id) and component in (0, 1)

    def handle(self, link: Link, msg) -> None:
        """Forward one received message, then dispatch it."""
        kind = msg.get_type()
        self.forward(link, msg, kind)
        handler = getattr(self, f"_on_{kind.lower()}", None) or self.missions.handler(kind)
        if handler is None:
            return
        if hasattr(msg, "target_system") and not self._addressed_to_us(msg):
            return
        try:
            handler(link, msg)
        except (ValueError, OverflowError, TypeError, struct.error) as exc:
            if self.rejects.add("bad_content"):
                self.say(mavlink.MAV_SEVERITY_WARNING, f"Rejected {kind}: {exc}")

    def forward(self, link: Link, msg, kind: str) -> None:
        """Pass a received message on, as it is, to every other link that has heard the
        component it is addressed to (any component for a broadcast), as PX4 does between its
        links started with ``-f``, which all of PX4 SITL's are (mavlink_main.cpp
        ``Mavlink::forward_message``): a message addressed to the autopilot alone stays here,
        a HEARTBEAT goes on only with MAV_HB_FORW_EN = 1 (PX4's default). The receiving link's
        allow-list applies (``Link.send_frame``)."""
        system = getattr(msg, "target_system", 0)
        component = getattr(msg, "target_component", 0)
        if system == self.system_id and component == mavlink.MAV_COMP_ID_AUTOPILOT1:
            return
        if kind == "HEARTBEAT" and not self.params["MAV_HB_FORW_EN"]:
            return
        for other in self.links:
            if other is not link and other.heard(system, component):
                other.send_frame(bytes(msg.get_msgbuf()), kind)

    def _on_set_actuator_control_target(self, link: Link, msg) -> None:
        """Motor command (docs/design.md §2): NaN/inf drops it; values outside [0, 1] clamp."""
        controls = codec.decode_actuator_controls(msg, self.motors)
        if msg.group_mlx != 0:
            return
        if not all(map(math.isfinite, controls)):
            if self.rejects.add("nonfinite_motor_command"):
                self.say(mavlink.MAV_SEVERITY_WARNING, "Rejected non-finite motor command")
            return
        if not all(0.0 <= c <= 1.0 for c in controls) and self.rejects.add(
                "clamped_motor_command"):
            self.say(mavlink.MAV_SEVERITY_NOTICE, "Motor command outside [0, 1] clamped")
        self.inbox.put(MotorCommand(controls, msg.time_usec, link.name))

    def _on_set_position_target_local_ned(self, link: Link, msg) -> None:
        """Offboard position, velocity, acceleration and heading setpoint (by type_mask)."""
        self.inbox.put(codec.decode_position_target_local(msg))

    def _on_set_position_target_global_int(self, link: Link, msg) -> None:
        """The same with a latitude, longitude and altitude."""
        self.inbox.put(codec.decode_position_target_global(msg))

    def _on_set_attitude_target(self, link: Link, msg) -> None:
        """Offboard attitude (or body-rate) setpoint with collective thrust."""
        try:
            setpoint = offboard.attitude_setpoint(*codec.decode_attitude_target(msg))
        except offboard.SetpointError as exc:
            self.refuse_setpoint(exc)
            return
        self.inbox.put(setpoint)

    def refuse_setpoint(self, exc: Exception) -> None:
        """Count a refused setpoint and say why (rate-limited)."""
        if self.rejects.add("bad_setpoint"):
            self.say(mavlink.MAV_SEVERITY_WARNING, f"Rejected setpoint: {exc}")

    def _on_manual_control(self, link: Link, msg) -> None:
        """MANUAL_CONTROL sticks for POSCTL, ALTCTL, STABILIZED, MANUAL and ACRO."""
        self.inbox.put(Sticks.clamped(*codec.decode_manual_control(msg)))

    def _on_follow_target(self, link: Link, msg) -> None:
        """FOLLOW_TARGET: where the target of AUTO.FOLLOW_TARGET is. As PX4's receiver, the
        capability bits are not read: a position needs a latitude and longitude in range and a
        finite altitude (MAVSDK sends a missing position as an out-of-range latitude and a NaN
        altitude), a velocity three finite components."""
        lat, lon = codec.degrees_from_e7(msg.lat), codec.degrees_from_e7(msg.lon)
        alt = float(msg.alt)
        if not (abs(lat) <= 90.0 and abs(lon) <= 180.0 and math.isfinite(alt)):
            lat = lon = alt = math.nan
        velocity = np.array(msg.vel, dtype=np.float64)
        if not np.all(np.isfinite(velocity)):
            velocity[:] = math.nan
        self.inbox.put(TargetFix(self.clock(), (lat, lon, alt), velocity))

    def _on_battery_status(self, link: Link, msg) -> None:
        """A battery another component reports (flightstack/autopilot/batteries.py takes or
        leaves it)."""
        self.inbox.put(codec.decode_battery_status(msg))

    def _on_command_long(self, link: Link, msg) -> None:
        """COMMAND_LONG: positions in params 5..7 as latitude, longitude (deg), altitude AMSL."""
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                  msg.param7)
        self._command(link, msg, msg.command, params, mavlink.MAV_FRAME_GLOBAL)

    def _on_command_int(self, link: Link, msg) -> None:
        """COMMAND_INT: x, y latitude and longitude in 1e-7 deg (INT32_MAX: unset), z the
        altitude in the message's frame (``codec.decode_command_int``)."""
        self._command(link, msg, msg.command, tuple(codec.decode_command_int(msg)), msg.frame)

    def _command(self, link: Link, msg, command: int, p: tuple[float, ...], frame: int) -> None:
        """A MAV_CMD for the inbox (flightstack/mavlink/commands.py; acknowledged when applied)."""
        self.inbox.put(CommandRequest(command, p, frame, link.name,
                                      (msg.get_srcSystem(), msg.get_srcComponent()),
                                      (msg.target_system, getattr(msg, "target_component", 0))))

    def _on_set_mode(self, link: Link, msg) -> None:
        """The legacy SET_MODE message (answered through COMMAND_ACK of DO_SET_MODE)."""
        main, sub = modes.mode_from_custom(msg.custom_mode)
        self._command(link, msg, mavlink.MAV_CMD_DO_SET_MODE,
                      (float(msg.base_mode), float(main), float(sub), 0.0, 0.0, 0.0, 0.0),
                      mavlink.MAV_FRAME_GLOBAL)

    def _on_param_request_list(self, link: Link, msg) -> None:
        """Send every parameter."""
        if link.allowed is not None:
            return
        for i in range(len(self.params)):
            self._send_param(link, i)

    def _on_param_request_read(self, link: Link, msg) -> None:
        """One parameter by index, or by name when the index is -1."""
        if link.allowed is not None:
            return
        index = msg.param_index
        if index < 0:
            index = self.params.index(_param_name(msg.param_id))
        if 0 <= index < len(self.params):
            self._send_param(link, index)
        else:
            self.rejects.add("unknown_param")
            self._unknown_param(link, _param_name(msg.param_id) if msg.param_index < 0
                                else f"index {msg.param_index}")

    def _on_param_set(self, link: Link, msg) -> None:
        """Set and echo a parameter; a refused value is echoed unchanged with the reason."""
        if link.allowed is not None:
            return
        name = _param_name(msg.param_id)
        value = self.params.from_wire(name, msg.param_value, msg.param_type)
        if self.params.index(name) < 0:
            self.rejects.add("unknown_param")
            self._unknown_param(link, name)
            return
        reason = self.params.set(name, value)
        if reason:
            self.rejects.add("bad_param")
            self.say(mavlink.MAV_SEVERITY_WARNING, f"Parameter refused: {reason}")
        else:
            self.inbox.put(ParameterUpdate(name))
        self._send_param(link, self.params.index(name))

    def broadcast_param(self, name: str) -> None:
        """A changed parameter's PARAM_VALUE on every link that serves parameters, unasked,
        as PX4's parameter manager sends every changed value after its parameter_update: what
        a client that watches a parameter (MAVSDK's subscriptions, which the echo of its own
        PARAM_SET does not reach) sees change."""
        index = self.params.index(name)
        for link in self.links:
            if link.allowed is None:
                self._send_param(link, index)

    def _unknown_param(self, link: Link, what: str) -> None:
        """PX4's answer to a parameter it does not have: a STATUSTEXT to the asker, no
        PARAM_VALUE (the client's own retries then time out, as against PX4)."""
        link.send_text(mavlink.MAV_SEVERITY_INFO, f"[pm] unknown param: {what}")

    def _send_param(self, link: Link, index: int) -> None:
        """PARAM_VALUE for one index."""
        spec = self.params.spec(index)
        value, kind = self.params.wire_value(spec.name)
        link.send(mavlink.MAVLink_param_value_message(
            spec.name.encode(), value, kind, len(self.params), index))

    def _on_setup_signing(self, link: Link, msg) -> None:
        """SETUP_SIGNING: a new key, taken only on a link that is signed already (the message
        passed the present key's check); without signing it is refused, as PX4 refuses it on
        an insecure link."""
        if link.verifier is None:
            if self.rejects.add("setup_signing"):
                self.say(mavlink.MAV_SEVERITY_WARNING,
                         "SETUP_SIGNING refused: signing is off on this link (start "
                            "the vehicle with --signing-key)")
            return
        self.say(mavlink.MAV_SEVERITY_INFO,
                 "Signing: new key set")  # signed with the old key: the sender reads it
        sign_links(self.links, bytes(msg.secret_key))

    def _on_timesync(self, link: Link, msg) -> None:
        """Answer TIMESYNC requests (tc1 == 0) with the simulated clock in ns."""
        if msg.tc1 == 0 and link.allowed is None:
            link.send(codec.timesync_reply(self.clock(), msg.ts1))

    def _on_ping(self, link: Link, msg) -> None:
        """Answer a PING request (target 0/0) to its sender."""
        if msg.target_system == 0 and link.allowed is None:
            link.send(mavlink.MAVLink_ping_message(msg.time_usec, msg.seq, msg.get_srcSystem(),
                                                   msg.get_srcComponent()))

    def _on_file_transfer_protocol(self, link: Link, msg) -> None:
        """MAVLink FTP: the link's server answers (flightstack/mavlink/ftp.py), to the sender."""
        if link.allowed is not None:
            return
        sender = (msg.get_srcSystem(), msg.get_srcComponent())
        for reply in self.ftp[link.name].handle(FtpPayload.decode(bytes(msg.payload)), sender):
            link.send(mavlink.MAVLink_file_transfer_protocol_message(
                0, *sender, list(reply.encode())))

    def _on_request_event(self, link: Link, msg) -> None:
        """REQUEST_EVENT: the events of its range again, or RESPONSE_EVENT_ERROR, to the
        sender on a link that carries events."""
        if link.name not in self.event_links:
            return
        for answer in self.events.answer(msg.first_sequence, msg.last_sequence,
                                         (msg.get_srcSystem(), msg.get_srcComponent())):
            link.send(answer)

    def _apply_upload(self, entries: list[parampck.PckEntry]) -> None:
        """An uploaded param.pck's parameters, set as PARAM_SET sets them: names the table lacks
        and read-only ones skipped (PX4's mavlink_ftp_param.cpp), a value the table refuses
        said (the first, and how many), each changed one broadcast (``ParameterUpdate``)."""
        refused = []
        for entry in entries:
            index = self.params.index(entry.name)
            if index < 0 or self.params.spec(index).read_only:
                continue
            before = self.params[entry.name]
            reason = self.params.set(entry.name, parampck.entry_value(
                entry, self.params.spec(index).integer))
            if reason:
                refused.append(reason)
            elif self.params[entry.name] != before:
                self.inbox.put(ParameterUpdate(entry.name))
        if refused:
            self.rejects.add("bad_param")
            more = f" (and {len(refused) - 1} more)" if len(refused) > 1 else ""
            self.say(mavlink.MAV_SEVERITY_WARNING, f"Parameter refused: {refused[0]}{more}")


def _param_name(raw) -> str:
    """PARAM ids arrive as str or bytes, NUL-padded to 16."""
    if isinstance(raw, bytes):
        raw = raw.decode(errors="replace")
    return raw.split("\x00", 1)[0]
