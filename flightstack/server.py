"""The SITL vehicle process: physics, sensors and autopilot behind a GCS and an API link.

Ports follow PX4 SITL (docs/design.md §1): instance i binds GCS 18570+i (sending to 14550) and API
14580+i (sending to 14540+i), system id 1+i, component 1. Time advances one 0.05 s control
step at a time, either against the wall clock (``speed`` x real time, zero-order hold of the
last motor command) or in lockstep with the API link's controller (docs/design.md §3): the vehicle
publishes the frame for step k and integrates only when SET_ACTUATOR_CONTROL_TARGET with that
frame's time_usec arrives.
"""

from __future__ import annotations

import gc
import logging
import math
import os
import select
import signal
import struct
import time
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from flightstack import commands, fence, offboard, telemetry
from flightstack.autopilot import CONTROL_SLICES, Autopilot
from flightstack.core import codec, modes, ports, signing, wire
from flightstack.core.codec import mavlink
from flightstack.core.errors import ConfigError
from flightstack.core.layout import CONTROL_PERIOD_S
from flightstack.core.params import model_error_pair
from flightstack.core.world import World
from flightstack.core.worlds import world_by_name_or_file
from flightstack.launch import write_ports_file
from flightstack.link import Link
from flightstack.manual import Sticks
from flightstack.mission import FENCE, MissionService
from flightstack.parameters import ParameterTable, param_specs
from flightstack.sensors import NoiseStd, Sensors
from flightstack.simulation import DEFAULT_HOME, Simulation

log = logging.getLogger(__name__)

LOCKSTEP_SILENCE_S = 5.0
"""Wall time without the controller's answer before lockstep is abandoned."""
FRAME_RESEND_S = 0.02
"""Lockstep: wall time without the controller's answer after which the frame goes out again
(same stamp), so a lost frame or command costs milliseconds, not a stall (docs/design.md §3)."""
WAIT_HEARTBEAT_S = 1.0
"""While waiting in lockstep, heartbeats still go out at 1 Hz of wall time."""
TEXT_MIN_INTERVAL_S = 1.0
"""Rate limit of repeated reject reports (wall time)."""
FTP_NAK = 129
FTP_ACK = 128
FTP_ERR_UNKNOWN_COMMAND = 7
FTP_ERR_FILE_NOT_FOUND = 10


@dataclass(frozen=True)
class SitlConfig:
    """Everything `mpcgps sitl` is started with."""

    instance: int = 0
    """Instance index: shifts every port by it; system id 1 + instance."""
    world: str = "cylinder"
    """World name (cylinder, hallway, forest, winding-hallway) or JSON file."""
    seed: int = 0
    """World generator seed and sensor noise seed."""
    api_link: str = "instrumented"
    """'instrumented' (motion capture on the API link) or 'onboard' (onboard sensors only)."""
    lockstep: bool = False
    """Step only when the API link's controller answers each frame."""
    speed: float = 1.0
    """Real-time factor when not in lockstep."""
    model_error: str = "none"
    """none, mass, rotor-bias or perturbed (paper §V-B)."""
    bind_host: str = "127.0.0.1"
    """Address the links bind."""
    remote_host: str = "127.0.0.1"
    """Address the links send to."""
    gcs_local_port: int | None = None
    """Override of 18570 + instance (0: the OS picks a free port)."""
    gcs_remote_port: int | None = None
    """Override of 14550 (0: no remote; the link answers whoever sends to it)."""
    api_local_port: int | None = None
    """Override of 14580 + instance (0: the OS picks a free port)."""
    api_remote_port: int | None = None
    """Override of 14540 + instance (0: no remote, as for the GCS link)."""
    log_dir: Path | None = Path("logs")
    """Where the .tlog of each link is written; None writes none."""
    noise_scale: float = 1.0
    """Initial SIM_NOISE_SCALE (0 = exact sensors)."""
    home: tuple[float, float, float] = DEFAULT_HOME
    """Geodetic home of the local NED origin."""
    max_steps: int | None = None
    """Stop after this many control steps (None: run until signalled)."""
    spin_s: float = 0.002
    """Lockstep only: poll this long without sleeping before blocking (0 always blocks)."""
    params: tuple[tuple[str, float], ...] = ()
    """Parameters set at boot (name, value), after the defaults."""
    signing_key: Path | None = None
    """MAVLink 2 signing key file: both links sign what they send and accept only frames
    signed with it (flightstack/core/signing.py); None: no signing."""
    ports_file: Path | None = None
    """Where to write the bound ports once both links are bound (``bound_ports``), so that a
    launcher that asked for port 0 learns them without a bind-close-reuse race."""

    def ports(self) -> dict[str, int]:
        """Local and remote ports of both links."""
        i = self.instance

        def pick(override, default):
            return default if override is None else override

        return {
            "gcs_local": pick(self.gcs_local_port, ports.gcs_port(i)),
            "gcs_remote": pick(self.gcs_remote_port, ports.GCS_PEER_PORT),
            "api_local": pick(self.api_local_port, ports.api_port(i)),
            "api_remote": pick(self.api_remote_port, ports.api_peer_port(i)),
        }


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


class SitlServer:
    """One simulated vehicle and its two MAVLink links."""

    def __init__(self, config: SitlConfig, world: World | None = None):
        self.config = config
        self.system_id = ports.system_id(config.instance)
        self.world = world or world_by_name_or_file(config.world, config.seed)
        true_params, nominal = model_error_pair(config.model_error)
        self.params = ParameterTable(param_specs(self.system_id, config.seed))
        refused = self.params.set("SIM_NOISE_SCALE", config.noise_scale)
        if refused:
            raise ConfigError(f"--sensor-noise: {refused}")
        for name, value in config.params:
            refused = self.params.set(name, value)
            if refused:
                raise ConfigError(f"--param {name}={value:g}: {refused}")
        self.autopilot = Autopilot(nominal, self.params, config.home)
        self.missions = MissionService(
            self.autopilot.plans, self._validate_plan,
            lambda kind: self.autopilot.plans_changed(kind, self.vehicle),
            self._set_current_item)
        self.sim = Simulation(true_params, self.world, Sensors(
            np.random.default_rng(int(self.params["SIM_SEED"])), self._noise(), config.home[2]))
        self.rejects = RejectLog()
        self.step_index = 0
        self.consumed_mah = 0.0
        self.running = False
        self.lockstep_active = config.lockstep
        self.controller_answered = False
        self.frames_resent = 0
        """Lockstep frames sent again because the controller's answer did not come."""
        self.stale_commands = 0
        """Lockstep motor commands for another step than the one waiting (late or repeated)."""
        self._frame_sent_s = 0.0
        self._released = False
        self.links: list[Link] = []
        self._sockets: list = []
        self._link_of: dict = {}
        self.gcs: Link | None = None
        self.api: Link | None = None
        self.schedules: dict[str, telemetry.StreamSchedule] = {}

    @property
    def vehicle(self):
        """The simulated airframe (``self.sim.vehicle``)."""
        return self.sim.vehicle

    @property
    def sensors(self) -> Sensors:
        """The sensors (``self.sim.sensors``)."""
        return self.sim.sensors

    @property
    def t_s(self) -> float:
        """Simulated time (``self.sim.t_s``)."""
        return self.sim.t_s

    @property
    def frame(self):
        """The present sensor frame (``self.sim.frame``)."""
        return self.sim.frame

    @property
    def targets(self) -> np.ndarray:
        """The rotor targets of the latest step (``self.sim.targets``)."""
        return self.sim.targets

    # ---- lifetime ----------------------------------------------------------------------------

    def open(self) -> SitlServer:
        """Bind both links and place the vehicle at the world's start."""
        cfg = self.config
        self.vehicle.warm_up()
        self.autopilot.controller.rotor_speeds(self.vehicle.x, self.autopilot.setpoint)
        ports = self.ports = cfg.ports()
        stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%S")
        tlog_dir = cfg.log_dir
        if tlog_dir is not None:
            tlog_dir.mkdir(parents=True, exist_ok=True)

        def tlog(name):
            if tlog_dir is None:
                return None
            return tlog_dir / f"sitl{cfg.instance}_{stamp}_{name}.tlog"

        key = None if cfg.signing_key is None else signing.load_key(cfg.signing_key)
        def remote(port):
            return (cfg.remote_host, port) if port else None

        self.gcs = Link("gcs", (cfg.bind_host, ports["gcs_local"]), remote(ports["gcs_remote"]),
                        self.system_id, tlog("gcs"))
        allowed = wire.ONBOARD_ALLOWED if cfg.api_link == "onboard" else None
        self.api = Link("api", (cfg.bind_host, ports["api_local"]), remote(ports["api_remote"]),
                        self.system_id, tlog("api"), allowed)
        ports["gcs_local"], ports["api_local"] = self.gcs.local_port, self.api.local_port
        self.links = [self.gcs, self.api]
        if key is not None:
            self._sign_links(key)
        self._sockets = [link.sock for link in self.links]
        self._link_of = {link.sock: link for link in self.links}
        api_rates = (telemetry.API_ONBOARD_STREAMS_HZ if cfg.api_link == "onboard"
                     else telemetry.API_INSTRUMENTED_STREAMS_HZ)
        self.schedules = {"gcs": telemetry.StreamSchedule(telemetry.GCS_STREAMS_HZ),
                          "api": telemetry.StreamSchedule(api_rates)}
        start = self.world.start
        self.vehicle.reset([start.north_m, start.east_m, 0.0], math.radians(start.yaw_deg))
        self.sim.sample()
        log.info("sitl %d: world %s, GCS udp %s:%d -> %d, API udp %s:%d -> %d (%s%s)",
                 cfg.instance, self.world.name, cfg.bind_host, ports["gcs_local"],
                 ports["gcs_remote"], cfg.bind_host, ports["api_local"], ports["api_remote"],
                 cfg.api_link, ", lockstep" if cfg.lockstep else f", {cfg.speed:g}x real time")
        if cfg.ports_file is not None:
            write_ports_file(cfg.ports_file, ports)
        return self

    def close(self) -> None:
        """Close links and tlogs."""
        for link in self.links:
            link.close()
        self.links = []

    def __enter__(self) -> SitlServer:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    def stop(self, *_args) -> None:
        """Signal handler: finish the current step and shut down cleanly."""
        self.running = False

    # ---- main loop ---------------------------------------------------------------------------

    def run(self) -> int:
        """Serve until stopped (SIGINT/SIGTERM) or max_steps; returns the exit code."""
        self.running = True
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self.stop)
        # Each step allocates a few hundred short-lived objects: keep the long-lived ones out of
        # the collector's way and collect the young generation less often (fewer step stalls).
        gc.freeze()
        gc.set_threshold(20_000, 20, 20)
        self._publish()
        next_tick = time.monotonic()
        last_flush = time.monotonic()
        while self.running:
            if self.lockstep_active:
                if not self._wait_for_controller():
                    continue
                next_tick = time.monotonic()
            else:
                next_tick += CONTROL_PERIOD_S / self.config.speed
                if not self._serve_until(next_tick):
                    continue
                if time.monotonic() - next_tick > 0.5:
                    next_tick = time.monotonic()
            self.tick()
            if self.config.max_steps is not None and self.step_index >= self.config.max_steps:
                break
            if time.monotonic() - last_flush > 1.0:
                for link in self.links:
                    link.flush()
                last_flush = time.monotonic()
        log.info("sitl %d: stopped at t=%.2f s after %d steps", self.config.instance,
                 self.t_s, self.step_index)
        return 0

    def _serve_until(self, deadline: float) -> bool:
        """Handle input until the wall-clock deadline; False if stopped meanwhile."""
        while self.running:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return True
            self._poll(min(remaining, 0.2))
            if self.lockstep_active:
                return False
        return False

    def _wait_for_controller(self) -> bool:
        """Lockstep: serve input until the command for the current frame arrives."""
        waited_since = time.monotonic()
        last_beat = waited_since
        self._released = False
        while self.running and not self._released:
            self._poll(FRAME_RESEND_S if self.controller_answered else 0.2)
            now = time.monotonic()
            if self._released:
                break
            if self.controller_answered and now - self._frame_sent_s >= FRAME_RESEND_S:
                self.frames_resent += 1
                self._send_frame(self.snapshot())
                self.api.transmit()
            if now - last_beat >= WAIT_HEARTBEAT_S:
                last_beat = now
                snap = self.snapshot()
                for link in self.links:
                    link.send(telemetry.heartbeat(snap))
                if not self.controller_answered:
                    self._send_frame(snap)
                for link in self.links:
                    link.transmit()
            if self.controller_answered and now - waited_since > LOCKSTEP_SILENCE_S:
                self.lockstep_active = False
                self._say(4, "Lockstep: controller silent for 5 s, running in real time")
                return False
        return self._released

    def _poll(self, timeout: float) -> None:
        """Wait up to timeout for datagrams and handle every message received.

        In lockstep the vehicle first polls without sleeping for up to ``spin_s`` (yielding the
        core between polls): a controller that answers within that window finds the vehicle
        awake, which halves the step's wall time against sleeping in select().
        """
        ready: list = []
        if self.lockstep_active and self.config.spin_s > 0:
            deadline = time.perf_counter() + min(self.config.spin_s, timeout)
            while not ready and time.perf_counter() < deadline:
                ready = select.select(self._sockets, [], [], 0)[0]
                if not ready:
                    os.sched_yield()
        if not ready:
            try:
                ready = select.select(self._sockets, [], [], max(timeout, 0.0))[0]
            except InterruptedError:
                return
        for sock in ready:
            link = self._link_of[sock]
            refused = _signing_refusals(link)
            for msg in link.receive():
                self._handle(link, msg)
            if _signing_refusals(link) > refused and self.rejects.add("signing"):
                counts = ", ".join(f"{link.rejects[k]} {k.replace('_', ' ')}" for k in
                                   SIGNING_REFUSALS if link.rejects[k])
                self._say(4, f"Signing: refused frames on the {link.name} link ({counts})")
        self.missions.poll()
        for link in self.links:
            link.transmit()

    def tick(self) -> None:
        """One control period: autopilot, physics, sensors, then publish the new frame."""
        ap, sim = self.autopilot, self.sim
        vehicle = sim.vehicle
        ap.check_failsafe(sim.t_s, vehicle)
        was_crashed = vehicle.crashed
        failed = ap.rotor_failures()
        if ap.uses_builtin_controller():
            slice_dt = CONTROL_PERIOD_S / CONTROL_SLICES
            for _ in range(CONTROL_SLICES):
                speeds, low = ap.slice_targets(vehicle.x)
                result = sim.step(sim.rotor_targets(speeds, low, failed), ap.landing_allowed(),
                                  slice_dt, checks=1)
                if result.crashed:
                    break
            sim.advance_clock()
        else:
            speeds, low = ap.slice_targets(vehicle.x)
            result = sim.motor_step(speeds, low, ap.landing_allowed(), failed)
        self.step_index += 1
        if result.crashed and not was_crashed:
            ap.on_crash(f"{result.reason} t={sim.t_s:.2f} s")
        ap.after_step(sim.t_s, vehicle, result.landed)
        current = 12.0 * sum(sim.targets.tolist()) / 4 / 800.0 if ap.armed else 0.4
        self.consumed_mah += current * CONTROL_PERIOD_S / 3.6
        sim.sample()
        self._publish()

    # ---- output ------------------------------------------------------------------------------

    def snapshot(self) -> telemetry.Snapshot:
        """The vehicle's status for the message builders."""
        ap = self.autopilot
        vehicle = self.vehicle
        if vehicle.crashed:
            status = mavlink.MAV_STATE_EMERGENCY
        elif ap.armed:
            status = mavlink.MAV_STATE_ACTIVE
        else:
            status = mavlink.MAV_STATE_STANDBY
        if not vehicle.airborne:
            landed = mavlink.MAV_LANDED_STATE_ON_GROUND
        elif ap.mode == modes.TAKEOFF:
            landed = mavlink.MAV_LANDED_STATE_TAKEOFF
        elif ap.landing():
            landed = mavlink.MAV_LANDED_STATE_LANDING
        else:
            landed = mavlink.MAV_LANDED_STATE_IN_AIR
        health = telemetry.SENSOR_BITS
        if vehicle.crashed:
            health &= ~mavlink.MAV_SYS_STATUS_PREARM_CHECK
        if ap.failures.gps_off:
            health &= ~mavlink.MAV_SYS_STATUS_SENSOR_GPS
        if ap.fence_breach:
            health &= ~mavlink.MAV_SYS_STATUS_GEOFENCE
        spinning = ap.armed or ap.motor_test is not None
        command = [min(max(c, 0.0), 1.0) for c in
                   codec.command_from_rotor_speed(self.targets).tolist()] if spinning else [0.0] * 4
        return telemetry.Snapshot(
            t_s=self.t_s, x=vehicle.x, frame=self.frame, command=command,
            armed=ap.armed, custom_mode=modes.custom_mode(ap.mode),
            base_mode_extra=_base_mode_flags(ap.mode), system_status=status,
            landed_state=landed, health=health, errors_comm=self.reject_total(),
            consumed_mah=self.consumed_mah, origin=self.config.home,
            home_ned_m=ap.home_ned_m, gps_fix=not ap.failures.gps_off,
            mission_current=ap.mission_current(),
        )

    def reject_total(self) -> int:
        """Every rejected input so far: parse failures on both links and refused content."""
        return sum(sum(link.rejects.values()) for link in self.links) + sum(
            self.rejects.counts.values())

    def _publish(self) -> None:
        """Queued texts, then the API link's due streams and frame, then the GCS link.

        The API link goes out first: its frame closes the step (docs/design.md §3) and releases the
        lockstep controller, whose work then overlaps the GCS link's telemetry.
        """
        snap = self.snapshot()
        for severity, text in self.autopilot.events.texts:
            for link in self.links:
                link.send_text(severity, text)
        self.autopilot.events.texts.clear()
        for msg in self.autopilot.events.messages:
            for link in self.links:
                link.send(msg)
        self.autopilot.events.messages.clear()
        for link in (self.api, self.gcs):
            for name in self.schedules[link.name].due(self.t_s):
                self._send_built(link, name, snap)
            if link is self.api:
                self._send_frame(snap)
            link.transmit()

    def _send_built(self, link: Link, name: str, snap: telemetry.Snapshot) -> None:
        """A streamed message; one whose values do not fit its fields (a state driven out of
        range) is skipped and reported, never the end of the process."""
        try:
            link.send(telemetry.build(name, snap))
        except (struct.error, OverflowError, ValueError) as exc:
            if self.rejects.add(f"unencodable_{name}"):
                self._say(3, f"{name} not sent: {exc}")

    def _frame_names(self) -> tuple[str, ...]:
        """The messages of the API link's per-step frame."""
        return (wire.INSTRUMENTED_FRAME if self.config.api_link == "instrumented"
                else wire.ONBOARD_FRAME)

    def _send_frame(self, snap: telemetry.Snapshot) -> None:
        """The per-step sensor frame on the API link, all stamped with the step's time."""
        for name in self._frame_names():
            self.api.send(telemetry.build(name, snap))
        self._frame_sent_s = time.monotonic()

    def _say(self, severity: int, text: str) -> None:
        """STATUSTEXT on both links now."""
        log.info("%s", text)
        for link in self.links:
            link.send_text(severity, text)

    def _ack(self, link: Link, msg, command: int, result: int, reason: str = "") -> None:
        """COMMAND_ACK from 1/1 to the sender (MAVSDK requires the source to match)."""
        if reason:
            self._say(4 if result != mavlink.MAV_RESULT_ACCEPTED else 6, reason)
        link.send(mavlink.MAVLink_command_ack_message(
            command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))

    # ---- input -------------------------------------------------------------------------------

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
        self.autopilot.manual_control(self.t_s, Sticks.from_wire(msg.x, msg.y, msg.z, msg.r))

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
        altitude in the message's frame."""
        def degrees(value: int) -> float:
            return math.nan if value == codec.PARAM_INT32_MAX else value * 1e-7

        params = [msg.param1, msg.param2, msg.param3, msg.param4, degrees(msg.x),
                  degrees(msg.y), msg.z]
        self._command(link, msg, msg.command, params, msg.frame)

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
        name = telemetry.MESSAGE_NAMES.get(int(message_id)) if math.isfinite(message_id) else None
        if name is None or (link.allowed is not None and name not in link.allowed):
            return f"Message {message_id:g} cannot be streamed on the {link.name} link"
        if link is self.api and name in self._frame_names():
            return ""  # already in every step's frame: at the highest rate there is
        if not math.isfinite(interval_us) or interval_us < -1:
            return "Interval must be -1, 0 or a positive number of µs"
        if name == "HEARTBEAT" and (interval_us == -1 or interval_us > 1e6):
            return "HEARTBEAT stays at 1 Hz or faster (peers judge the link by it)"
        if interval_us == -1:
            interval = math.inf
        elif interval_us == 0:
            interval = None
        else:
            interval = max(interval_us * 1e-6, CONTROL_PERIOD_S)
        self.schedules[link.name].set_interval(name, interval)
        return ""

    def request_message(self, link: Link, message_id: float) -> str:
        """MAV_CMD_REQUEST_MESSAGE: send one message now."""
        name = telemetry.MESSAGE_NAMES.get(int(message_id)) if math.isfinite(message_id) else None
        if name is None or (link.allowed is not None and name not in link.allowed):
            return f"Message {message_id:g} not available on the {link.name} link"
        self._send_built(link, name, self.snapshot())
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
            link.send(mavlink.MAVLink_timesync_message(int(self.t_s * 1e9), msg.ts1))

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


SIGNING_REFUSALS = ("unsigned", "bad_signature", "replayed")
"""The link's reject counters of MAVLink 2 signing."""


def _signing_refusals(link: Link) -> int:
    """Frames a link has refused for their signature so far."""
    return sum(link.rejects[k] for k in SIGNING_REFUSALS)


def _base_mode_flags(mode: tuple[int, int]) -> int:
    """HEARTBEAT base_mode bits of a mode, besides CUSTOM_MODE_ENABLED and SAFETY_ARMED."""
    stabilize = mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
    if mode == modes.OFFBOARD:
        return mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | stabilize
    if mode[0] == modes.MAIN_AUTO:
        return mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | stabilize
    if mode == modes.ACRO:
        return mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    if mode == modes.ORBIT:
        return mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | stabilize
    return mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | stabilize


def _param_name(raw) -> str:
    """PARAM ids arrive as str or bytes, NUL-padded to 16."""
    if isinstance(raw, bytes):
        raw = raw.decode(errors="replace")
    return raw.split("\x00", 1)[0]
