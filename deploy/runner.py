"""The deploy loop: fly an ONNX policy from the onboard sensor messages, with a watchdog.

Every control step: the link closes the step's sensor frame (OBSTACLE_DISTANCE, with the latest
VISION_SPEED_ESTIMATE, ATTITUDE_QUATERNION and DISTANCE_SENSOR), the watchdog checks the stamps
of the messages the policy reads, the shared builder makes the observation
(``flightstack.core.observation``, docs/design.md §4), the policy gives four rotor speeds, and
SET_ACTUATOR_CONTROL_TARGET goes out stamped with the frame's time.

Commands stream from the first frame on, as PX4 needs a command stream before OFFBOARD; outside
OFFBOARD the vehicle ignores their values (in lockstep they still move its clock). Without
``takeover`` the process waits for an operator to select OFFBOARD and arm, which it sees in the
vehicle's HEARTBEAT (sent at 1 Hz, so a flight's start and end are known to within a second),
and follows every flight until a crash, ``max_duration_s`` of simulated time since the latest
takeover, or SIGINT/SIGTERM.

With ``takeover`` the process flies one flight. After STREAM_BEFORE_TAKEOVER_S of simulated time
of streaming it reads the height above the ground (``height_above_ground_m``: the downward
range, tilt corrected). A vehicle in the air is taken over at once: OFFBOARD, arm. A vehicle on
the ground (below GROUND_CLEARANCE_M) takes off first, as a companion computer takes off a PX4
(MAVSDK's arm and takeoff): arm, then MAV_CMD_NAV_TAKEOFF to ``takeoff_altitude_m`` (the
policy's training task's start altitude), flown by the vehicle's own AUTO.TAKEOFF; once a
HEARTBEAT shows AUTO.LOITER (the vehicle reached the altitude) and the height holds within
TAKEOFF_HOLD_M at less than TAKEOFF_HOLD_SPEED_M_S, OFFBOARD, arm. The policy so takes over at
hover (in lockstep every frame is answered with a motor command, which in OFFBOARD overrides a
velocity setpoint, so no speed-up phase can precede it); the training conditions include hover
starts. NAV_TAKEOFF carries its altitude as AMSL in param7, which the process takes from the
barometer (HIGHRES_IMU.pressure_alt, less the height): over the onboard link the vehicle serves
no PARAM_SET, so MAVSDK's way (MIS_TAKEOFF_ALT, then NAV_TAKEOFF with NaN) is closed, and no
position is needed. A refused takeoff or takeover ends the run with one line saying what to do;
a takeoff that does not hold within TAKEOFF_TIMEOUT_S is landed. The run ends when the flight
does: the vehicle leaves armed OFFBOARD (``left-offboard``), the watchdog lands it
(``watchdog-land``), it crashes, restarts, the flight reaches ``max_duration_s`` or a signal
comes; that ending is the run's ``end_reason`` (a restart before the flight ends the run too).

A flight runs from the first frame answered in armed OFFBOARD to the frame it ended at, and
only those frames count for it: its distance (VISION_SPEED_ESTIMATE's horizontal speed,
integrated), its lowest and highest height, and whether it left the ground (a height above
GROUND_CLEARANCE_M). One that never did ends ``never-airborne`` (unless it crashed) and is not
counted as flown. When the process stops, a vehicle still flying on its commands is handed over
to the built-in LAND; in lockstep the frame it stopped at is answered (values ignored outside
OFFBOARD), so whatever the vehicle does next starts at once.

Watchdog (``deploy.watchdog``): sensor messages more than three control periods older than their
frame, stamped after it, or (real time) a frame older than three periods by the wall clock or
none at all for that long, and a non-finite network output, each trip it: the step's command is
not sent and, if the vehicle is flying on this process's commands, it is put into LAND
(MAV_CMD_NAV_LAND). Every trip is logged and recorded. In lockstep every frame must still be
answered or the vehicle's clock stops: a trip answers it with the last policy command sent,
whose values the vehicle ignores as it is not (or, after an accepted LAND, no longer) in
OFFBOARD. If LAND is refused or unacknowledged, or no policy command was ever sent, the frame is
left unanswered: the vehicle then falls back to real time and its own offboard-loss failsafe
(docs/design.md §2-3), and with no command stream it cannot be switched into OFFBOARD.

An operator who engages OFFBOARD during a run of trips is seen in the next HEARTBEAT (within a
second); until then the vehicle holds the last policy command, as PX4 holds the last setpoint,
and the next trip lands it.
"""

from __future__ import annotations

import contextlib
import gc
import json
import logging
import math
import os
import signal
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from deploy import watchdog
from deploy.onboardlink import MessageFrame, OnboardLink, VehicleTimeout
from deploy.policy import OnnxPolicy
from deploy.timing import CLOCK, CLOCK_NAME, LatencyRecorder
from flightstack.core import codec, modes, ports, signing
from flightstack.core.codec import mavlink
from flightstack.core.errors import ConfigError, WorldError
from flightstack.core.observation import observation_from_messages
from flightstack.core.worlds import make_world

log = logging.getLogger(__name__)

SUMMARY_FORMAT = "mpcgps-deploy/1"
"""The ``format`` of the JSON summary."""
STREAM_BEFORE_TAKEOVER_S = 1.0
"""Simulated time of streamed commands before ``takeover`` selects OFFBOARD (PX4's rule)."""
EVENTS_KEPT = 200
"""Watchdog events kept for the summary (all are logged and counted)."""
LOCKSTEP_WAIT_S = 0.1
"""Lockstep: longest wait for a frame before the stop flag is looked at again."""
REALTIME_WAIT_S = codec.seconds_from_usec(watchdog.PERIOD_US)
"""Real time: longest wait for a frame before the watchdog looks at the wall clock again."""
TAKEOVER_COMMAND_TIMEOUT_S = 3.0
"""How long the takeover's and takeoff's commands are resent without an ack."""
GROUND_CLEARANCE_M = 0.3
"""Height above the ground beyond which the vehicle is in the air: below it ``takeover`` takes
off first, and a flight that never exceeds it never left the ground."""
RANGE_COS_MAX_TILT = math.cos(math.radians(45.0))
"""Cosine of the largest tilt at which the downward range measures the height (PX4's EKF2
range-finder tilt limit, 45 deg)."""
TAKEOFF_HOLD_M = 0.05
"""The takeoff holds its altitude once the height is within this of it, in AUTO.LOITER."""
TAKEOFF_HOLD_SPEED_M_S = 0.3
"""The takeoff holds only while the vehicle also moves slower than this (VISION_SPEED_ESTIMATE):
the takeover is at hover."""
TAKEOFF_TIMEOUT_S = 30.0
"""Simulated time from the takeoff's acceptance within which it must hold its altitude, else
the vehicle is landed and the run ends (``takeoff-failed``)."""
TAKE_OFF_BY_HAND = ("take off from a ground station (AUTO.TAKEOFF) and run deploy --takeover "
                    "again once the vehicle holds in the air")
"""What to do when deploy cannot take off itself."""
EXIT_CODES = {"max-duration": 0, "signal": 0, "crash": 1, "watchdog-land": 1,
              "left-offboard": 1, "vehicle-restarted": 1, "never-airborne": 1,
              "takeover-refused": 1, "takeoff-refused": 1, "takeoff-failed": 1, "no-vehicle": 1}
"""Exit code of each end reason: 0 stopped as asked (a flight flown to its end), 1 an ending
that is not a full flight (2 is kept for usage and policy-file errors)."""


@dataclass(frozen=True)
class DeployConfig:
    """Everything `mpcgps deploy` is started with."""

    policy: Path
    """The policy.onnx to fly (docs/design.md §5)."""
    instance: int = 0
    """Vehicle instance I: API link on udp 14540+I, system id 1+I (docs/design.md §1)."""
    takeover: bool = False
    """Fly one flight: take off first if the vehicle is on the ground, then select OFFBOARD and
    arm after streaming commands for STREAM_BEFORE_TAKEOVER_S; without it, an operator does,
    as often as they like."""
    takeoff_altitude_m: float | None = None
    """Height above the ground a ``takeover`` from the ground takes off to (None: the start
    altitude of the policy's training task)."""
    lockstep: bool = False
    """The vehicle runs in lockstep (answer every frame, no wall-clock staleness); else real
    time."""
    max_duration_s: float | None = None
    """Stop after this much simulated time since the takeover (None: run until signalled)."""
    timing_json: Path | None = None
    """Where the JSON summary (timing and flight) is written on exit (None: printed only)."""
    api_port: int | None = None
    """Local udp port to bind, where the vehicle sends its API link (default 14540+I; with
    vehicle_port, a port the OS picks; 0: a port the OS picks)."""
    vehicle_port: int | None = None
    """The vehicle's own API port: say HEARTBEAT there until it answers (a vehicle whose API
    link has no remote port, as the evaluator starts it); None: wait to be sent to."""
    bind_host: str = "127.0.0.1"
    """Address to bind."""
    system_id: int | None = None
    """The vehicle's system id (default 1+I)."""
    connect_timeout_s: float = 30.0
    """Wait this long for the vehicle's first HEARTBEAT."""
    force_onnxruntime: bool = False
    """Run the network with onnxruntime even where the compiled kernel supports it."""
    signing_key: Path | None = None
    """MAVLink 2 signing key file: sign every frame sent (a vehicle started with it refuses
    unsigned ones)."""

    def __post_init__(self):
        if not 0 <= self.instance <= 254:
            raise ConfigError(f"--instance must be in 0..254 (system id 1+I), got "
                              f"{self.instance}")
        if self.max_duration_s is not None and not (
                math.isfinite(self.max_duration_s) and self.max_duration_s > 0):
            raise ConfigError(f"--max-duration must be > 0 s, got {self.max_duration_s}")
        if self.takeoff_altitude_m is not None and not (
                math.isfinite(self.takeoff_altitude_m)
                and self.takeoff_altitude_m > GROUND_CLEARANCE_M):
            raise ConfigError(f"--takeoff-altitude must be > {GROUND_CLEARANCE_M:g} m (clear "
                              f"of the ground), got {self.takeoff_altitude_m}")
        if self.api_port is not None and not 0 <= self.api_port < 65536:
            raise ConfigError(f"--api-port must be in 0..65535, got {self.api_port}")
        if self.vehicle_port is not None and not 0 < self.vehicle_port < 65536:
            raise ConfigError(f"--vehicle-port must be in 1..65535, got {self.vehicle_port}")
        if self.system_id is not None and not 0 < self.system_id < 256:
            raise ConfigError(f"--system-id must be in 1..255, got {self.system_id}")
        if not (math.isfinite(self.connect_timeout_s) and self.connect_timeout_s > 0):
            raise ConfigError(f"--connect-timeout must be > 0 s, got {self.connect_timeout_s}")

    @property
    def port(self) -> int:
        """The udp port bound: api_port, else 0 (the OS picks) with a vehicle port, else
        14540 + instance."""
        if self.api_port is not None:
            return self.api_port
        return 0 if self.vehicle_port is not None else ports.api_peer_port(self.instance)

    @property
    def vehicle_system_id(self) -> int:
        """system_id or 1 + instance."""
        return 1 + self.instance if self.system_id is None else self.system_id


def task_start_altitude_m(training: dict) -> float | None:
    """The start altitude of the built-in world a policy's training record names as its task
    (None if it names none)."""
    try:
        return -make_world(str(training.get("task"))).start.down_m
    except WorldError:
        return None


def height_above_ground_m(distance, attitude) -> float | None:
    """Height above the ground below, from a DISTANCE_SENSOR and an ATTITUDE_QUATERNION: the
    downward range times the cosine of the tilt (PX4's distance to the bottom); None without
    either message or beyond RANGE_COS_MAX_TILT."""
    if distance is None or attitude is None:
        return None
    w, x, y, z = attitude.q1, attitude.q2, attitude.q3, attitude.q4
    cos_tilt = w * w - x * x - y * y + z * z  # R[2, 2]: the body's down axis on NED down
    if cos_tilt < RANGE_COS_MAX_TILT:
        return None
    return codec.decode_distance_sensor(distance) * cos_tilt


@dataclass
class Flight:
    """One stretch of the vehicle flying, armed in OFFBOARD, on this process's commands."""

    by: str
    """'deploy' (``takeover``) or 'operator' (seen in the HEARTBEAT)."""
    takeover_time_usec: int
    """Stamp of the first frame answered in armed OFFBOARD, simulated µs."""
    end_time_usec: int | None = None
    """Stamp of the frame at which it ended."""
    end: str | None = None
    """'max-duration', 'signal', 'crash', 'watchdog-land', 'left-offboard',
    'vehicle-restarted', or 'never-airborne' for any but a crash when it never left the
    ground."""
    steps: int = 0
    """Policy commands sent during it."""
    distance_m: float = 0.0
    """Horizontal distance flown: VISION_SPEED_ESTIMATE's horizontal speed integrated over its
    frames (trapezoidal, between frame stamps)."""
    altitude_min_m: float | None = None
    """Lowest height above the ground over its frames (``height_above_ground_m``; None without
    one)."""
    altitude_max_m: float | None = None
    """Highest height above the ground over its frames."""
    left_ground: bool = False
    """The height exceeded GROUND_CLEARANCE_M in one of its frames."""
    _sampled_usec: int | None = field(default=None, repr=False)
    """Stamp of the latest frame sampled."""
    _speed: tuple[int, float] | None = field(default=None, repr=False)
    """Stamp and horizontal speed of the latest frame with a speed, for the integral."""

    def sample(self, frame: MessageFrame) -> None:
        """One of its frames (again: ignored): distance, height range, ground clearance."""
        if frame.time_usec == self._sampled_usec:
            return
        self._sampled_usec = frame.time_usec
        speed = frame.speed
        if speed is not None:
            v_m_s = math.hypot(speed.x, speed.y)
            if self._speed is not None:
                t0, v0 = self._speed
                self.distance_m += 0.5 * (v0 + v_m_s) * codec.seconds_from_usec(
                    frame.time_usec - t0)
            self._speed = (frame.time_usec, v_m_s)
        height = height_above_ground_m(frame.distance, frame.attitude)
        if height is not None:
            if self.altitude_min_m is None or height < self.altitude_min_m:
                self.altitude_min_m = height
            if self.altitude_max_m is None or height > self.altitude_max_m:
                self.altitude_max_m = height
            self.left_ground = self.left_ground or height > GROUND_CLEARANCE_M

    def as_dict(self) -> dict:
        """JSON form, with the duration in simulated seconds."""
        end = self.end_time_usec
        duration = (None if end is None
                    else codec.seconds_from_usec(end - self.takeover_time_usec))
        return {"by": self.by, "takeover_time_usec": self.takeover_time_usec,
                "end_time_usec": end, "duration_s": duration, "end": self.end,
                "steps": self.steps, "distance_m": round(self.distance_m, 3),
                "altitude_min_m": _rounded(self.altitude_min_m),
                "altitude_max_m": _rounded(self.altitude_max_m),
                "left_ground": self.left_ground}


@dataclass
class Takeoff:
    """``takeover``'s takeoff from the ground, flown by the vehicle's AUTO.TAKEOFF."""

    time_usec: int
    """Stamp of the frame after which it was commanded, simulated µs."""
    target_altitude_m: float
    """The height above the ground asked for."""
    heartbeats: int
    """The link's HEARTBEAT count when it was accepted: later ones show its progress."""
    reached_time_usec: int | None = None
    """Stamp of the frame at which it held its altitude (the takeover followed)."""
    altitude_m: float | None = None
    """The height then."""

    def as_dict(self) -> dict:
        """JSON form."""
        return {"time_usec": self.time_usec, "target_altitude_m": self.target_altitude_m,
                "reached_time_usec": self.reached_time_usec,
                "altitude_m": _rounded(self.altitude_m)}


def _rounded(value: float | None) -> float | None:
    """A height for the summary: mm, None kept."""
    return None if value is None else round(value, 3)

@dataclass
class Counts:
    """Per-step counters of the loop."""

    frames: int = 0
    """Sensor frames handled."""
    commands: int = 0
    """Policy commands sent (one per frame that passed the watchdog)."""
    clock_answers: int = 0
    """Lockstep frames answered with values the vehicle ignores: after a watchdog trip, and
    the frame the run stopped at."""
    old_frames: int = 0
    """Frames not newer than the previous one (repeated or out of order), ignored."""
    watchdog_events: int = 0
    """Watchdog trips."""


@dataclass
class StopFlag:
    """Set by SIGINT/SIGTERM: the loop finishes the step and stops."""

    signal_name: str | None = None
    """The signal received, None while running."""

    def __call__(self) -> bool:
        return self.signal_name is not None


@contextlib.contextmanager
def stop_on_signals(flag: StopFlag):
    """SIGINT and SIGTERM set ``flag`` while inside; the previous handlers come back after."""
    def handler(signum, _frame):
        flag.signal_name = signal.Signals(signum).name
        log.info("deploy: %s, stopping", flag.signal_name)

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield flag
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


@contextlib.contextmanager
def quiet_collector():
    """Keep the garbage collector out of the control loop's way while inside.

    Everything allocated so far is frozen out of the collector's sight and the young
    generation is collected ten times less often, so a collection rarely lands in a step;
    the previous settings come back after.
    """
    thresholds = gc.get_threshold()
    gc.freeze()
    gc.set_threshold(7000, 20, 20)
    try:
        yield
    finally:
        gc.set_threshold(*thresholds)
        gc.unfreeze()


def offboard(custom_mode: int) -> bool:
    """PX4 custom mode is OFFBOARD."""
    return modes.mode_from_custom(custom_mode)[0] == modes.MAIN_OFFBOARD


class Deployment:
    """The control loop's state for one connected vehicle. ``fly()`` runs it."""

    def __init__(self, config: DeployConfig, policy: OnnxPolicy, link: OnboardLink,
                 stop: StopFlag, takeoff_altitude_m: float | None = None):
        self.config = config
        self.policy = policy
        self.link = link
        self.stop = stop
        self.takeoff_altitude_m = takeoff_altitude_m
        """Height a takeover from the ground takes off to (None: unknown, so such a takeoff is
        refused)."""
        self._reads_range = policy.layout.range_down is not None
        """The paper+range layout: DISTANCE_SENSOR is one of the observation's sources."""
        self.counts = Counts()
        """Loop counters."""
        self.inference = LatencyRecorder("inference")
        """Policy call: observation in, rotor speeds out."""
        self.latency = LatencyRecorder("latency")
        """Receipt of the datagram closing the frame to the return of the command's sendto."""
        self.flights: list[Flight] = []
        """Every flight, oldest first."""
        self.takeoff: Takeoff | None = None
        """The takeover's takeoff from the ground (None: none was needed, or it was
        refused)."""
        self.events: list[dict] = []
        """The first EVENTS_KEPT watchdog events."""
        self.crash: dict | None = None
        """{'text', 'time_usec'} of the crash report that ended the run."""
        self.end_reason: str | None = None
        """Why the loop stopped (a key of EXIT_CODES)."""
        self.hold_rad_s: np.ndarray | None = None
        """The last policy command sent (None before the first): the values of a lockstep
        clock answer."""
        self._flight: Flight | None = None
        self._starting: str | None = None
        self._takeover_usec: int | None = None
        self._takeover_pending = config.takeover
        self._taking_off = False  # in the takeoff we commanded, until our takeover
        self._stream_start_usec: int | None = None
        self._seen_beats = 0
        self._last_stamp: int | None = None
        self._frame: MessageFrame | None = None
        self._last_frame_ns: int | None = None
        self._unanswered_usec: int | None = None
        self._in_outage = False
        self._max_duration_us = (None if config.max_duration_s is None
                                 else codec.time_usec(config.max_duration_s))

    # ---- the loop ----------------------------------------------------------------------------

    def fly(self) -> int:
        """Run until the run ends (module docstring) or a signal; the exit code."""
        realtime = not self.config.lockstep
        wait_s = REALTIME_WAIT_S if realtime else LOCKSTEP_WAIT_S
        with quiet_collector():
            while self.end_reason is None:
                if self.stop():
                    self.end_reason = "signal"
                    break
                frame = self.link.next_frame(wait_s)
                if frame is None:
                    if realtime:
                        self._check_outage()
                    continue
                self._step(frame)
        self._hand_over()
        return EXIT_CODES[self.end_reason]

    def _step(self, frame: MessageFrame) -> None:
        """One frame: bookkeeping, watchdog, observation, policy, command."""
        stamp = frame.time_usec
        if frame.new_boot:
            self._restarted(stamp)
        if self._last_stamp is not None and stamp <= self._last_stamp:
            self.counts.old_frames += 1
            return
        self._last_stamp = stamp
        self._frame = frame
        self._last_frame_ns = frame.received_ns
        self._in_outage = False
        self.counts.frames += 1
        if (self.end_reason is not None or self._crashed(frame) or self._follow_vehicle(frame)
                or self._duration_over(stamp)):
            self._unanswered_usec = stamp
            return
        sources = {"VISION_SPEED_ESTIMATE": frame.speed_usec,
                   "ATTITUDE_QUATERNION": frame.attitude_usec}
        if self._reads_range:
            sources["DISTANCE_SENSOR"] = frame.distance_usec
        trip = watchdog.check_frame(stamp, sources)
        if trip is None and not self.config.lockstep:
            trip = watchdog.check_wall_age(frame.received_ns, CLOCK())
        if trip is not None:
            self._trip(trip, stamp)
            return
        o = observation_from_messages(frame.obstacle, frame.speed, frame.attitude,
                                      frame.distance if self._reads_range else None)
        start_ns = CLOCK()
        u = self.policy(o)
        end_ns = CLOCK()
        trip = watchdog.check_output(u)
        if trip is not None:
            self._trip(trip, stamp)
            return
        sent_ns = self.link.send_rotor_speeds(stamp, u)
        self.inference.add(start_ns, end_ns)
        self.latency.add(frame.received_ns, sent_ns)
        self.counts.commands += 1
        self.hold_rad_s = u
        if self._flight is not None:
            self._flight.steps += 1
            self._flight.sample(frame)  # after the command: the step does not wait for it
        if self._takeover_pending:
            self._take_over_when_ready(frame)

    # ---- flight bookkeeping ------------------------------------------------------------------

    def _start_flight(self, by: str, stamp: int) -> None:
        """The vehicle flies on our commands from the frame stamped ``stamp`` on."""
        self._flight = Flight(by, stamp)
        self.flights.append(self._flight)
        self._takeover_usec = stamp
        log.info("deploy: flying the policy from t=%.2f s (takeover by %s)",
                 codec.seconds_from_usec(stamp), by)

    def _end_flight(self, end: str, stamp: int | None) -> None:
        """The current flight (if any) ends at the frame stamped ``stamp`` (None: the latest
        frame); with ``takeover`` so does the run, for the same reason."""
        flight = self._flight
        self._flight = None
        self._starting = None
        if flight is not None:
            flight.end_time_usec = self._last_stamp if stamp is None else stamp
            if self._frame is not None and self._frame.time_usec == flight.end_time_usec:
                flight.sample(self._frame)
            if not flight.left_ground and end != "crash":
                end = "never-airborne"
            flight.end = end
            log.info("deploy: flight ended (%s) after %.2f s", end,
                     codec.seconds_from_usec(flight.end_time_usec - flight.takeover_time_usec))
        if self.config.takeover:
            self.end_reason = end

    def _crashed(self, frame: MessageFrame) -> bool:
        """A CRASH report (or EMERGENCY while flying) ends the run; True if so."""
        text = next((t for t in frame.texts if t.startswith("CRASH:")), "")
        if not text and self._flight is not None and (
                self.link.state.system_status == mavlink.MAV_STATE_EMERGENCY):
            text = "CRASH: (system_status EMERGENCY, no text received)"
        if not text:
            return False
        self.crash = {"text": text, "time_usec": frame.time_usec}
        self._taking_off = False
        log.error("deploy: %s (t=%.2f s)", text, codec.seconds_from_usec(frame.time_usec))
        self._end_flight("crash", frame.time_usec)
        self.end_reason = "crash"
        return True

    def _follow_vehicle(self, frame: MessageFrame) -> bool:
        """Start or end the flight from our takeover or the vehicle's latest HEARTBEAT; True if
        that ended the run."""
        if self._starting is not None:
            self._start_flight(self._starting, frame.time_usec)
            self._starting = None
        state = self.link.state
        if state.heartbeats != self._seen_beats:
            self._seen_beats = state.heartbeats
            flying = state.armed and offboard(state.custom_mode)
            if flying and self._flight is None:
                self._start_flight("operator", frame.time_usec)
            elif not flying and self._flight is not None:
                log.warning("deploy: the vehicle left armed OFFBOARD (armed %s, mode %#x)",
                            state.armed, state.custom_mode)
                self._end_flight("left-offboard", frame.time_usec)
        return self.end_reason is not None

    def _duration_over(self, stamp: int) -> bool:
        """max_duration_s of simulated time since the latest takeover is over; True if so."""
        if self._max_duration_us is None or self._takeover_usec is None:
            return False
        if stamp - self._takeover_usec < self._max_duration_us:
            return False
        self.end_reason = "max-duration"
        return True

    def _restarted(self, stamp: int) -> None:
        """The vehicle rebooted: its flight is over (with ``takeover``, the run too), and an
        operator must start the next."""
        self._end_flight("vehicle-restarted", self._last_stamp)
        self._taking_off = False
        self._last_stamp = None
        self._stream_start_usec = None
        self._takeover_pending = False
        if self.end_reason is None:
            log.warning("deploy: the vehicle restarted (t=%.2f s); waiting for an operator to "
                        "select OFFBOARD and arm", codec.seconds_from_usec(stamp))
        else:
            log.warning("deploy: the vehicle restarted (t=%.2f s)", codec.seconds_from_usec(stamp))

    # ---- takeoff, takeover and hand-over -----------------------------------------------------

    def _take_over_when_ready(self, frame: MessageFrame) -> None:
        """``takeover``, after STREAM_BEFORE_TAKEOVER_S of streaming: in the air, OFFBOARD and
        arm; on the ground, take off first and take over once the altitude holds."""
        stamp = frame.time_usec
        if self._stream_start_usec is None:
            self._stream_start_usec = stamp
        if codec.seconds_from_usec(stamp - self._stream_start_usec) < STREAM_BEFORE_TAKEOVER_S:
            return
        if self.takeoff is not None:
            if self._takeoff_holds(frame):
                self._take_over()
            return
        stale = watchdog.check_frame(stamp, {"DISTANCE_SENSOR": frame.distance_usec})
        height = height_above_ground_m(frame.distance, frame.attitude)
        if stale is not None or height is None:
            why = (stale.detail if stale is not None else "the vehicle tilts beyond "
                   f"{math.degrees(math.acos(RANGE_COS_MAX_TILT)):.0f} deg")
            self._refuse("takeover-refused", f"cannot tell whether the vehicle is on the "
                         f"ground ({why}); place it on the ground or in the air, level, and "
                         "run again")
        elif height < GROUND_CLEARANCE_M:
            self._take_off(frame, height)
        else:
            self._take_over()

    def _take_off(self, frame: MessageFrame, height: float) -> None:
        """The vehicle stands on the ground: arm, then NAV_TAKEOFF to takeoff_altitude_m."""
        altitude = self.takeoff_altitude_m
        if altitude is None:
            self._refuse("takeoff-refused", "cannot take off: the policy's training task "
                         f"{self.policy.training.get('task')!r} names no built-in world, so "
                         "its start altitude is unknown; give --takeoff-altitude M, or "
                         + TAKE_OFF_BY_HAND)
            return
        imu = self.link.imu
        if imu is None:
            self._refuse("takeoff-refused", "cannot take off: no HIGHRES_IMU received (its "
                         "barometric altitude sets the takeoff's); " + TAKE_OFF_BY_HAND)
            return
        log.info("deploy: on the ground (%.2f m): arming and taking off to %.2f m", height,
                 altitude)
        arm = self._command("arming", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        if arm is not None:
            self._refuse("takeoff-refused", f"the vehicle refused arming for the takeoff "
                         f"({arm}); " + TAKE_OFF_BY_HAND)
            return
        amsl_m = imu.pressure_alt - height + altitude
        nan = math.nan
        refused = self._command("the takeoff", mavlink.MAV_CMD_NAV_TAKEOFF, nan, nan, nan, nan,
                                nan, nan, amsl_m)
        if refused is not None:
            self.link.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)
            self._refuse("takeoff-refused", f"the vehicle refused the takeoff to "
                         f"{altitude:.2f} m ({refused}); " + TAKE_OFF_BY_HAND)
            return
        self.takeoff = Takeoff(frame.time_usec, altitude, self.link.state.heartbeats)
        self._taking_off = True

    def _takeoff_holds(self, frame: MessageFrame) -> bool:
        """The takeoff reached its altitude and holds there (module docstring). A takeoff the
        vehicle left ends the run; one that does not hold within TAKEOFF_TIMEOUT_S too, and the
        hand-over lands the vehicle."""
        takeoff = self.takeoff
        state = self.link.state
        loitering = False
        if state.heartbeats > takeoff.heartbeats:
            mode = modes.mode_from_custom(state.custom_mode)
            if not state.armed or mode not in (modes.TAKEOFF, modes.LOITER):
                self._taking_off = False
                self._refuse("takeoff-failed", "the vehicle left the takeoff ("
                             f"{'armed' if state.armed else 'disarmed'}, mode "
                             f"{modes.MODE_NAMES.get(mode, hex(state.custom_mode))})")
                return False
            loitering = mode == modes.LOITER
        height = height_above_ground_m(frame.distance, frame.attitude)
        if frame.time_usec - takeoff.time_usec > codec.time_usec(TAKEOFF_TIMEOUT_S):
            shown = "?" if height is None else f"{height:.2f}"
            self._refuse("takeoff-failed", f"the takeoff did not hold "
                         f"{takeoff.target_altitude_m:.2f} m within {TAKEOFF_TIMEOUT_S:g} s "
                         f"(height {shown} m); landing; " + TAKE_OFF_BY_HAND)
            return False
        speed_m_s = (math.inf if frame.speed is None
                     else float(np.linalg.norm(codec.decode_vision_speed(frame.speed))))
        if not (loitering and height is not None
                and abs(height - takeoff.target_altitude_m) <= TAKEOFF_HOLD_M
                and speed_m_s < TAKEOFF_HOLD_SPEED_M_S):
            return False
        takeoff.reached_time_usec, takeoff.altitude_m = frame.time_usec, height
        log.info("deploy: the takeoff holds %.2f m (t=%.2f s)", height,
                 codec.seconds_from_usec(frame.time_usec))
        return True

    def _take_over(self) -> None:
        """OFFBOARD and arm; the flight starts with the next frame."""
        self._takeover_pending = False
        for what, cmd, params in (
                ("OFFBOARD", mavlink.MAV_CMD_DO_SET_MODE,
                 (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, modes.MAIN_OFFBOARD)),
                ("arming", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,))):
            refused = self._command(what, cmd, *params)
            if refused is not None:
                self._refuse("takeover-refused", f"the vehicle refused {what} ({refused})")
                return
        self._starting = "deploy"
        self._taking_off = False
        self._seen_beats = self.link.state.heartbeats  # heartbeats so far predate the takeover

    def _command(self, what: str, cmd: int, *params: float) -> str | None:
        """A command of the takeover or takeoff: None if accepted, else what the vehicle said.

        A lossy link may lose a command or its ack: it is resent every 0.5 s for up to
        TAKEOVER_COMMAND_TIMEOUT_S (a repeated OFFBOARD, arm or takeoff is accepted again).
        """
        result = self.link.command(cmd, *params, timeout_s=TAKEOVER_COMMAND_TIMEOUT_S)
        if result == mavlink.MAV_RESULT_ACCEPTED:
            return None
        if result is None:
            return f"no answer to {what} within {TAKEOVER_COMMAND_TIMEOUT_S:g} s"
        reason = self.link.recent_texts[-1] if self.link.recent_texts else "no reason given"
        return f"MAV_RESULT {result}: {reason}"

    def _refuse(self, end_reason: str, message: str) -> None:
        """End the run before (or instead of) a flight, saying why in one line."""
        self._takeover_pending = False
        log.error("deploy: %s", message)
        self.end_reason = end_reason

    def _hand_over(self) -> None:
        """On stopping: a vehicle flying on our commands, or in the takeoff we commanded, is
        handed over to the built-in LAND; in lockstep the frame the run stopped at is then
        answered (values ignored outside OFFBOARD), so that what the vehicle does next starts
        at once rather than after its lockstep silence. A LAND refused or unanswered leaves
        that frame unanswered: the vehicle then falls back to its own offboard-loss
        failsafe."""
        if self._flight is not None or self._starting is not None or self._taking_off:
            self._end_flight(self.end_reason, self._last_stamp)
            result = self.link.command(mavlink.MAV_CMD_NAV_LAND)
            log.info("deploy: handing the vehicle over to LAND (MAV_RESULT %s)", result)
            if result != mavlink.MAV_RESULT_ACCEPTED:
                return
        if self._unanswered_usec is not None:
            self._clock_answer(self._unanswered_usec)

    # ---- watchdog ----------------------------------------------------------------------------

    def _check_outage(self) -> None:
        """Real time: an outage of the frames (watchdog.check_outage) trips the watchdog, once
        per outage."""
        if self._last_frame_ns is None or self._in_outage:
            return
        trip = watchdog.check_outage(self._last_frame_ns, CLOCK())
        if trip is not None:
            self._in_outage = True
            self._trip(trip, None)

    def _trip(self, trip: watchdog.Trip, stamp: int | None) -> None:
        """No command for this step; LAND if we are flying the vehicle; answer the clock."""
        action = "skip"
        self._stream_start_usec = None  # the takeover needs an unbroken stream
        if self._flight is not None and stamp is not None:
            self._flight.sample(self._frame)
        if self._flight is not None or self._starting is not None:
            result = self.link.command(mavlink.MAV_CMD_NAV_LAND)
            if result == mavlink.MAV_RESULT_ACCEPTED:
                action = "land"
                self._end_flight("watchdog-land", stamp)
            else:
                action = "land-not-accepted"
        if stamp is not None and action != "land-not-accepted":
            self._clock_answer(stamp)
        self.counts.watchdog_events += 1
        if len(self.events) < EVENTS_KEPT:
            self.events.append({"time_usec": stamp, "kind": trip.kind, "detail": trip.detail,
                                "action": action})
        log.warning("watchdog: %s at t=%s: %s; %s", trip.kind,
                    "?" if stamp is None else f"{stamp * 1e-6:.2f} s", trip.detail, action)

    def _clock_answer(self, stamp: int) -> None:
        """Lockstep: answer a frame only to move the vehicle's clock (values ignored); not
        before a policy command was ever sent, nor in real time."""
        if self.config.lockstep and self.hold_rad_s is not None:
            self.link.send_rotor_speeds(stamp, self.hold_rad_s)
            self.counts.clock_answers += 1

    # ---- summary -----------------------------------------------------------------------------

    def summary(self) -> dict:
        """The JSON summary: end, takeoff, flights, watchdog, link counters, timing.

        ``flight_duration_s`` sums the flights that left the ground: one that never did was
        not flown.
        """
        self.link.settle()
        first = self.flights[0] if self.flights else None
        flights = [f.as_dict() for f in self.flights]
        flown_s = sum(f["duration_s"] or 0.0 for f in flights if f["left_ground"])
        stats = self.link.stats
        return {
            "format": SUMMARY_FORMAT,
            "policy": str(self.policy.path),
            "policy_backend": self.policy.backend,
            "training": self.policy.training,
            "vehicle": {"system_id": self.link.system_id, "api_port": self.link.port,
                        "lockstep": self.config.lockstep},
            "end_reason": self.end_reason,
            "takeoff": None if self.takeoff is None else self.takeoff.as_dict(),
            "takeover": None if first is None else {
                "by": first.by, "time_usec": first.takeover_time_usec},
            "crash": self.crash,
            "flight_duration_s": round(flown_s, 6),
            "flights": flights,
            "steps": vars(self.counts).copy(),
            "watchdog_events": self.events,
            "link": {"received": dict(sorted(stats.received.items())),
                     "dropped": dict(sorted(stats.dropped.items())),
                     "datagrams": stats.datagrams, "frames": stats.frames,
                     "skipped_frames": stats.skipped_frames, "sent": stats.sent,
                     "resent_commands": stats.resent_commands,
                     "events": [vars(e) for e in self.link.events]},
            "timing": {"clock": CLOCK_NAME, "inference_us": self.inference.summary_us(),
                       "message_in_to_command_out_us": self.latency.summary_us()},
        }


def run(config: DeployConfig) -> int:
    """Load the policy (PolicyFileError), connect, fly, print and write the summary.

    Returns the exit code of the end reason (EXIT_CODES). PortTaken if the port cannot be bound.
    """
    policy = OnnxPolicy.load(config.policy, compiled=not config.force_onnxruntime)
    takeoff_altitude_m = (task_start_altitude_m(policy.training)
                          if config.takeoff_altitude_m is None else config.takeoff_altitude_m)
    key = None if config.signing_key is None else signing.load_key(config.signing_key)
    stop = StopFlag()
    with stop_on_signals(stop):
        try:
            link = OnboardLink.connect(config.port, config.vehicle_system_id,
                                       host=config.bind_host,
                                       timeout_s=config.connect_timeout_s, should_stop=stop,
                                       signing_key=key, vehicle_port=config.vehicle_port)
        except VehicleTimeout as exc:
            log.error("deploy: %s", exc)
            return EXIT_CODES["no-vehicle"]
        with link:
            deployment = Deployment(config, policy, link, stop, takeoff_altitude_m)
            code = deployment.fly() if link.vehicle_address is not None else 0
            if deployment.end_reason is None:
                deployment.end_reason = "signal"
    summary = deployment.summary()
    print(format_summary(summary), flush=True)
    if config.timing_json is not None:
        write_json(config.timing_json, summary)
    return code


def write_json(path: Path, data: dict) -> None:
    """Write ``data`` as JSON atomically (a temporary file renamed into place)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, path)


def flown_text(summary: dict) -> str:
    """What was flown, as the summary's first line says it: time, distance and height range
    of the flights that left the ground, or that none did."""
    flights = summary["flights"]
    if not flights:
        return "flew 0.00 s (no takeover)"
    takeover = summary["takeover"]
    takeoff = summary["takeoff"]
    start = (f"from t={takeover['time_usec'] * 1e-6:.2f} s (takeover by {takeover['by']}"
             + ("" if takeoff is None or takeoff["altitude_m"] is None else
                f", after taking off to {takeoff['altitude_m']:.2f} m") + ")")
    airborne = [f for f in flights if f["left_ground"]]
    if not airborne:
        armed_s = sum(f["duration_s"] or 0.0 for f in flights)
        return f"never left the ground in {armed_s:.2f} s armed in OFFBOARD {start}"
    text = (f"flew {summary['flight_duration_s']:.2f} s, "
            f"{sum(f['distance_m'] for f in airborne):.1f} m, altitude "
            f"{min(f['altitude_min_m'] for f in airborne):.2f}-"
            f"{max(f['altitude_max_m'] for f in airborne):.2f} m, {start}")
    grounded = len(flights) - len(airborne)
    if grounded:
        text += f"; {grounded} of {len(flights)} flights never left the ground"
    return text


def format_summary(summary: dict) -> str:
    """The summary as a few lines of text for the terminal."""
    crash = summary["crash"]
    steps = summary["steps"]
    lines = [
        f"deploy: {summary['end_reason']}; {flown_text(summary)}"
        + ("" if crash is None else f"; {crash['text']} at t={crash['time_usec'] * 1e-6:.2f} s"),
        f"  steps: {steps['frames']} frames, {steps['commands']} commands, "
        f"{steps['clock_answers']} clock answers, {steps['watchdog_events']} watchdog events",
    ]
    for label, name in ((f"inference ({summary['policy_backend']})", "inference_us"),
                        ("message in -> command out", "message_in_to_command_out_us")):
        t = summary["timing"][name]
        if t["count"]:
            lines.append(f"  {label:<26} n={t['count']:<6} median {t['median_us']:8.1f} µs"
                         f"  p99 {t['p99_us']:8.1f} µs  max {t['max_us']:8.1f} µs")
        else:
            lines.append(f"  {label:<26} n=0")
    link = summary["link"]
    lines.append("  received: " + (", ".join(f"{k} {v}" for k, v in link["received"].items())
                                   or "nothing"))
    lines.append("  dropped: " + (", ".join(f"{k} {v}" for k, v in link["dropped"].items())
                                  or "nothing"))
    return "\n".join(lines)
