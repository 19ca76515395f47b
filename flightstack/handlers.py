"""The vehicle's answer to each message it receives: motor commands and setpoints, manual
control, commands, modes, parameters, signing, time sync, ping and FTP (docs/design.md §1–§2).

``MessageHandlers`` is a part of ``SitlServer`` (flightstack/server.py), which inherits it:
``_handle`` dispatches a received message to ``_on_<message name>`` (or the mission
service's handler), after the address check, and turns bad content into a counted reject.
"""

from __future__ import annotations

import math
import struct

import numpy as np

from flightstack import commands, fence, offboard
from flightstack.core import codec, modes, signing
from flightstack.core.codec import mavlink
from flightstack.core.layout import CONTROL_PERIOD_S
from flightstack.core.messages import MESSAGE_NAMES
from flightstack.link import Link
from flightstack.manual import Sticks
from flightstack.mission import FENCE
from flightstack.sensors import NoiseStd

FTP_NAK = 129
FTP_ACK = 128
FTP_ERR_UNKNOWN_COMMAND = 7
FTP_ERR_FILE_NOT_FOUND = 10
"""MAVLink FTP opcodes and error codes of the NAKs the vehicle answers with (it serves no
files)."""


class MessageHandlers:
    """The message handlers of the vehicle process (module docstring); their state is the
    server's."""

    def _addressed_to_us(self, msg) -> bool:
        """Commands for system 0 or ours, component 0 or 1."""
        system = getattr(msg, "target_system", 0)
        component = getattr(msg, "target_component", 0)
        return system in (0, self.system_id) and component in (0, 1)

    def _handle(self, link: Link, msg) -> None:
        """Dispatch one received message."""
        kind = msg.get_type()
        handler = getattr(self, f"_on_{kind.lower()}", None) or self.missions.handler(kind)
        if handler is None:
            return
        if hasattr(msg, "target_system") and not self._addressed_to_us(msg):
            return
        try:
            handler(link, msg)
        except (ValueError, OverflowError, TypeError, struct.error) as exc:
            if self.rejects.add("bad_content"):
                self._say(4, f"Rejected {kind}: {exc}")

    def _on_set_actuator_control_target(self, link: Link, msg) -> None:
        """Motor command (docs/design.md §2): NaN/inf drops it; values outside [0, 1] clamp."""
        controls = codec.decode_actuator_controls(msg)
        if msg.group_mlx != 0:
            return
        if not all(map(math.isfinite, controls)):
            if self.rejects.add("nonfinite_motor_command"):
                self._say(4, "Rejected non-finite motor command")
            return
        if not all(0.0 <= c <= 1.0 for c in controls) and self.rejects.add(
                "clamped_motor_command"):
            self._say(5, "Motor command outside [0, 1] clamped")
        current = msg.time_usec == codec.time_usec(self.t_s)
        if link is self.api and self.lockstep_active and self.controller_answered and not current:
            self.stale_commands += 1  # an answer to an earlier frame, late or repeated: not ours
            return
        self.autopilot.motor_command(self.t_s, controls)
        if link is self.api and self.config.lockstep:
            if current:
                self.controller_answered = True
                self._released = True
                if not self.lockstep_active:
                    self.lockstep_active = True
                    self._say(6, "Lockstep: controller answered, back in lockstep")

    def _on_set_position_target_local_ned(self, link: Link, msg) -> None:
        """Offboard position, velocity, acceleration and heading setpoint (by type_mask)."""
        self._trajectory(codec.decode_position_target_local(msg))

    def _on_set_position_target_global_int(self, link: Link, msg) -> None:
        """The same with a latitude, longitude and altitude."""
        self._trajectory(codec.decode_position_target_global(msg))

    def _trajectory(self, target: codec.PositionTarget) -> None:
        """A position target -> the autopilot's offboard setpoint; unflyable ones are refused."""
        try:
            setpoint = offboard.trajectory_setpoint(target, self.vehicle.x, self.config.home,
                                                    self.home_altitude_amsl_m(),
                                                    self.autopilot.limits())
        except offboard.SetpointError as exc:
            self._refuse_setpoint(exc)
            return
        self.autopilot.offboard_target(self.t_s, setpoint)

    def _on_set_attitude_target(self, link: Link, msg) -> None:
        """Offboard attitude (or body-rate) setpoint with collective thrust."""
        try:
            setpoint = offboard.attitude_setpoint(*codec.decode_attitude_target(msg))
        except offboard.SetpointError as exc:
            self._refuse_setpoint(exc)
            return
        self.autopilot.offboard_target(self.t_s, setpoint)

    def _refuse_setpoint(self, exc: Exception) -> None:
        """Count a refused setpoint and say why (rate-limited)."""
        if self.rejects.add("bad_setpoint"):
            self._say(4, f"Rejected setpoint: {exc}")

    def _on_manual_control(self, link: Link, msg) -> None:
        """MANUAL_CONTROL sticks for POSCTL, ALTCTL, STABILIZED, MANUAL and ACRO."""
        self.autopilot.manual_control(self.t_s, Sticks.clamped(*codec.decode_manual_control(msg)))

    def _on_statustext(self, link: Link, msg) -> None:
        """A STATUSTEXT from a peer (a companion, a ground station) goes on to the other link,
        as PX4 forwards it."""
        for other in self.links:
            if other is not link:
                other.send_frame(bytes(msg.get_msgbuf()), "STATUSTEXT")

    def _on_command_long(self, link: Link, msg) -> None:
        """COMMAND_LONG: positions in params 5..7 as latitude, longitude (deg), altitude AMSL."""
        params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                  msg.param7]
        self._command(link, msg, msg.command, params, mavlink.MAV_FRAME_GLOBAL)

    def _on_command_int(self, link: Link, msg) -> None:
        """COMMAND_INT: x, y latitude and longitude in 1e-7 deg (INT32_MAX: unset), z the
        altitude in the message's frame (``codec.decode_command_int``)."""
        self._command(link, msg, msg.command, codec.decode_command_int(msg), msg.frame)

    def _command(self, link: Link, msg, command: int, p: list[float], frame: int) -> None:
        """Execute a MAV_CMD (flightstack/commands.py) and acknowledge it."""
        handler = commands.HANDLERS.get(command)
        if handler is None:
            self._ack(link, msg, command, mavlink.MAV_RESULT_UNSUPPORTED)
            return
        try:
            reason = handler(self, link, p, frame)
        except (ValueError, OverflowError, struct.error) as exc:  # params no command can use
            self.rejects.add("bad_command")
            reason = f"Command {command} refused: {exc}"
        self._ack(link, msg, command,
                  mavlink.MAV_RESULT_DENIED if reason else mavlink.MAV_RESULT_ACCEPTED, reason)

    def _validate_plan(self, kind: int, items) -> int:
        """A complete upload judged as a whole: a fence's polygons must close."""
        if kind == FENCE:
            try:
                fence.areas_from_items(items, self.config.home)
            except ValueError as exc:
                self._say(4, f"Fence refused: {exc}")
                return mavlink.MAV_MISSION_INVALID
        return mavlink.MAV_MISSION_ACCEPTED

    def _set_current_item(self, seq: int) -> None:
        """MISSION_SET_CURRENT: a refusal is said; MISSION_CURRENT answers either way."""
        reason = self.autopilot.set_current_item(seq, self.vehicle)
        if reason:
            self._say(4, reason)
            self.autopilot.events.messages.append(self.autopilot.mission_current())

    def home_altitude_amsl_m(self) -> float:
        """Altitude of the home point above mean sea level."""
        return self.config.home[2] - float(self.autopilot.home_ned_m[2])

    def reset_command(self, p: list[float]) -> str:
        """MAV_CMD_USER_1: place the vehicle for a new episode (simulation only)."""
        try:
            p_ned_m, yaw_rad, v_ned_m_s = codec.decode_reset_command(p)
        except ValueError as exc:
            self.rejects.add("bad_command")
            return str(exc)
        reason = self.reset_episode(p_ned_m, yaw_rad, v_ned_m_s)
        if reason:
            self.rejects.add("bad_command")
        return reason

    def reset_episode(self, p_ned_m, yaw_rad: float, v_ned_m_s=(0.0, 0.0, 0.0)) -> str:
        """Place the vehicle (docs/design.md §2 reset); '' on success, else why it is infeasible.

        The episode's sensor noise depends on SIM_SEED alone, not on what came before it (a
        vehicle that flew other episodes, or waited a while, draws the same sequence).
        """
        refused = self.sim.place(p_ned_m, yaw_rad, v_ned_m_s,
                                 np.random.default_rng(int(self.params["SIM_SEED"])))
        if refused:
            return refused
        self.autopilot.on_reset()
        n, e, d = (float(v) for v in p_ned_m)
        self._say(6, f"Reset to n={n:.2f} e={e:.2f} d={d:.2f}")
        return ""

    def set_interval(self, link: Link, message_id: float, interval_us: float) -> str:
        """MAV_CMD_SET_MESSAGE_INTERVAL: -1 disables, 0 restores the default."""
        name = MESSAGE_NAMES.get(int(message_id)) if math.isfinite(message_id) else None
        if name is None or (link.allowed is not None and name not in link.allowed):
            return f"Message {message_id:g} cannot be streamed on the {link.name} link"
        if link is self.api and name in self._frame_names():
            return ""  # already in every step's frame: at the highest rate there is
        if not math.isfinite(interval_us) or interval_us < -1:
            return "Interval must be -1, 0 or a positive number of µs"
        if name == "HEARTBEAT" and (interval_us == -1 or codec.seconds_from_usec(interval_us) > 1):
            return "HEARTBEAT stays at 1 Hz or faster (peers judge the link by it)"
        if interval_us == -1:
            interval = math.inf
        elif interval_us == 0:
            interval = None
        else:
            interval = max(codec.seconds_from_usec(interval_us), CONTROL_PERIOD_S)
        self.schedules[link.name].set_interval(name, interval)
        return ""

    def request_message(self, link: Link, message_id: float) -> str:
        """MAV_CMD_REQUEST_MESSAGE: send one message now."""
        name = MESSAGE_NAMES.get(int(message_id)) if math.isfinite(message_id) else None
        if name is None or (link.allowed is not None and name not in link.allowed):
            return f"Message {message_id:g} not available on the {link.name} link"
        self.send_now(link, name)
        return ""

    def _on_set_mode(self, link: Link, msg) -> None:
        """The legacy SET_MODE message (answered through COMMAND_ACK of DO_SET_MODE)."""
        main, sub = modes.mode_from_custom(msg.custom_mode)
        self._command(link, msg, mavlink.MAV_CMD_DO_SET_MODE,
                      [float(msg.base_mode), float(main), float(sub), 0.0, 0.0, 0.0, 0.0],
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
            self._say(4, f"Parameter refused: {reason}")
        elif name.startswith("SIM_"):
            self._apply_sim_params(name)
        self._send_param(link, self.params.index(name))

    def _unknown_param(self, link: Link, what: str) -> None:
        """PX4's answer to a parameter it does not have: a STATUSTEXT to the asker, no
        PARAM_VALUE (the client's own retries then time out, as against PX4)."""
        link.send_text(6, f"[pm] unknown param: {what}")

    def _send_param(self, link: Link, index: int) -> None:
        """PARAM_VALUE for one index."""
        spec = self.params.spec(index)
        value, kind = self.params.wire_value(spec.name)
        link.send(mavlink.MAVLink_param_value_message(
            spec.name.encode(), value, kind, len(self.params), index))

    def _apply_sim_params(self, name: str) -> None:
        """SIM_* changes take effect at once."""
        self.sensors.noise = self._noise()
        if name == "SIM_SEED":
            self.sensors.rng = np.random.default_rng(int(self.params["SIM_SEED"]))

    def _noise(self) -> NoiseStd:
        """Sensor noise from the SIM_* parameters."""
        p = self.params
        return NoiseStd(p["SIM_LASER_STD"], p["SIM_ACC_STD"], p["SIM_GYRO_STD"],
                        p["SIM_ATT_STD"], p["SIM_VEL_STD"], p["SIM_RNG_STD"],
                        p["SIM_MOCAP_STD"]).scaled(p["SIM_NOISE_SCALE"])

    def _on_setup_signing(self, link: Link, msg) -> None:
        """SETUP_SIGNING: a new key, taken only on a link that is signed already (the message
        passed the present key's check); without signing it is refused, as PX4 refuses it on
        an insecure link."""
        if link.verifier is None:
            if self.rejects.add("setup_signing"):
                self._say(4, "SETUP_SIGNING refused: signing is off on this link (start "
                             "the vehicle with --signing-key)")
            return
        self._say(6, "Signing: new key set")  # signed with the old key: the sender reads it
        self._sign_links(bytes(msg.secret_key))

    def _sign_links(self, key: bytes) -> None:
        """Both links sign with key (link ids 0 and 1) and share one verifier of it."""
        verifier = signing.Verifier(key)
        for link_id, link in enumerate(self.links):
            link.sign_with(signing.Signer(key, link_id), verifier)

    def _on_timesync(self, link: Link, msg) -> None:
        """Answer TIMESYNC requests (tc1 == 0) with the simulated clock in ns."""
        if msg.tc1 == 0 and link.allowed is None:
            link.send(codec.timesync_reply(self.t_s, msg.ts1))

    def _on_ping(self, link: Link, msg) -> None:
        """Answer a PING request (target 0/0) to its sender."""
        if msg.target_system == 0 and link.allowed is None:
            link.send(mavlink.MAVLink_ping_message(msg.time_usec, msg.seq, msg.get_srcSystem(),
                                                   msg.get_srcComponent()))

    def _on_file_transfer_protocol(self, link: Link, msg) -> None:
        """MAVLink FTP is not offered: NAK (FileNotFound) so clients fall back at once."""
        if link.allowed is not None:
            return
        payload = bytes(msg.payload)
        seq, session, opcode = struct.unpack_from("<HBB", payload)
        if opcode in (1, 2):  # TerminateSession, ResetSessions
            reply_opcode, size, data = FTP_ACK, 0, b""
        else:
            error = FTP_ERR_FILE_NOT_FOUND if opcode in (3, 4, 6, 7, 8, 10, 11, 12, 13, 14, 15) \
                else FTP_ERR_UNKNOWN_COMMAND
            reply_opcode, size, data = FTP_NAK, 1, bytes([error])
        reply = struct.pack("<HBBBBBBI", (seq + 1) & 0xFFFF, session, reply_opcode, size, opcode,
                            0, 0, 0) + data
        reply += bytes(251 - len(reply))
        link.send(mavlink.MAVLink_file_transfer_protocol_message(
            0, msg.get_srcSystem(), msg.get_srcComponent(), list(reply)))


def _param_name(raw) -> str:
    """PARAM ids arrive as str or bytes, NUL-padded to 16."""
    if isinstance(raw, bytes):
        raw = raw.decode(errors="replace")
    return raw.split("\x00", 1)[0]
