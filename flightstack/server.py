"""The SITL vehicle process: physics, sensors, commander, navigator and flight control behind a
GCS, an API and an onboard payload link.

Ports follow PX4 SITL (docs/design.md §1): instance i binds GCS 18570+i (sending to 14550), API
14580+i (sending to 14540+i) and, when asked (``mpcgps sitl`` asks), payload 14280+i (sending to
14030+i), system id 1+i, component 1. What one link receives is forwarded to the others, as
PX4's links started with ``-f`` do (flightstack/mavlink/handlers.py). Time advances one 0.05 s
control step at a time, either against the wall clock (``speed`` x real time, zero-order hold of
the last motor command) or in lockstep with the API link's controller (docs/design.md §3): the
vehicle publishes the frame for step k and integrates only when SET_ACTUATOR_CONTROL_TARGET with
that frame's time_usec arrives.

The server wires the vehicle's modules, which meet only through small records: the handlers
(flightstack/mavlink/handlers.py) decode what the links receive into the inbox
(flightstack/mavlink/inbox.py); ``drain`` applies its records in order to the commander
(flightstack/autopilot/commander.py), the navigator (flightstack/autopilot/navigator.py) and the
flight control (flightstack/autopilot/flightcontrol.py), as each message is decoded and at the start
of every step; a MAV_CMD runs on a ``CommandContext`` (flightstack/mavlink/commands.py) and is
acknowledged at once. The commander publishes the ``VehicleStatus`` that the step's crash check
reads and that becomes the status record's vehicle part (``flightstack.core.layout.STATUS``), of
which telemetry is made.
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
from functools import partial
from pathlib import Path

import numpy as np

from flightstack.autopilot import offboard
from flightstack.autopilot.actuators import output_widths_s
from flightstack.autopilot.batteries import ReportedBatteries
from flightstack.autopilot.cascade import AttitudeSetpoint
from flightstack.autopilot.commander import (
    ATTITUDE,
    FAILURE_TYPE_OFF,
    FAILURE_TYPE_OK,
    FAILURE_TYPE_STUCK,
    FAILURE_TYPE_WRONG,
    FAILURE_UNIT_ACCEL,
    FAILURE_UNIT_BARO,
    FAILURE_UNIT_GYRO,
    FAILURE_UNIT_MAG,
    MOTORS,
    TRAJECTORY,
    Commander,
    VehicleState,
    VehicleStatus,
)
from flightstack.autopilot.events import Events
from flightstack.autopilot.eventtable import said
from flightstack.autopilot.failuredetector import EscStatus
from flightstack.autopilot.flightcontrol import CONTROL_SLICES, SLICE_S, FlightControl
from flightstack.autopilot.followtarget import TargetFix
from flightstack.autopilot.manual import Sticks
from flightstack.autopilot.mission import CurrentItem, MissionService, PlanChange
from flightstack.autopilot.navigator import Navigator, Orbit, limits
from flightstack.autopilot.paramtable import (
    ParameterTable,
    airframe_defaults,
    param_specs,
    speed_scaled_timeouts,
)
from flightstack.core import codec, modes, ports, signing, wire
from flightstack.core.choices import LOCKSTEP_SILENCE_S
from flightstack.core.codec import BatteryReport, PositionTarget, mavlink
from flightstack.core.errors import ConfigError
from flightstack.core.layout import CONTROL_PERIOD_S, MOTORS_MAX, STATUS
from flightstack.core.messages import MESSAGE_NAMES, SENSOR_BITS, sendable, unavailable
from flightstack.core.quaternion import quat_from_euler
from flightstack.core.scenario import Scenario, resolve_scenario
from flightstack.core.world import World
from flightstack.launch import write_ports_file
from flightstack.log.flightlog import FlightLog
from flightstack.mavlink import commands, metadata, streams
from flightstack.mavlink.eventsender import EventSender
from flightstack.mavlink.handlers import MessageHandlers, RejectLog
from flightstack.mavlink.inbox import CommandRequest, Inbox, MotorCommand, ParameterUpdate
from flightstack.mavlink.link import Link, sign_links
from flightstack.mavlink.telemetrykernel import TelemetryKernel
from flightstack.sim.airframe import StepResult
from flightstack.sim.battery import Battery, esc_currents_a
from flightstack.sim.sensors import NoiseStd, Sensors
from flightstack.sim.simulation import CONTROL_PERIOD_NS, DEFAULT_HOME, Simulation

log = logging.getLogger(__name__)

FRAME_RESEND_S = 0.02
"""Lockstep: wall time without the controller's answer after which the frame goes out again
(same stamp), so a lost frame or command costs milliseconds, not a stall (docs/design.md §3)."""
WAIT_HEARTBEAT_S = 1.0
"""While waiting in lockstep, heartbeats still go out at 1 Hz of wall time."""
SLICE_NS = CONTROL_PERIOD_NS // CONTROL_SLICES
"""One built-in controller slice in nanoseconds of the simulated clock."""
SLICE_MESSAGE = "ATTITUDE_QUATERNION"
"""What the API link sends between the frames while the built-in controller flies."""
ATTITUDE_SLICES = 2
"""Slices per SLICE_MESSAGE between the frames: 50 Hz, PX4's ATTITUDE_QUATERNION rate on its
onboard link (mavlink_main.cpp, ONBOARD mode)."""
SIGNING_REFUSALS = ("unsigned", "bad_signature", "replayed")
"""The link's reject counters of MAVLink 2 signing."""
GPS_SATELLITES = 10
"""Satellites the simulated GPS sees while it has its fix."""
OUTPUTS_MESSAGE = "ACTUATOR_OUTPUT_STATUS"
"""The one message that reads the PWM outputs (their widths cost a parameter read each)."""
TARGET_MESSAGES = frozenset(("POSITION_TARGET_LOCAL_NED", "POSITION_TARGET_GLOBAL_INT",
                             "ATTITUDE_TARGET"))
"""The messages that read the setpoints the built-in controller flew."""
_TARGET_VALID = STATUS.position_target_valid
"""The record's element that says its position setpoints are the latest slice's."""
ORBIT_MESSAGE = "ORBIT_EXECUTION_STATUS"
"""The message that reads the orbit flown."""
BATTERY_MESSAGE = "BATTERY_STATUS"
"""The message the reported batteries go out in, beside the vehicle's own pack."""
SENSOR_FIELDS = {
    FAILURE_UNIT_GYRO: (STATUS.gyro_frd_rad_s,),
    FAILURE_UNIT_ACCEL: (STATUS.specific_force_frd_m_s2,),
    FAILURE_UNIT_MAG: (STATUS.mag_frd_gauss,),
    FAILURE_UNIT_BARO: (STATUS.pressure_hpa, STATUS.pressure_alt_m),
}
"""The status record's readings of each sensor an injected failure can stop or hold."""
SENSOR_HEALTH_BITS = {
    FAILURE_UNIT_GYRO: mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO,
    FAILURE_UNIT_ACCEL: mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL,
    FAILURE_UNIT_MAG: mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG,
    FAILURE_UNIT_BARO: mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE,
}
"""SYS_STATUS's health bit of each of them."""


@dataclass(frozen=True)
class SitlConfig:
    """Everything `mpcgps sitl` is started with."""

    instance: int = 0
    """Instance index: shifts every port by it; system id 1 + instance."""
    scenario: Scenario = field(default_factory=resolve_scenario)
    """The world (built with ``seed``) and the model error (the true parameters the vehicle
    flies, the nominal ones its autopilot models), resolved from the command line
    (flightstack/core/scenario.py); default: the cylinder world without model error."""
    seed: int = 0
    """World generator seed and sensor noise seed."""
    api_link: str = "instrumented"
    """'instrumented' (motion capture on the API link) or 'onboard' (onboard sensors only)."""
    lockstep: bool = False
    """Step only when the API link's controller answers each frame."""
    speed: float = 1.0
    """Real-time factor when not in lockstep."""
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
    payload_link: bool = False
    """Open the onboard payload link, PX4's third SITL link (docs/design.md §1): ``mpcgps
    sitl`` opens it unless told not to; a vehicle made in process only when asked."""
    payload_local_port: int | None = None
    """Override of 14280 + instance (0: the OS picks a free port)."""
    payload_remote_port: int | None = None
    """Override of 14030 + instance (0: no remote, as for the GCS link)."""
    log_dir: Path | None = Path("logs")
    """Where the .tlog of each link (and the .ulg) is written; None writes none."""
    ulog: bool = True
    """Write the flight's ULog (``sitl<i>_<stamp>.ulg``, flightstack/log/flightlog.py) beside
    the .tlogs, when there is a ``log_dir``."""
    noise_scale: float = 1.0
    """Initial SIM_NOISE_SCALE (0 = exact sensors)."""
    home: tuple[float, float, float] = DEFAULT_HOME
    """Geodetic home of the local NED origin."""
    max_steps: int | None = None
    """Stop after this many control steps (None: run until signalled)."""
    spin_s: float = 0.002
    """Lockstep only: poll this long without sleeping before blocking (0 always blocks)."""
    lockstep_silence_s: float = LOCKSTEP_SILENCE_S
    """Lockstep only: the controller's silence (wall s) after which the vehicle runs in real
    time; 0 waits for it forever, as PX4's lockstep does (a trainer's vehicles: a worker idle
    between iterations must find its vehicle where it left it, docs/design.md §3)."""
    params: tuple[tuple[str, float], ...] = ()
    """Parameters set at boot (name, value), after the defaults."""
    signing_key: Path | None = None
    """MAVLink 2 signing key file: every link signs what it sends and accepts only frames
    signed with it (flightstack/core/signing.py); None: no signing."""
    ports_file: Path | None = None
    """Where to write the bound ports once every link is bound (``bound_ports``), so that a
    launcher that asked for port 0 learns them without a bind-close-reuse race."""

    def ports(self) -> dict[str, int]:
        """Local and remote ports of the links (the payload link's 0 when it is not opened)."""
        i = self.instance

        def pick(override, default):
            return default if override is None else override

        return {
            "gcs_local": pick(self.gcs_local_port, ports.gcs_port(i)),
            "gcs_remote": pick(self.gcs_remote_port, ports.GCS_PEER_PORT),
            "api_local": pick(self.api_local_port, ports.api_port(i)),
            "api_remote": pick(self.api_remote_port, ports.api_peer_port(i)),
            "payload_local": (pick(self.payload_local_port, ports.payload_port(i))
                              if self.payload_link else 0),
            "payload_remote": (pick(self.payload_remote_port, ports.payload_peer_port(i))
                               if self.payload_link else 0),
        }


class SitlServer:
    """One simulated vehicle and its MAVLink links."""

    def __init__(self, config: SitlConfig, world: World | None = None):
        self.config = config
        self.system_id = ports.system_id(config.instance)
        self.world = world or config.scenario.world.build(config.seed)
        true_params, nominal = config.scenario.true_params, config.scenario.nominal_params
        self.params = ParameterTable(param_specs(
            self.system_id, config.seed, airframe_defaults(config.scenario.airframe, nominal)))
        refused = self.params.set("SIM_NOISE_SCALE", config.noise_scale)
        if refused:
            raise ConfigError(f"--sensor-noise: {refused}")
        for name, value in speed_scaled_timeouts(config.speed).items():  # within range
            self.params.set(name, value)
            log.info("sitl %d: %s set to %g for --speed %g", config.instance, name, value,
                     config.speed)
        for name, value in config.params:
            refused = self.params.set(name, value)
            if refused:
                raise ConfigError(f"--param {name}={value:g}: {refused}")
        self.events = Events()
        """What the modules want announced on every link."""
        self.event_sender = EventSender()
        """The events said so far, numbered and buffered (flightstack/mavlink/eventsender.py)."""
        self.event_links: list[Link] = []
        """The links EVENT and CURRENT_EVENT_SEQUENCE go out on (``_carries_events``)."""
        self.navigator = Navigator(self.params, config.home, self.world.crash_altitude_m,
                                   self.events)
        self.commander = Commander(self.params, self.navigator, self.events,
                                   nominal.rotor_count)
        self.control = FlightControl(nominal, self.params, self.navigator)
        self.inbox = Inbox()
        """What was received and is not yet applied (``drain``)."""
        self.missions = MissionService(self.inbox.put, lambda: self.navigator.status.mission_seq)
        self.sim = Simulation(true_params, self.world, Sensors(
            np.random.default_rng(int(self.params["SIM_SEED"])), self._noise(), config.home[2]))
        self.rejects = RejectLog()
        self._apply = {MotorCommand: self._on_motor_command, PositionTarget: self._on_trajectory,
                       AttitudeSetpoint: self._on_attitude, Sticks: self._on_sticks,
                       CommandRequest: self._on_command, PlanChange: self._on_plan_change,
                       CurrentItem: self._on_current_item,
                       ParameterUpdate: self._on_parameter_update,
                       TargetFix: self._on_target_fix,
                       BatteryReport: self._on_battery_report}
        """Record type -> how ``drain`` applies it; True when the status may have changed."""
        self.step_index = 0
        self.battery = Battery()
        self.batteries = ReportedBatteries(self.system_id)
        """The batteries other components report, streamed beside ``battery``."""
        self.running = False
        self.lockstep_active = config.lockstep
        self.controller_answered = False
        self.frames_resent = 0
        """Lockstep frames sent again because the controller's answer did not come."""
        self.stale_commands = 0
        """Lockstep motor commands for another step than the one waiting (late or repeated)."""
        self._frame_sent_s = 0.0
        self._kernel = TelemetryKernel(
            wire.INSTRUMENTED_FRAME if config.api_link == "instrumented" else wire.ONBOARD_FRAME)
        self._record = np.zeros(STATUS.size)
        """The vehicle's status record (``status_record``), rewritten in place each step."""
        self._record_view = memoryview(self._record)
        """The record's elements as Python floats (a cheaper read than numpy's)."""
        self._stuck: dict[int, list[np.ndarray]] = {}
        """A STUCK sensor's readings (by failure unit) as they were when it stuck."""
        self._released = False
        self.links: list[Link] = []
        self._sockets: list = []
        self._link_of: dict = {}
        self._link_named: dict[str, Link] = {}
        self.gcs: Link | None = None
        self.api: Link | None = None
        self.payload: Link | None = None
        """The onboard payload link (None: not opened)."""
        self.handlers: MessageHandlers | None = None
        self.schedules: dict[str, streams.StreamSchedule] = {}
        self.metadata_schedules: dict[str, streams.StreamSchedule] = {}
        """COMPONENT_METADATA's stream of each link that SET_MESSAGE_INTERVAL asked it of (none
        else: the step checks only these)."""
        self.flight_log: FlightLog | None = None
        """The flight's ULog (None: none written)."""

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
        """Bind the links and place the vehicle at the world's start."""
        cfg = self.config
        self.vehicle.warm_up()
        self.control.controller.rotor_speeds(self.vehicle.x, self.navigator.setpoint)
        ports = self.ports = cfg.ports()
        stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%S")
        tlog_dir = cfg.log_dir
        if tlog_dir is not None:
            tlog_dir.mkdir(parents=True, exist_ok=True)

        def tlog(name):
            if tlog_dir is None:
                return None
            return tlog_dir / f"sitl{cfg.instance}_{stamp}_{name}.tlog"

        if tlog_dir is not None and cfg.ulog:
            self.flight_log = FlightLog(tlog_dir / f"sitl{cfg.instance}_{stamp}.ulg",
                                        self.params, self.system_id, self.control.motors,
                                        codec.time_usec(self.t_s), self._record)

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
        if cfg.payload_link:
            self.payload = Link("payload", (cfg.bind_host, ports["payload_local"]),
                                remote(ports["payload_remote"]), self.system_id,
                                tlog("payload"))
            ports["payload_local"] = self.payload.local_port
            self.links.append(self.payload)
        if key is not None:
            sign_links(self.links, key)
        self._sockets = [link.sock for link in self.links]
        self._link_of = {link.sock: link for link in self.links}
        self._link_named = {link.name: link for link in self.links}
        self.event_links = [link for link in self.links if self._carries_events(link)]
        self.handlers = MessageHandlers(self.system_id, self.links, self.inbox, self.params,
                                        self.missions, self.rejects, self._say,
                                        lambda: self.sim.t_s, self.control.motors,
                                        self.event_sender,
                                        frozenset(link.name for link in self.event_links))
        api_rates = (streams.API_ONBOARD_STREAMS_HZ if cfg.api_link == "onboard"
                     else streams.API_INSTRUMENTED_STREAMS_HZ)
        self.schedules = {"gcs": streams.StreamSchedule(streams.GCS_STREAMS_HZ),
                          "api": streams.StreamSchedule(api_rates),
                          "payload": streams.StreamSchedule(streams.PAYLOAD_STREAMS_HZ)}
        start = self.world.start
        self.vehicle.reset([start.north_m, start.east_m, 0.0], math.radians(start.yaw_deg))
        self.navigator.boot_home(math.radians(start.yaw_deg))
        self.sim.sample()
        log.info("sitl %d: world %s, GCS udp %s:%d -> %d, API udp %s:%d -> %d (%s%s)",
                 cfg.instance, self.world.name, cfg.bind_host, ports["gcs_local"],
                 ports["gcs_remote"], cfg.bind_host, ports["api_local"], ports["api_remote"],
                 cfg.api_link, ", lockstep" if cfg.lockstep else f", {cfg.speed:g}x real time")
        if self.payload is not None:
            log.info("sitl %d: payload udp %s:%d -> %d", cfg.instance, cfg.bind_host,
                     ports["payload_local"], ports["payload_remote"])
        if cfg.ports_file is not None:
            write_ports_file(cfg.ports_file, ports)
        return self

    def _carries_events(self, link: Link) -> bool:
        """Whether EVENT and CURRENT_EVENT_SEQUENCE go out on a link: on each where a ground
        station or MAVSDK connects, as PX4 sends them on every link; not on the API link of a
        lockstep vehicle (the trainer's: its per-step datagrams stay as they were, docs/design.md
        §3) nor on one with an allow-list (``onboard`` mode's, which lets neither through)."""
        return link.allowed is None and not (link is self.api and self.config.lockstep)

    def close(self) -> None:
        """Close links, tlogs and the ULog."""
        for link in self.links:
            link.close()
        self.links = []
        if self.flight_log is not None:
            self.flight_log.close()
            self.flight_log = None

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
                deadline = None
            else:
                period = CONTROL_PERIOD_S / self.config.speed
                next_tick += period
                first = next_tick - period * (CONTROL_SLICES - 1) / CONTROL_SLICES
                if not self._serve_until(first if self._flies_slices() else next_tick):
                    continue
                if time.monotonic() - next_tick > 0.5:
                    next_tick = time.monotonic()
                deadline = next_tick
            self.tick(deadline)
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
                self._send_frame()
                self.api.transmit()
            if now - last_beat >= WAIT_HEARTBEAT_S:
                last_beat = now
                for link in self.links:
                    self.send_now(link, "HEARTBEAT")
                if not self.controller_answered:
                    self._send_frame()
                for link in self.links:
                    link.transmit()
            silence = self.config.lockstep_silence_s
            if self.controller_answered and 0 < silence < now - waited_since:
                self.lockstep_active = False
                self._say(mavlink.MAV_SEVERITY_WARNING,
                          "Lockstep: controller silent for 5 s, running in real time")
                return False
        return self._released

    def _poll(self, timeout: float) -> None:
        """Wait up to timeout for datagrams; decode every message received into the inbox and
        drain it.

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
                self.handlers.handle(link, msg)
                if self.inbox.records:
                    self.drain()
            if _signing_refusals(link) > refused and self.rejects.add("signing"):
                counts = ", ".join(f"{link.rejects[k]} {k.replace('_', ' ')}" for k in
                                   SIGNING_REFUSALS if link.rejects[k])
                self._say(mavlink.MAV_SEVERITY_WARNING,
                          f"Signing: refused frames on the {link.name} link ({counts})")
        self.missions.poll()
        for link in self.links:
            link.transmit()

    def tick(self, deadline: float | None = None) -> None:
        """One control period: what waits in the inbox, the commander's failsafes, the flight
        control's rotor targets through the physics, the commander's transitions, the
        battery, the sensors, then the new frame out. While the built-in controller flies,
        the period is its CONTROL_SLICES slices (``_fly_slices``), paced to end at the
        wall-clock ``deadline`` when one is given (running free, not in lockstep)."""
        if self.inbox.records:
            self.drain()
        commander, control, sim = self.commander, self.control, self.sim
        vehicle = sim.vehicle
        if commander.check_failsafe(sim.t_s, self._state):
            commander.publish()
        status = commander.status
        was_crashed = vehicle.crashed
        failed = self._stopped_motors(status)
        landing_allowed = not (status.armed and status.flies_motors)
        if self._flies_slices():
            result = self._fly_slices(failed, landing_allowed, deadline)
        else:
            speeds, low = control.direct_targets(status)
            result = sim.motor_step(speeds, low, landing_allowed, failed)
        self.step_index += 1
        if result.crashed and not was_crashed:
            commander.on_crash(f"{result.reason} t={sim.t_s:.2f} s")
        commander.after_step(sim.t_s, result.landed, self._state)
        commander.check_motors(sim.t_s, self._esc_status, self._state)
        status = commander.publish()
        self.battery.draw(self._motor_outputs(status), status.armed, CONTROL_PERIOD_S)
        sim.sample()
        self._publish()

    def _flies_slices(self) -> bool:
        """Whether the built-in controller flies the next step (armed, not at motor level)."""
        status = self.commander.status
        return status.armed and not status.flies_motors

    def _fly_slices(self, failed: tuple[bool, ...], landing_allowed: bool,
                    deadline: float | None) -> StepResult:
        """The built-in controller's CONTROL_SLICES slices of one period, the clock advancing
        with each. Between slices the API link sends the ATTITUDE_QUATERNION of every
        ATTITUDE_SLICES-th slice (PX4's 50 Hz onboard stream, which clients time themselves
        by), and with a ``deadline`` each slice waits for its share of the period, serving
        input meanwhile: a command then takes effect at the next slice, as in PX4's 100 Hz
        loops. Paces no more once the vehicle stops or goes into lockstep meanwhile."""
        control, sim = self.control, self.sim
        share = CONTROL_PERIOD_S / CONTROL_SLICES / self.config.speed
        for k in range(CONTROL_SLICES):
            if k and k % ATTITUDE_SLICES == 0:
                sim.sample()
                self._write_step()
                self._send_compiled(self.api, (SLICE_MESSAGE,))
                self.api.transmit()
            if k and deadline is not None and not self._serve_until(
                    deadline - (CONTROL_SLICES - 1 - k) * share):
                deadline = None
            speeds, low = control.slice_targets(self.commander.status, sim.vehicle.x, sim.t_s)
            result = sim.step(sim.rotor_targets(speeds, low, failed), landing_allowed,
                              SLICE_S, checks=1)
            sim.advance_clock(SLICE_NS)
            if result.crashed:
                sim.advance_clock((CONTROL_SLICES - 1 - k) * SLICE_NS)
                break
        return result

    def _stopped_motors(self, status: VehicleStatus) -> tuple[bool, ...]:
        """The motors the step stops, motor order: an injected failure's (OFF, WRONG) and
        those the control allocation has removed (CA_FAILURE_MODE)."""
        removed = self.control.allocate(status)
        if not (any(removed) or any(status.motor_faults)):
            return removed
        return tuple(fault != FAILURE_TYPE_OK or gone
                     for fault, gone in zip(status.motor_faults, removed, strict=True))

    def _esc_status(self) -> EscStatus:
        """The simulated ESCs' telemetry, as PX4's simulator publishes esc_status, with each
        motor's command (the output stage's, normalized): an injected OFF's ESC is dead
        (offline, no current); the others report the current of their motor's actual output
        (flightstack/sim/battery.py ``esc_currents_a``)."""
        vehicle = self.sim.vehicle
        faults = self.commander.status.motor_faults
        currents = esc_currents_a(codec.motor_outputs(vehicle.s[vehicle.rotors].tolist()))
        online = tuple(fault != FAILURE_TYPE_OFF for fault in faults)
        return EscStatus(online, tuple(current if up else 0.0
                                       for current, up in zip(currents, online, strict=True)),
                         tuple(codec.motor_outputs(self.sim.commanded.tolist())))

    def _state(self) -> VehicleState:
        """The airframe now, as the commander's requests read it."""
        vehicle = self.sim.vehicle
        return VehicleState(self.sim.t_s, vehicle.x, vehicle.airborne, vehicle.crashed)

    # ---- the inbox ---------------------------------------------------------------------------

    def drain(self) -> None:
        """Apply what waits in the inbox, oldest first (flightstack/mavlink/inbox.py): as each
        received message is decoded, so that what the messages do and their answers keep the
        order they came in (a COMMAND_ACK at once, as PX4's), and at the start of every step
        (what was put in the inbox in process). The commander publishes its status again
        after each record that may change it."""
        records = self.inbox.records
        while records:
            record = records.pop(0)
            try:
                changed = self._apply[type(record)](record)
            except (ValueError, OverflowError, TypeError, struct.error) as exc:
                if self.rejects.add("bad_content"):
                    self._say(mavlink.MAV_SEVERITY_WARNING,
                              f"Rejected {type(record).__name__}: {exc}")
                continue
            if changed:
                self._published()

    def _published(self) -> None:
        """The commander publishes its status; a vehicle armed after a reset in the air is
        let go by the rig."""
        if self.commander.publish().armed and self.vehicle.held:
            self.vehicle.release()

    def _on_motor_command(self, command: MotorCommand) -> bool:
        """A motor command; in lockstep, the API link's answer to the frame waiting releases
        the step, and one for another step is ignored (docs/design.md §3)."""
        t_s = self.sim.t_s
        current = command.time_usec == codec.time_usec(t_s)
        api = command.link == "api"
        if api and self.lockstep_active and self.controller_answered and not current:
            self.stale_commands += 1  # an answer to an earlier frame, late or repeated: not ours
            return False
        self.control.motor_command(command.controls)
        changed = self.commander.offboard_signal(t_s, MOTORS)
        if api and self.config.lockstep and current:
            self.controller_answered = True
            self._released = True
            if not self.lockstep_active:
                self.lockstep_active = True
                self._say(mavlink.MAV_SEVERITY_INFO,
                          "Lockstep: controller answered, back in lockstep")
        return changed

    def _on_trajectory(self, target: PositionTarget) -> bool:
        """A position target -> the offboard setpoint in local NED; unflyable ones are
        refused."""
        try:
            setpoint = offboard.trajectory_setpoint(target, self.vehicle.x, self.config.home,
                                                    self.navigator.home_amsl_m(),
                                                    limits(self.params))
        except offboard.SetpointError as exc:
            self.handlers.refuse_setpoint(exc)
            return False
        self.control.offboard_target(setpoint)
        return self.commander.offboard_signal(self.sim.t_s, TRAJECTORY,
                                              not np.all(np.isnan(setpoint.p_ned_m)))

    def _on_attitude(self, setpoint: AttitudeSetpoint) -> bool:
        """An attitude (or body-rate) setpoint for OFFBOARD."""
        self.control.offboard_target(setpoint)
        return self.commander.offboard_signal(self.sim.t_s, ATTITUDE)

    def _on_sticks(self, sticks: Sticks) -> bool:
        """A MANUAL_CONTROL sample (logged as the ULog's input_rc)."""
        if self.flight_log is not None:
            self.flight_log.sticks(sticks, codec.time_usec(self.sim.t_s))
        self.control.manual_control(sticks, self.sim.t_s)
        self.commander.sticks_seen(self.sim.t_s)
        return False

    def _on_target_fix(self, fix: TargetFix) -> bool:
        """A FOLLOW_TARGET report: the navigator's estimate of the target."""
        self.navigator.fuse_target(fix)
        return False

    def _on_command(self, request: CommandRequest) -> bool:
        """Log a MAV_CMD received (the ULog's vehicle_command), run it and acknowledge it."""
        if self.flight_log is not None:
            self.flight_log.command(request, codec.time_usec(self.sim.t_s))
        result = self._execute(request)
        self._ack(self._link_named[request.link], request, result.result, result.reason)
        return False

    def command(self, command: int, *params: float, link: str = "api",
                frame: int = mavlink.MAV_FRAME_GLOBAL) -> commands.CommandResult:
        """Run a MAV_CMD in process as if it had come on ``link`` (its params as COMMAND_LONG
        carries them, missing ones 0), without a COMMAND_ACK: what the tests and the
        benchmarks command a vehicle with."""
        params = tuple(float(v) for v in params) + (0.0,) * (7 - len(params))
        return self._execute(CommandRequest(command, params, frame, link, (0, 0),
                                            (self.system_id, mavlink.MAV_COMP_ID_AUTOPILOT1)))

    def _execute(self, request: CommandRequest) -> commands.CommandResult:
        """A MAV_CMD on its context (flightstack/mavlink/commands.py); the status published
        after."""
        link = self._link_named[request.link]
        ctx = commands.CommandContext(
            self._state(), self.config.home, self.navigator.status.home_ned_m, self.commander,
            self.reset_episode, partial(self.set_interval, link),
            partial(self.request_message, link))
        result = commands.execute(ctx, request.command, request.params, request.frame)
        if result.malformed:
            self.rejects.add("bad_command")
        self._published()
        return result

    def _on_plan_change(self, change: PlanChange) -> bool:
        """A plan uploaded or cleared: the commander and navigator take it."""
        self.commander.plan_changed(change.kind, change.items, self.vehicle.x)
        return True

    def _on_current_item(self, item: CurrentItem) -> bool:
        """MISSION_SET_CURRENT: a refusal is said; MISSION_CURRENT answers either way."""
        reason = self.commander.set_current_item(item.seq, self._state())
        if reason:
            self._say(mavlink.MAV_SEVERITY_WARNING, reason)
            self.events.messages.append(self.navigator.mission_current(
                self.commander.status.in_mission))
        return True

    def _on_battery_report(self, report: BatteryReport) -> bool:
        """Another component's BATTERY_STATUS, taken or left as PX4 does
        (flightstack/autopilot/batteries.py)."""
        self.batteries.report(report, self.sim.t_s)
        return False

    def _on_parameter_update(self, update: ParameterUpdate) -> bool:
        """The changed value broadcast on every link (PX4's parameter manager's); SIM_* changes
        take effect at once (the others are read where they are used)."""
        self.handlers.broadcast_param(update.name)
        if self.flight_log is not None:
            self.flight_log.parameter(update.name)
        if update.name.startswith("SIM_"):
            self.sensors.noise = self._noise()
            if update.name == "SIM_SEED":
                self.sensors.rng = np.random.default_rng(int(self.params["SIM_SEED"]))
        return False

    def _noise(self) -> NoiseStd:
        """Sensor noise from the SIM_* parameters."""
        p = self.params
        return NoiseStd(p["SIM_LASER_STD"], p["SIM_ACC_STD"], p["SIM_GYRO_STD"],
                        p["SIM_ATT_STD"], p["SIM_VEL_STD"], p["SIM_RNG_STD"],
                        p["SIM_MOCAP_STD"]).scaled(p["SIM_NOISE_SCALE"])

    # ---- what a command may ask of the vehicle process ---------------------------------------

    def reset_episode(self, p_ned_m, yaw_rad: float, v_ned_m_s=(0.0, 0.0, 0.0)) -> str:
        """Place the vehicle (docs/design.md §2 reset); '' on success, else why it is infeasible.

        The episode's sensor noise depends on SIM_SEED alone, not on what came before it (a
        vehicle that flew other episodes, or waited a while, draws the same sequence).
        """
        refused = self.sim.place(p_ned_m, yaw_rad, v_ned_m_s,
                                 np.random.default_rng(int(self.params["SIM_SEED"])))
        if refused:
            return refused
        self.commander.on_reset()
        self.control.on_reset()
        self._published()
        n, e, d = (float(v) for v in p_ned_m)
        self._say(mavlink.MAV_SEVERITY_INFO, f"Reset to n={n:.2f} e={e:.2f} d={d:.2f}")
        return ""

    def set_interval(self, link: Link, message_id: float, interval_us: float) -> str:
        """MAV_CMD_SET_MESSAGE_INTERVAL: -1 disables, 0 restores the default (COMPONENT_METADATA:
        off, as PX4 streams it only when asked)."""
        name = MESSAGE_NAMES.get(int(message_id)) if math.isfinite(message_id) else None
        if message_id == codec.COMPONENT_METADATA.id and link.allowed is None:
            name = codec.COMPONENT_METADATA.msgname
        if name is None or (link.allowed is not None and name not in link.allowed):
            return f"Message {message_id:g} cannot be streamed on the {link.name} link"
        if link is self.api and name in self._kernel.frame_names:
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
        if name == codec.COMPONENT_METADATA.msgname:
            schedule = self.metadata_schedules.setdefault(link.name, streams.StreamSchedule({}))
        else:
            schedule = self.schedules[link.name]
        schedule.set_interval(name, interval)
        return ""

    def request_message(self, link: Link, message_id: float) -> str:
        """MAV_CMD_REQUEST_MESSAGE: send one message now; refused when it has nothing to send
        (PX4 answers DENIED when its stream sends nothing: mavlink_receiver.cpp
        handle_request_message_command)."""
        if message_id == codec.COMPONENT_METADATA.id and link.allowed is None:
            link.send(metadata.component_metadata(self.sim.t_s))
            return ""
        name = MESSAGE_NAMES.get(int(message_id)) if math.isfinite(message_id) else None
        if name is None or (link.allowed is not None and name not in link.allowed):
            return f"Message {message_id:g} not available on the {link.name} link"
        why = unavailable(name, self.status_record())
        if why:
            return f"{name}: {why}"
        self._send_compiled(link, (name,))
        return ""

    # ---- output ------------------------------------------------------------------------------

    def status_record(self) -> np.ndarray:
        """The vehicle's status record now (``flightstack.core.layout.STATUS``), all of it
        written (its derived fields are the encoder's): what every message the vehicle sends
        is made of."""
        self._write_step()
        self._write_vehicle()
        return self._record

    def _write_step(self) -> None:
        """The record's every-step part: sensor readings (as injected failures leave them),
        time, true state."""
        sim, r = self.sim, self._record
        r[STATUS.readings] = sim.frame.readings
        if self.commander.status.sensor_faults or self._stuck:
            self._apply_sensor_faults(r)
        r[STATUS.t_s] = sim.t_s
        r[STATUS.state] = sim.vehicle.s[:13]

    def _apply_sensor_faults(self, r: np.ndarray) -> None:
        """An OFF sensor reads NaN (no data: HIGHRES_IMU's NaN, the integer messages' 0); a
        STUCK one its readings of the step the failure began, until it works again."""
        faults = dict(self.commander.status.sensor_faults)
        for unit in [unit for unit in self._stuck if faults.get(unit) != FAILURE_TYPE_STUCK]:
            del self._stuck[unit]
        for unit, kind in faults.items():
            readings = SENSOR_FIELDS[unit]
            if kind == FAILURE_TYPE_OFF:
                for at in readings:
                    r[at] = math.nan
                continue
            held = self._stuck.setdefault(unit, [np.array(r[at]) for at in readings])
            for at, values in zip(readings, held, strict=True):
                r[at] = values

    def _write_vehicle(self, due: tuple[str, ...] | None = None) -> None:
        """The record's vehicle part, from the commander's published status: modes, health,
        battery, home, GPS, mission, clock; the PWM outputs only when ACTUATOR_OUTPUT_STATUS
        is among the messages due, the flown setpoints only when one of TARGET_MESSAGES is,
        the orbit only with ORBIT_EXECUTION_STATUS (None: all of it, as for a message sent
        now)."""
        status, r = self.commander.status, self._record
        nav = status.navigation
        armed = mavlink.MAV_MODE_FLAG_SAFETY_ARMED if status.armed else 0
        r[STATUS.base_mode] = (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                               | _base_mode_flags(status.mode) | armed)
        r[STATUS.custom_mode] = modes.custom_mode(status.mode)
        crashed = self.vehicle.crashed
        if crashed:
            r[STATUS.system_status] = mavlink.MAV_STATE_EMERGENCY
        else:
            r[STATUS.system_status] = (mavlink.MAV_STATE_ACTIVE if status.armed
                                       else mavlink.MAV_STATE_STANDBY)
        r[STATUS.landed_state] = _landed_state(status, self.vehicle.airborne)
        r[STATUS.health] = _health(status, crashed)
        r[STATUS.errors_comm] = self.reject_total()
        r[STATUS.mav_type] = self.params["MAV_TYPE"]
        motors = self._motor_outputs(status)
        r[STATUS.throttle] = sum(motors) / len(motors)
        stopped = self._output_stopped(status)
        if stopped:
            motors = [math.nan if off else c for c, off in zip(motors, stopped, strict=True)]
        r[STATUS.motor_outputs] = motors + [math.nan] * (MOTORS_MAX - len(motors))
        if due is None or OUTPUTS_MESSAGE in due:
            r[STATUS.actuator_outputs_s] = output_widths_s(
                self.params, motors, status.armed or status.motor_test is not None,
                status.actuator_set, stopped)
        battery = self.battery
        r[STATUS.battery_voltage_v], r[STATUS.battery_current_a] = (battery.voltage_v,
                                                                    battery.current_a)
        r[STATUS.battery_remaining] = battery.remaining
        r[STATUS.battery_consumed_mah] = battery.consumed_mah
        r[STATUS.origin_lat_deg], r[STATUS.origin_lon_deg], r[STATUS.origin_alt_m] = \
            self.config.home
        r[STATUS.home_ned_m] = nav.home_ned_m
        r[STATUS.home_q_wxyz] = quat_from_euler(0.0, 0.0, nav.home_yaw_rad)
        r[STATUS.gps_fix_type], r[STATUS.gps_satellites] = (
            (mavlink.GPS_FIX_TYPE_3D_FIX, GPS_SATELLITES) if status.gps_ok
            else (mavlink.GPS_FIX_TYPE_NO_GPS, 0))
        r[STATUS.mission_seq], r[STATUS.mission_total], r[STATUS.mission_state] = (
            nav.mission_seq, nav.mission_total, nav.mission_state)
        r[STATUS.mission_mode] = 1 if status.in_mission else 2
        if due is None or not TARGET_MESSAGES.isdisjoint(due):
            self._write_targets(r)
        if due is None or ORBIT_MESSAGE in due:
            orbit = self.navigator.flight
            r[STATUS.orbit_active] = status.mode == modes.ORBIT and isinstance(orbit, Orbit)
            if r[STATUS.orbit_active]:
                r[STATUS.orbit_centre_ned_m] = (*orbit.centre_ne_m, orbit.down_m)
                r[STATUS.orbit_radius_m] = orbit.radius_m
        r[STATUS.unix_time_s] = time.time()

    def _write_targets(self, r: np.ndarray) -> None:
        """The setpoints the built-in controller flew in the latest slice
        (``FlightControl.position_target``, ``attitude_target``); NaN, and not valid, where
        it flew none."""
        position, attitude = self.control.position_target, self.control.attitude_target
        r[STATUS.position_target_valid] = position is not None
        if position is None:
            r[STATUS.position_target] = math.nan
        else:
            r[STATUS.position_target_ned_m] = position.p_ned_m
            r[STATUS.position_target_v_ned_m_s] = position.v_ned_m_s
            r[STATUS.position_target_a_ned_m_s2] = position.a_ned_m_s2
            r[STATUS.position_target_yaw_rad] = position.yaw_rad
            r[STATUS.position_target_yaw_rate_rad_s] = position.yaw_rate_rad_s
        r[STATUS.attitude_target_valid] = attitude is not None
        if attitude is None:
            r[STATUS.attitude_target] = math.nan
        else:
            r[STATUS.attitude_target_q_wxyz] = attitude.q_wxyz
            r[STATUS.attitude_target_w_frd_rad_s] = attitude.w_frd_rad_s
            r[STATUS.attitude_target_thrust] = attitude.thrust

    def _output_stopped(self, status: VehicleStatus) -> tuple[bool, ...]:
        """The motors whose output is stopped (PX4's NaN actuator, the disarmed pulse): an
        injected WRONG's and those the control allocation has removed; () for none."""
        removed = self.control.controller.allocator.removed
        if not (any(removed) or any(status.motor_faults)):
            return ()
        return tuple(fault == FAILURE_TYPE_WRONG or gone
                     for fault, gone in zip(status.motor_faults, removed, strict=True))

    def _motor_outputs(self, status: VehicleStatus) -> list[float]:
        """Normalized motor outputs in [0, 1], one per motor; 0 while the motors are stopped."""
        if not (status.armed or status.motor_test is not None):
            return [0.0] * self.control.motors
        return codec.motor_outputs(self.sim.targets.tolist())

    def reject_total(self) -> int:
        """Every rejected input so far: parse failures on every link and refused content."""
        return sum(sum(link.rejects.values()) for link in self.links) + sum(
            self.rejects.counts.values())

    def _publish(self) -> None:
        """Queued texts, then the API link's due streams and its frame (one encoding), then
        the GCS link's due streams, then the payload link's.

        The API link goes out first: its frame closes the step (docs/design.md §3) and releases the
        lockstep controller, whose work then overlaps the GCS link's telemetry. The record's
        vehicle part is written only on steps where a message due reads it; a message due
        that has nothing to send (``messages.sendable``) is skipped, as PX4's stream sends
        nothing without its data.
        """
        events = self.events
        for severity, text in events.texts:
            self._announce(severity, text)
        events.texts.clear()
        self._send_event_streams()
        for msg in events.messages:
            for link in self.links:
                link.send(msg)
        events.messages.clear()
        api, gcs, kernel, t_s = self.api, self.gcs, self._kernel, self.sim.t_s
        api_due = tuple(self.schedules["api"].due(t_s)) + kernel.frame_names
        gcs_due = tuple(self.schedules["gcs"].due(t_s))
        payload = self.payload
        payload_due = () if payload is None else tuple(self.schedules["payload"].due(t_s))
        self._write_step()
        vehicle = (kernel.reads_vehicle(api_due) or kernel.reads_vehicle(gcs_due)
                   or kernel.reads_vehicle(payload_due))
        targets = False
        if vehicle:
            due = api_due + gcs_due + payload_due
            targets = not TARGET_MESSAGES.isdisjoint(due)
            self._write_vehicle(due)
            record = self._record
            api_due, gcs_due = sendable(api_due, record), sendable(gcs_due, record)
            payload_due = sendable(payload_due, record)
        self._send_compiled(api, api_due)
        self._frame_sent_s = time.monotonic()
        api.transmit()
        if gcs_due:
            self._send_compiled(gcs, gcs_due)
        gcs.transmit()
        if payload is not None:
            if payload_due:
                self._send_compiled(payload, payload_due)
            payload.transmit()
        log = self.flight_log
        if log is not None:
            flown = self.control.flown
            if not targets and (flown is not None or self._record_view[_TARGET_VALID]):
                self._write_targets(self._record)  # the log's setpoints, every step flown
            log.step(vehicle, None if flown is None else self.control.trajectory_setpoint)

    def send_now(self, link: Link, name: str) -> None:
        """One message of the table (``flightstack.core.messages``) now, of the whole record."""
        self.status_record()
        self._send_compiled(link, (name,))

    def _send_compiled(self, link: Link, names: tuple[str, ...]) -> None:
        """Messages of the status record as it stands, encoded in one call
        (``flightstack.mavlink.telemetrykernel``); with BATTERY_STATUS, after the vehicle's
        own pack, the reported batteries this link has not sent since they were published."""
        data, ends = self._kernel.encode(names, self._record, link.mav, link.signer)
        link.send_frames(data, ends, names)
        if BATTERY_MESSAGE in names:
            for battery in self.batteries.due(link.name, self.sim.t_s):
                link.send(codec.battery_status(battery.report, battery.charge_state))

    def _send_frame(self) -> None:
        """The per-step sensor frame of the present state on the API link, all stamped with
        the step's time (framed in one compiled call: ``flightstack.mavlink.telemetrykernel``)."""
        self._write_step()
        self._send_compiled(self.api, self._kernel.frame_names)
        self._frame_sent_s = time.monotonic()

    def _say(self, severity: int, text: str) -> None:
        """STATUSTEXT on every link now (and its event)."""
        log.info("%s", text)
        self._announce(severity, text)

    def _announce(self, severity: int, text: str) -> None:
        """A text into the ULog and as STATUSTEXT on every link, then, when it is one of the
        vehicle's events (flightstack/autopilot/eventtable.py), that EVENT on the links that
        carry events, as PX4 says both (``mavlink_log_*`` and ``events::send``)."""
        self._log_text(severity, text)
        for link in self.links:
            link.send_text(severity, text)
        event = said(text) if self.event_links else None
        if event is not None:
            message = self.event_sender.publish(event, self.sim.t_s).message()
            for link in self.event_links:
                link.send(message)

    def _send_event_streams(self) -> None:
        """CURRENT_EVENT_SEQUENCE on the links that carry events when due, and
        COMPONENT_METADATA where SET_MESSAGE_INTERVAL streams it."""
        t_s = self.sim.t_s
        if self.event_links and self.event_sender.current_sequence_due(t_s):
            message = self.event_sender.current_sequence()
            for link in self.event_links:
                link.send(message)
        for name, schedule in self.metadata_schedules.items():
            if schedule.due(t_s):
                self._link_named[name].send(metadata.component_metadata(t_s))

    def _log_text(self, severity: int, text: str) -> None:
        """A STATUSTEXT into the ULog, at the present step's time."""
        if self.flight_log is not None:
            self.flight_log.text(severity, codec.time_usec(self.sim.t_s), text)

    def _ack(self, link: Link, request: CommandRequest, result: int, reason: str) -> None:
        """COMMAND_ACK from 1/1 to the sender (MAVSDK requires the source to match)."""
        if reason:
            self._say(mavlink.MAV_SEVERITY_WARNING if result != mavlink.MAV_RESULT_ACCEPTED
                      else mavlink.MAV_SEVERITY_INFO, reason)
        link.send(mavlink.MAVLink_command_ack_message(request.command, result, 0, 0,
                                                      *request.sender))


def _signing_refusals(link: Link) -> int:
    """Frames a link has refused for their signature so far."""
    return sum(link.rejects[k] for k in SIGNING_REFUSALS)


def _landed_state(status: VehicleStatus, airborne: bool) -> int:
    """MAV_LANDED_STATE."""
    if not airborne:
        return mavlink.MAV_LANDED_STATE_ON_GROUND
    if status.mode == modes.TAKEOFF:
        return mavlink.MAV_LANDED_STATE_TAKEOFF
    if status.landing:
        return mavlink.MAV_LANDED_STATE_LANDING
    return mavlink.MAV_LANDED_STATE_IN_AIR


def _health(status: VehicleStatus, crashed: bool) -> int:
    """SYS_STATUS health bits: every sensor's, less what a crash, an injected failure (a
    sensor off; a stuck one still reports), a fence breach or a failed motor (PX4's
    motors_escs health, MOTOR_OUTPUTS) takes away."""
    health = SENSOR_BITS
    if crashed:
        health &= ~mavlink.MAV_SYS_STATUS_PREARM_CHECK
    if not status.gps_ok:
        health &= ~mavlink.MAV_SYS_STATUS_SENSOR_GPS
    for unit, kind in status.sensor_faults:
        if kind == FAILURE_TYPE_OFF:
            health &= ~SENSOR_HEALTH_BITS[unit]
    if status.navigation.fence_breach:
        health &= ~mavlink.MAV_SYS_STATUS_GEOFENCE
    if any(status.motor_failures):
        health &= ~mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    return health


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
