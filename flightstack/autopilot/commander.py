"""The commander: arming, the flight modes and their transitions, and the failsafes
(docs/design.md §2), as PX4's commander.

The modes are PX4's (flightstack/core/modes.py). The commander takes the requests of the MAV_CMDs
(flightstack/mavlink/commands.py), notes each offboard signal and MANUAL_CONTROL sample as it
arrives (their kind and time, not their values: those are the flight control's), runs the failsafes
at the start of each step and the mode transitions at its end (takeoff done, mission progress,
landing detected, auto-disarm). Entering a mode asks the navigator
(flightstack/autopilot/navigator.py) for its flight. It publishes ``VehicleStatus``, which
telemetry, the flight control and the step's crash check read.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from flightstack.autopilot import fence
from flightstack.autopilot.actuators import ActuatorSet
from flightstack.autopilot.events import Events
from flightstack.autopilot.failuredetector import EscStatus, MotorFailureDetector
from flightstack.autopilot.mission import MISSION
from flightstack.autopilot.navigator import (
    DISARM,
    HOLD,
    REPOSITION_OUTSIDE_CONT_FENCE,
    REPOSITION_OUTSIDE_FENCE,
    RETURN_TO_LAUNCH,
    Navigator,
    NavigatorStatus,
)
from flightstack.autopilot.paramtable import ParameterTable
from flightstack.core import modes
from flightstack.core.codec import mavlink, rotor_speed_from_command
from flightstack.core.errors import Unsupported

CONTINGENCY_BREACH = "Geofence: within GF_CONT_H_MARGIN of the emergency geofence"
"""What the vehicle says when it comes within the contingency geofence's margin (its own words:
PX4's message for it is not known here)."""
STREAM_PRESENT_S = 1.0
"""OFFBOARD needs a valid offboard signal within this much simulated time (PX4's rule)."""
MOTORS, TRAJECTORY, ATTITUDE = "motors", "trajectory", "attitude"
"""The kinds of offboard signal."""
POSITION_MODES = frozenset((modes.TAKEOFF, modes.LOITER, modes.RTL, modes.ORBIT, modes.POSCTL,
                            modes.MISSION, modes.FOLLOW_TARGET))
"""Modes that need a position estimate (GPS): lost, they fall back to LAND."""
FAILURE_UNIT_GYRO, FAILURE_UNIT_ACCEL, FAILURE_UNIT_MAG, FAILURE_UNIT_BARO = 0, 1, 2, 3
"""MAVLink FAILURE_UNIT_SENSOR_GYRO, _ACCEL, _MAG, _BARO."""
FAILURE_UNIT_GPS = 4
"""MAVLink FAILURE_UNIT_SENSOR_GPS."""
FAILURE_UNIT_MOTOR = 101
"""MAVLink FAILURE_UNIT_SYSTEM_MOTOR."""
FAILURE_TYPE_OK = 0
"""MAVLink FAILURE_TYPE_OK: the unit works again."""
FAILURE_TYPE_OFF = 1
"""MAVLink FAILURE_TYPE_OFF: the unit stops."""
FAILURE_TYPE_STUCK = 2
"""MAVLink FAILURE_TYPE_STUCK: the unit keeps reporting the value it had."""
FAILURE_TYPE_WRONG = 4
"""MAVLink FAILURE_TYPE_WRONG: for a motor, stopped without its ESC telling (PX4 main's
undetected motor failure)."""
FAILURE_TYPES = {
    FAILURE_UNIT_GYRO: (FAILURE_TYPE_OK, FAILURE_TYPE_OFF, FAILURE_TYPE_STUCK),
    FAILURE_UNIT_ACCEL: (FAILURE_TYPE_OK, FAILURE_TYPE_OFF, FAILURE_TYPE_STUCK),
    FAILURE_UNIT_MAG: (FAILURE_TYPE_OK, FAILURE_TYPE_OFF, FAILURE_TYPE_STUCK),
    FAILURE_UNIT_BARO: (FAILURE_TYPE_OK, FAILURE_TYPE_OFF, FAILURE_TYPE_STUCK),
    FAILURE_UNIT_GPS: (FAILURE_TYPE_OK, FAILURE_TYPE_OFF),
    FAILURE_UNIT_MOTOR: (FAILURE_TYPE_OK, FAILURE_TYPE_OFF, FAILURE_TYPE_WRONG),
}
"""What PX4 SITL injects, by unit: its sensors off or stuck (the simulated sensor modules'
failure checks), the GPS off, a motor off (the motor and its ESC dead: the failure detector
reports it) or wrong (the motor stopped by its output, its ESC reporting that: nothing to
detect; PX4 main's failure injection); anything else is answered UNSUPPORTED."""
FAILURE_STATES = {FAILURE_TYPE_OK: "ok", FAILURE_TYPE_OFF: "off", FAILURE_TYPE_STUCK: "stuck",
                  FAILURE_TYPE_WRONG: "wrong"}
"""How the injection's STATUSTEXT names each failure type."""
ACT_FAIL_WARN, ACT_FAIL_HOLD, ACT_FAIL_LAND, ACT_FAIL_RETURN, ACT_FAIL_TERMINATE = range(5)
"""COM_ACT_FAIL_ACT's values: warning only, hold, land, return, terminate (PX4's commander
failsafe, fromActuatorFailureActParam)."""
SENSOR_NAMES = {FAILURE_UNIT_GYRO: "gyro", FAILURE_UNIT_ACCEL: "accelerometer",
                FAILURE_UNIT_MAG: "magnetometer", FAILURE_UNIT_BARO: "barometer"}
"""The single-instance sensors whose readings an injected failure changes."""
TAKEOFF_GROUND_M = 0.3
"""A takeoff altitude at most this high is the ground: it takes MIS_TAKEOFF_ALT."""


class VehicleState(NamedTuple):
    """What a request may need to know of the airframe at the moment it is made."""

    t_s: float
    """Simulated time."""
    x: np.ndarray
    """The 13-D state (a copy)."""
    airborne: bool
    """Off the ground."""
    crashed: bool
    """Crashed and frozen until a reset."""


class VehicleStatus(NamedTuple):
    """What the commander publishes (PX4's ``vehicle_status``) with the navigator's part: the
    vehicle's status that telemetry writes into the status record (flightstack/core/layout.py
    STATUS), that the flight control flies and the step's crash check reads."""

    armed: bool
    """The motors may run."""
    mode: tuple[int, int]
    """PX4's (main, sub) mode."""
    flies_motors: bool
    """OFFBOARD on motor commands: the rotor targets are the command itself, and a ground
    contact is a crash (docs/design.md §2)."""
    landed: bool
    """Resting on the ground at the end of the latest step."""
    landing: bool
    """Descending to land (EXTENDED_SYS_STATE LANDING; idle rotors once down)."""
    motor_test: tuple[int, float, float] | None
    """DO_MOTOR_TEST in progress: motor index, rotor speed (rad/s), until when (s)."""
    motor_faults: tuple[int, ...]
    """Injected motor failures, motor order: FAILURE_TYPE_OK, _OFF or _WRONG."""
    motor_failures: tuple[bool, ...]
    """The failure detector's failed motors (PX4's motor_failure_mask), motor order."""
    gps_ok: bool
    """The GPS has its fix (no injected failure)."""
    sensor_faults: tuple[tuple[int, int], ...]
    """Injected failures of the sensors of SENSOR_NAMES: (unit, OFF or STUCK), by unit."""
    actuator_set: tuple[float, ...]
    """DO_SET_ACTUATOR's six values (NaN: never set; flightstack/autopilot/actuators.py)."""
    activation: int
    """Counts the entries into a mode and the armings: a new value starts the mode's flight
    afresh (the stick modes forget what they held)."""
    navigation: NavigatorStatus
    """The navigator's part: mission, home, fence."""

    @property
    def in_mission(self) -> bool:
        """Flying AUTO.MISSION."""
        return self.mode == modes.MISSION


class Commander:
    """Arming, modes and failsafes of one vehicle (module docstring)."""

    def __init__(self, params: ParameterTable, navigator: Navigator, events: Events,
                 motors: int = 4) -> None:
        self.params = params
        self.navigator = navigator
        self.events = events
        self.motors = motors
        """The airframe's motors (the quad's four by default)."""
        self.detector = MotorFailureDetector(params, motors)
        """The failure detector's motor checks."""
        self._motor_failsafe = False
        """COM_ACT_FAIL_ACT has acted on the present motor failures."""
        self.mode = modes.LOITER
        self.armed = False
        self.armed_t = -math.inf
        self.flown_since_arming = False
        self.landed = True
        self.landed_since_t = math.inf
        self.offboard_kind = ""
        """The kind of the latest offboard signal (MOTORS, TRAJECTORY, ATTITUDE; '' none)."""
        self.offboard_has_position = False
        """The latest trajectory setpoint sets a position (lost with the GPS)."""
        self.last_offboard_t = -math.inf
        self.last_sticks_t = -math.inf
        self.motor_test: tuple[int, float, float] | None = None
        self.motor_faults = (FAILURE_TYPE_OK,) * motors
        self.gps_off = False
        self.sensor_faults: dict[int, int] = {}
        """Injected sensor failures: unit -> FAILURE_TYPE_OFF or _STUCK."""
        self.actuators = ActuatorSet()
        self.activation = 0
        self.status = self.publish()
        """The latest published ``VehicleStatus``."""

    def publish(self) -> VehicleStatus:
        """Publish the status as it is now (after a request, a failsafe, a step)."""
        nav = self.navigator
        mode = self.mode
        self.status = VehicleStatus(
            self.armed, mode, mode == modes.OFFBOARD and self.offboard_kind == MOTORS,
            self.landed, nav.landing(mode, self.landed), self.motor_test, self.motor_faults,
            self.detector.failed, not self.gps_off, tuple(sorted(self.sensor_faults.items())),
            tuple(self.actuators.values.tolist()), self.activation, nav.status)
        return self.status

    def stream_present(self, t_s: float) -> bool:
        """A valid offboard signal (of any kind) arrived within the last second."""
        return t_s - self.last_offboard_t <= STREAM_PRESENT_S

    def sticks_present(self, t_s: float) -> bool:
        """MANUAL_CONTROL arrived within COM_RC_LOSS_T."""
        return t_s - self.last_sticks_t <= self.params["COM_RC_LOSS_T"]

    # ---- offboard and stick input ------------------------------------------------------------

    def offboard_signal(self, t_s: float, kind: str, has_position: bool = False) -> bool:
        """A valid offboard signal of this kind arrived (PX4's ``offboard_control_mode``);
        True when its kind differs from the previous one (the status then changes)."""
        changed = kind != self.offboard_kind
        self.offboard_kind = kind
        self.offboard_has_position = has_position
        self.last_offboard_t = t_s
        return changed

    def sticks_seen(self, t_s: float) -> None:
        """A MANUAL_CONTROL sample arrived."""
        self.last_sticks_t = t_s

    # ---- requests from commands; each returns '' or the reason it was refused --------------

    def request_arm(self, arm: bool, force: bool, state: VehicleState) -> str:
        """MAV_CMD_COMPONENT_ARM_DISARM (the server lets go of a vehicle held in the air once
        it is armed)."""
        if arm == self.armed:
            return ""
        if not arm:
            if state.airborne and not force:
                return "Disarming denied: vehicle in the air"
            self.disarm("disarmed by command")
            return ""
        if state.crashed:
            return "Arming denied: crashed, reset the vehicle"
        if self.mode == modes.LAND:
            return "Arming denied: switch out of LAND first"
        if self.mode == modes.OFFBOARD and not self.stream_present(state.t_s):
            return "Arming denied: no offboard signal"
        if self.mode in modes.STICK_MODES and not self.sticks_present(state.t_s):
            return "Arming denied: no manual control input"
        if self.navigator.status.fence_breach and int(self.params["GF_ACTION"]) not in (
                fence.GF_NONE, fence.GF_WARNING):
            return "Arming denied: Emergency geofence breach"
        if self.mode == modes.MISSION:
            infeasible = self.navigator.mission_fence_breach()
            if infeasible:
                return f"Arming denied: {infeasible}"
        self.armed = True
        self.armed_t = state.t_s
        self.flown_since_arming = state.airborne
        self.landed_since_t = math.inf
        if self.mode == modes.LOITER:
            self.navigator.hold(state.x)
        if self.mode == modes.TAKEOFF:
            self.navigator.takeoff(state.x, self.params["MIS_TAKEOFF_ALT"])
        self.activation += 1
        self.events.say(mavlink.MAV_SEVERITY_INFO, "Armed")
        return ""

    def request_mode(self, mode: tuple[int, int], state: VehicleState) -> str:
        """DO_SET_MODE / SET_MODE to a PX4 (main, sub) mode."""
        name = modes.MODE_NAMES.get(mode)
        if name is None or mode == modes.ORBIT:
            hint = " (use DO_ORBIT)" if mode == modes.ORBIT else ""
            return f"Mode {name or mode} not supported{hint}"
        if mode == modes.MISSION and not self.navigator.status.mission_total:
            return "Switching to AUTO.MISSION denied: no mission uploaded"
        if mode == modes.OFFBOARD and not self.stream_present(state.t_s):
            return "Switching to OFFBOARD denied: no offboard signal"
        if mode in modes.STICK_MODES and not self.sticks_present(state.t_s):
            return f"Switching to {name} denied: no manual control input"
        if mode in POSITION_MODES and self.gps_off:
            return f"Switching to {name} denied: no position (GPS lost)"
        if mode == modes.TAKEOFF:
            return self.request_takeoff(self.params["MIS_TAKEOFF_ALT"], state)
        if mode == modes.RTL:
            return self.request_return(state)
        if mode == modes.MISSION:
            self._start_mission(state)
            return ""
        self._enter(mode, state.x)
        return ""

    def set_current_item(self, seq: int, state: VehicleState) -> str:
        """MISSION_SET_CURRENT / DO_SET_MISSION_CURRENT: the mission item to fly next."""
        reason = self.navigator.set_current(seq)
        if reason:
            return reason
        if self.mode == modes.MISSION:
            self._start_mission(state)
        self.navigator.announce_current(self.mode == modes.MISSION)
        return ""

    def start_mission(self, seq: float, state: VehicleState) -> str:
        """MAV_CMD_MISSION_START: AUTO.MISSION, from item ``seq`` when it is a positive
        number."""
        if math.isfinite(seq) and seq > 0:
            reason = self.set_current_item(int(seq), state)
            if reason:
                return reason
        return self.request_mode(modes.MISSION, state)

    def plan_changed(self, kind: int, items, x: np.ndarray) -> None:
        """A plan was uploaded or cleared: the navigator takes it (a fence with the position
        when flying); a new mission stops the one being flown (LOITER)."""
        self.navigator.replace_plan(kind, items, None if self.landed else x)
        if kind == MISSION:
            if self.mode == modes.MISSION:
                self.navigator.stop()
                self._enter(modes.LOITER, x)
            self.navigator.announce_current(self.mode == modes.MISSION)

    def _start_mission(self, state: VehicleState) -> None:
        """Fly the mission from its current item (climbing first when on the ground)."""
        self.navigator.start_mission(state.airborne)
        self._enter(modes.MISSION, state.x)
        self.navigator.announce_current(True)

    def request_takeoff(self, altitude_m: float, state: VehicleState) -> str:
        """MAV_CMD_NAV_TAKEOFF to an altitude above the ground. NaN, or one not above the
        ground (MAVProxy's ``takeoff 2`` asks for 2 m above sea level), takes MIS_TAKEOFF_ALT,
        saying so as PX4's takeoff does. PX4 also raises altitudes between the ground and
        MIS_TAKEOFF_ALT to it; this vehicle flies them as asked, which deploy's takeoff to a
        task's start altitude needs (its onboard link serves no PARAM_SET; docs/design.md
        §2)."""
        minimum = self.params["MIS_TAKEOFF_ALT"]
        if math.isfinite(altitude_m) and altitude_m <= TAKEOFF_GROUND_M:
            self.events.say(mavlink.MAV_SEVERITY_CRITICAL,
                            f"Using minimum takeoff altitude: {minimum:.2f} m")
            altitude_m = minimum
        if not math.isfinite(altitude_m):
            altitude_m = minimum
        refused = self.navigator.takeoff_refusal(altitude_m)
        if refused:
            return refused
        if self.gps_off:
            return "Takeoff denied: no position (GPS lost)"
        self.mode = modes.TAKEOFF
        self.navigator.takeoff(state.x, altitude_m)
        self.events.say(mavlink.MAV_SEVERITY_INFO, f"Takeoff to {altitude_m:.1f} m")
        return ""

    def request_land(self, state: VehicleState) -> str:
        """MAV_CMD_NAV_LAND at the current horizontal position."""
        self._enter(modes.LAND, state.x)
        return ""

    def request_return(self, state: VehicleState) -> str:
        """AUTO.RTL (MAV_CMD_NAV_RETURN_TO_LAUNCH): climb, fly home, descend and land. On the
        ground PX4 accepts it and stays landed (disarmed, or disarming as after a landing)."""
        if self.gps_off:
            return "Return denied: no position (GPS lost)"
        self.navigator.start_return(state.x, landed=not state.airborne)
        self._enter(modes.RTL, state.x)
        return ""

    def request_reposition(self, target_ned_m: np.ndarray, speed_m_s: float, yaw_rad: float,
                           state: VehicleState) -> str:
        """MAV_CMD_DO_REPOSITION: fly to a point and hold there (AUTO.LOITER), as PX4's goto.

        NaN components of the target keep the present ones; a NaN heading faces the target.
        """
        if not self.armed or not state.airborne:
            return "Reposition denied: not flying"
        if self.gps_off:
            return "Reposition denied: no position (GPS lost)"
        refused = self.navigator.goto(target_ned_m, speed_m_s, yaw_rad, state.x)
        if refused in (REPOSITION_OUTSIDE_FENCE, REPOSITION_OUTSIDE_CONT_FENCE):
            # PX4 accepts it and holds as it was
            self.events.say(mavlink.MAV_SEVERITY_CRITICAL, refused)
            if self.mode != modes.LOITER:
                self._enter(modes.LOITER, state.x)
            return ""
        if refused:
            return refused
        self._enter(modes.LOITER, state.x, keep_target=True)
        return ""

    def request_orbit(self, centre_ne_m: tuple[float, float], radius_m: float, speed_m_s: float,
                      down_m: float, state: VehicleState) -> str:
        """MAV_CMD_DO_ORBIT: circle a centre at a tangential speed (mode POSCTL/ORBIT)."""
        if not self.armed or not state.airborne:
            return "Orbit denied: not flying"
        if self.gps_off:
            return "Orbit denied: no position (GPS lost)"
        refused = self.navigator.start_orbit(centre_ne_m, radius_m, speed_m_s, down_m)
        if refused:
            return refused
        self._enter(modes.ORBIT, state.x)
        return ""

    def change_speed(self, speed_m_s: float) -> str:
        """MAV_CMD_DO_CHANGE_SPEED: the horizontal speed of goto and return (-2: default)."""
        return self.navigator.change_speed(speed_m_s, self.mode == modes.LOITER)

    def set_home(self, home_ned_m: np.ndarray, yaw_rad: float) -> str:
        """MAV_CMD_DO_SET_HOME to a local NED point."""
        self.navigator.set_home(home_ned_m, yaw_rad)
        return ""

    def inject_failure(self, unit: int, kind: int, instance: int) -> str:
        """MAV_CMD_INJECT_FAILURE (SYS_FAILURE_EN must be 1): FAILURE_TYPES's units and types,
        instance 0 meaning all; Unsupported for any other unit or type, as PX4 answers it."""
        if self.params["SYS_FAILURE_EN"] != 1:
            return "Failure injection disabled (set SYS_FAILURE_EN to 1)"
        if kind not in FAILURE_TYPES.get(unit, ()):
            raise Unsupported(f"Failure injection of type {kind} into unit {unit} not "
                              "supported")
        broken = kind != FAILURE_TYPE_OK
        severity = mavlink.MAV_SEVERITY_CRITICAL if broken else mavlink.MAV_SEVERITY_INFO
        if unit == FAILURE_UNIT_MOTOR:
            if not 0 <= instance <= self.motors:
                return f"Motor instance {instance} outside 0 (all) .. {self.motors}"
            self.motor_faults = tuple(kind if instance in (0, motor + 1) else fault
                                      for motor, fault in enumerate(self.motor_faults))
            what = f"motor {instance or 'all'}"
        elif not 0 <= instance <= 1:
            return f"Instance {instance} outside 0 (all) .. 1: the vehicle has one of each sensor"
        elif unit == FAILURE_UNIT_GPS:
            self.gps_off = broken
            what = "GPS"
        else:
            if broken:
                self.sensor_faults[unit] = kind
            else:
                self.sensor_faults.pop(unit, None)
            what = SENSOR_NAMES[unit]
        self.events.say(severity, f"Failure injected: {what} {FAILURE_STATES[kind]}")
        return ""

    def set_actuators(self, params: tuple[float, ...]) -> str:
        """DO_SET_ACTUATOR, as a command or a mission item: the actuator set's values."""
        return self.actuators.set(params)

    def request_motor_test(self, motor: int, throttle: float, duration_s: float,
                           state: VehicleState) -> str:
        """MAV_CMD_DO_MOTOR_TEST: spin one motor (1..N) at a throttle fraction for a while, only
        disarmed on the ground."""
        if self.armed or state.airborne:
            return "Motor test denied: disarm on the ground first"
        if not (1 <= motor <= self.motors and 0.0 <= throttle <= 1.0
                and 0.0 <= duration_s <= 30.0):
            return (f"Motor test needs motor 1..{self.motors}, throttle 0..100 % and a timeout "
                    "of 0..30 s")
        self.motor_test = (motor - 1, rotor_speed_from_command([throttle])[0],
                           state.t_s + duration_s)
        return ""

    def terminate(self) -> str:
        """MAV_CMD_DO_FLIGHTTERMINATION: motors off at once, in the air too."""
        self.armed = False
        self.events.say(mavlink.MAV_SEVERITY_EMERGENCY, "Flight termination: motors off")
        return ""

    # ---- per-step logic ----------------------------------------------------------------------

    def disarm(self, why: str) -> None:
        """Stop the motors."""
        if self.armed:
            self.armed = False
            self.events.say(mavlink.MAV_SEVERITY_INFO, f"Disarmed ({why})")

    def on_crash(self, reason: str) -> None:
        """The vehicle crashed: disarm and report (docs/design.md §2)."""
        self.armed = False
        self.events.say(mavlink.MAV_SEVERITY_EMERGENCY, f"CRASH: {reason}")

    def on_reset(self) -> None:
        """After an episode reset: disarmed, hold mode, fresh offboard stream, no failures."""
        self.armed = False
        self.mode = modes.LOITER
        self.last_offboard_t = -math.inf
        self.offboard_kind = ""
        self.offboard_has_position = False
        self.navigator.stop()
        self.motor_faults = (FAILURE_TYPE_OK,) * self.motors
        self.detector.reset()
        self._motor_failsafe = False
        self.gps_off = False
        self.sensor_faults = {}
        self.actuators.reset()
        self.motor_test = None
        self.landed = True
        self.landed_since_t = math.inf

    def check_failsafe(self, t_s: float, airframe: Callable[[], VehicleState]) -> bool:
        """Offboard loss -> LAND; stick loss -> RTL (LAND without GPS); GPS loss in a mode that
        needs a position -> LAND; a geofence breach -> GF_ACTION (docs/design.md §2). True when
        one acted (the status is then published again). ``airframe()`` is the vehicle's state,
        asked for only where a check needs it."""
        if self.mode == modes.OFFBOARD:
            if t_s - self.last_offboard_t > self.params["COM_OF_LOSS_T"]:
                self._enter(modes.LAND, airframe().x)
                self.events.say(mavlink.MAV_SEVERITY_WARNING,
                                "Failsafe: offboard control lost, landing")
                return True
            if self.gps_off and self.offboard_kind == TRAJECTORY and self.offboard_has_position:
                self._enter(modes.LAND, airframe().x)
                self.events.say(mavlink.MAV_SEVERITY_WARNING,
                                "Failsafe: no position (GPS lost), landing")
                return True
        if self.mode in modes.STICK_MODES and self.armed and not self.sticks_present(t_s):
            state = airframe()
            refused = self.request_return(state)
            if refused:
                self._enter(modes.LAND, state.x)
            self.events.say(mavlink.MAV_SEVERITY_WARNING, "Failsafe: manual control lost, "
                               f"{'landing' if refused else 'returning'}")
            return True
        if self.gps_off and self.mode in POSITION_MODES and self.armed:
            self._enter(modes.LAND, airframe().x)
            self.events.say(mavlink.MAV_SEVERITY_WARNING,
                            "Failsafe: no position (GPS lost), landing")
            return True
        if not self.navigator.fence_enabled():
            return False
        state = airframe()
        breach = self.navigator.check_fence(state.x)
        entered_margin = self.navigator.check_contingency(state.x)
        if not (self.armed and state.airborne):
            return False
        if not breach:
            return entered_margin and self._contingency_action(state)
        action = int(self.params["GF_ACTION"])
        severity = (mavlink.MAV_SEVERITY_CRITICAL if action != fence.GF_NONE
                    else mavlink.MAV_SEVERITY_WARNING)
        self.events.say(severity, f"Geofence breached: {breach}")
        if action == fence.GF_WARNING:  # PX4's failsafe framework: a warning, no action
            self.events.say(mavlink.MAV_SEVERITY_WARNING,
                            "Failsafe warning: Emergency geofence breach")
        elif action == fence.GF_TERMINATE:
            self.terminate()
        else:
            self._geofence_action(action, state)
        return True

    def _contingency_action(self, state: VehicleState) -> bool:
        """GF_CONT_ACTION for a vehicle that has come within GF_CONT_H_MARGIN of the emergency
        geofence: 1 a warning, 2 hold, 3 return (LAND where it is refused), 5 land."""
        action = int(self.params["GF_CONT_ACTION"])
        self.events.say(mavlink.MAV_SEVERITY_WARNING if action == fence.GF_WARNING
                        else mavlink.MAV_SEVERITY_CRITICAL, CONTINGENCY_BREACH)
        self._geofence_action(action, state)
        return True

    def _geofence_action(self, action: int, state: VehicleState) -> None:
        """What a geofence action (GF_ACTION's and GF_CONT_ACTION's values) flies: 2 hold,
        3 return (LAND where it is refused), 5 land; the others change no mode here."""
        if action == fence.GF_HOLD:
            self._enter(modes.LOITER, state.x)
        elif action == fence.GF_RETURN and self.request_return(state):
            self._enter(modes.LAND, state.x)
        elif action == fence.GF_LAND:
            self._enter(modes.LAND, state.x)

    def check_motors(self, t_s: float, escs: Callable[[], EscStatus],
                     airframe: Callable[[], VehicleState]) -> None:
        """The failure detector's motor checks on the step's ESC telemetry (``escs()``, read
        only where a check can find something: FD_ACT_EN on, a motor failure injected or one
        standing; flightstack/autopilot/failuredetector.py), each failure found said
        (critical); new failures get COM_ACT_FAIL_ACT's response, once until they clear
        (PX4's commander failsafe): 0 a warning, 1 hold (LOITER), 2 LAND, 3 RTL (LAND where a
        return is refused), 4 flight termination; on the ground a warning."""
        if not (self.params["FD_ACT_EN"] == 1 or any(self.motor_faults) or self._motor_failsafe
                or any(self.detector.failed)):
            return
        for text in self.detector.update(t_s, self.armed, escs()):
            self.events.say(mavlink.MAV_SEVERITY_CRITICAL, text)
        failed = any(self.detector.failed)
        if not failed or self._motor_failsafe:
            self._motor_failsafe = failed
            return
        self._motor_failsafe = True
        action = int(self.params["COM_ACT_FAIL_ACT"])
        state = airframe()
        if action == ACT_FAIL_TERMINATE:
            self.terminate()
            return
        if not state.airborne or action not in (ACT_FAIL_HOLD, ACT_FAIL_LAND, ACT_FAIL_RETURN):
            self.events.say(mavlink.MAV_SEVERITY_WARNING, "Failsafe: motor failure")
            return
        if action == ACT_FAIL_HOLD:
            self._enter(modes.LOITER, state.x)
            what = "holding"
        elif action == ACT_FAIL_RETURN and not self.request_return(state):
            what = "returning"
        else:
            self._enter(modes.LAND, state.x)
            what = "landing"
        self.events.say(mavlink.MAV_SEVERITY_WARNING, f"Failsafe: motor failure, {what}")

    def after_step(self, t_s: float, on_ground: bool,
                   airframe: Callable[[], VehicleState]) -> None:
        """Mode transitions at the end of a control step: takeoff done, mission progress,
        landed, auto-disarm (``airframe()`` as for ``check_failsafe``)."""
        self.landed = on_ground
        if self.motor_test is not None and (self.armed or t_s >= self.motor_test[2]):
            self.motor_test = None
        if self.armed and not on_ground:
            self.flown_since_arming = True
        if self.mode == modes.TAKEOFF and self.armed:
            x = airframe().x
            if self.navigator.takeoff_reached(x):
                self._enter(modes.LOITER, x, keep_target=True)
        if self.mode == modes.MISSION and self.armed:
            state = airframe()
            action = self.navigator.mission_progress(t_s, state.x, on_ground)
            if action == RETURN_TO_LAUNCH and self.request_return(state):
                self._enter(modes.LAND, state.x)
            elif action == HOLD:
                self._enter(modes.LOITER, state.x)
            elif action == DISARM:
                self.disarm("mission item")
            for params in self.navigator.take_actuator_items():
                reason = self.set_actuators(params)
                if reason:
                    self.events.say(mavlink.MAV_SEVERITY_WARNING, reason)
        if not (self.armed and on_ground) or (self.mode == modes.OFFBOARD
                                              and self.offboard_kind == MOTORS):
            self.landed_since_t = math.inf
            return
        if not self.flown_since_arming:
            wait = self.params["COM_DISARM_PRFLT"]
            if wait > 0 and t_s - self.armed_t >= wait:
                self.disarm("not taken off")
            return
        if self.landed_since_t == math.inf:
            self.landed_since_t = t_s
            self.events.say(mavlink.MAV_SEVERITY_INFO, "Landing detected")
        elif t_s - self.landed_since_t >= self.params["COM_DISARM_LAND"]:
            self.disarm("landed")

    def _enter(self, mode: tuple[int, int], x: np.ndarray, keep_target: bool = False) -> None:
        """Switch mode; the navigator sets LOITER's, LAND's and FOLLOW_TARGET's targets (LOITER
        holds where the vehicle is unless it keeps the navigator's target: a takeoff's or a
        goto's)."""
        if mode != self.mode:
            self.events.say(mavlink.MAV_SEVERITY_INFO, f"Mode {modes.MODE_NAMES[mode]}")
        self.mode = mode
        self.activation += 1
        if mode == modes.LOITER and not keep_target:
            self.navigator.hold(x)
        elif mode == modes.LAND:
            self.navigator.land(x)
            self.landed_since_t = math.inf
        elif mode == modes.FOLLOW_TARGET:
            self.navigator.start_follow(x)
