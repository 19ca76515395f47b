"""Flight modes, arming, failsafes and the rotor targets of every mode (docs/design.md §2).

The modes are PX4's (flightstack/core/modes.py). OFFBOARD takes one of three signals: motor commands
(SET_ACTUATOR_CONTROL_TARGET, flown as they are: the paper's path), trajectory setpoints
(position, velocity, acceleration, heading) or attitude setpoints, both flown by the built-in
cascaded controller. Every other mode is flown by that controller too, from a setpoint the mode
makes: hold, takeoff, land, return to launch, orbit, or the sticks of MANUAL_CONTROL. The
autopilot turns the mode into rotor targets for each 0.01 s slice of a control period, and says
when a ground contact is a landing.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from flightstack import fence
from flightstack.cascade import AttitudeSetpoint, CascadedController, Setpoint
from flightstack.core import messages, modes
from flightstack.core.codec import mavlink, rotor_speed_from_command
from flightstack.core.layout import STATE
from flightstack.core.params import QuadrotorParams
from flightstack.core.quaternion import quat_to_euler
from flightstack.manual import (
    CENTRED,
    StickFlight,
    Sticks,
    attitude_from_sticks,
    rates_from_sticks,
)
from flightstack.mission import FENCE, MISSION, RALLY, Plans
from flightstack.navigator import LAND as RETURN_LANDING
from flightstack.navigator import MissionFlight, Orbit, Return, legs_from_items
from flightstack.offboard import local_from_global
from flightstack.paramtable import ParameterTable

log = logging.getLogger(__name__)

STREAM_PRESENT_S = 1.0
"""OFFBOARD needs a valid offboard signal within this much simulated time (PX4's rule)."""
CONTROL_SLICES = 5
"""Built-in controller updates per 0.05 s control period (100 Hz)."""
TAKEOFF_REACHED_M = 0.15
"""Distance below the takeoff altitude at which TAKEOFF hands over to LOITER."""
CRASH_ALTITUDE_MARGIN_M = 0.3
"""Takeoff and return altitudes stay this far below a world's crash altitude."""
MOTORS, TRAJECTORY, ATTITUDE = "motors", "trajectory", "attitude"
"""The kinds of offboard signal."""
POSITION_MODES = frozenset((modes.TAKEOFF, modes.LOITER, modes.RTL, modes.ORBIT, modes.POSCTL,
                            modes.MISSION))
"""Modes that need a position estimate (GPS): lost, they fall back to LAND."""
FAILURE_UNIT_GPS = 4
"""MAVLink FAILURE_UNIT_SENSOR_GPS."""
FAILURE_UNIT_MOTOR = 101
"""MAVLink FAILURE_UNIT_SYSTEM_MOTOR."""
FAILURE_TYPE_OK = 0
"""MAVLink FAILURE_TYPE_OK: the unit works again."""
FAILURE_TYPE_OFF = 1
"""MAVLink FAILURE_TYPE_OFF: the unit stops."""


@dataclass
class Events:
    """What the autopilot wants the links to announce: STATUSTEXTs and other messages."""

    texts: list[tuple[int, str]] = field(default_factory=list)
    """Queued (severity, text) pairs."""
    messages: list = field(default_factory=list)
    """Queued pymavlink messages for both links (MISSION_ITEM_REACHED, MISSION_CURRENT)."""

    def say(self, severity: int, text: str) -> None:
        """Queue a STATUSTEXT and log it."""
        self.texts.append((severity, text))
        log.info("%s", text)


@dataclass
class Failures:
    """Injected failures (MAV_CMD_INJECT_FAILURE, enabled by SYS_FAILURE_EN)."""

    motors_off: np.ndarray = field(default_factory=lambda: np.zeros(4, dtype=bool))
    """Motors that produce no thrust, in motor order."""
    gps_off: bool = False
    """No GPS fix: position-dependent modes are lost."""


class Autopilot:
    """Mode logic and rotor targets for one vehicle."""

    def __init__(self, nominal: QuadrotorParams, params: ParameterTable,
                 origin: tuple[float, float, float]):
        self.nominal = nominal
        self.params = params
        self.origin = origin  # geodetic position of the local NED origin
        self.plans = Plans()
        self.fence_areas: tuple[fence.Area, ...] = ()
        self.fence_breach = ""  # why the vehicle is outside the fence ('' inside)
        self.mission_state = mavlink.MISSION_STATE_NO_MISSION
        self.controller = CascadedController(nominal)
        self.mode = modes.LOITER
        self.armed = False
        self.events = Events()
        self.setpoint = Setpoint(np.zeros(3), 0.0)  # the target of TAKEOFF, LOITER and LAND
        self.offboard_kind = ""
        self.offboard_setpoint: Setpoint | AttitudeSetpoint | None = None
        self.last_command_t = -math.inf
        self.command_rad_s = np.zeros(4)
        self.sticks = CENTRED
        self.last_sticks_t = -math.inf
        self.stick_flight = StickFlight()
        self.flight: Return | Orbit | MissionFlight | None = None  # RTL, ORBIT or MISSION
        self.home_ned_m = np.zeros(3)
        self.cruise_m_s = math.nan  # speed of goto and return (DO_CHANGE_SPEED; NaN: default)
        self.motor_test: tuple[int, float, float] | None = None  # motor, rad/s, until t
        self.failures = Failures()
        self.landed_since_t = math.inf
        self.landed = True
        self.armed_t = -math.inf
        self.flown_since_arming = False

    @property
    def mode_name(self) -> str:
        """Human-readable mode."""
        return modes.MODE_NAMES.get(self.mode, f"{self.mode}")

    def stream_present(self, t_s: float) -> bool:
        """A valid offboard signal (of any kind) arrived within the last second."""
        return t_s - self.last_command_t <= STREAM_PRESENT_S

    def sticks_present(self, t_s: float) -> bool:
        """MANUAL_CONTROL arrived within COM_RC_LOSS_T."""
        return t_s - self.last_sticks_t <= self.params["COM_RC_LOSS_T"]

    # ---- offboard and stick input ------------------------------------------------------------

    def motor_command(self, t_s: float, command) -> None:
        """A valid SET_ACTUATOR_CONTROL_TARGET (finite; clamped to [0, 1] here)."""
        self.command_rad_s = rotor_speed_from_command(command)
        self.offboard_kind = MOTORS
        self.last_command_t = t_s

    def offboard_target(self, t_s: float, target: Setpoint | AttitudeSetpoint) -> None:
        """A valid trajectory or attitude setpoint for OFFBOARD (docs/design.md §2)."""
        self.offboard_setpoint = target
        self.offboard_kind = TRAJECTORY if isinstance(target, Setpoint) else ATTITUDE
        self.last_command_t = t_s

    def manual_control(self, t_s: float, sticks: Sticks) -> None:
        """A MANUAL_CONTROL sample."""
        self.sticks = sticks
        self.last_sticks_t = t_s

    # ---- requests from commands; each returns '' or the reason it was refused --------------

    def request_arm(self, arm: bool, force: bool, t_s: float, vehicle) -> str:
        """MAV_CMD_COMPONENT_ARM_DISARM."""
        if arm == self.armed:
            return ""
        if not arm:
            if vehicle.airborne and not force:
                return "Disarming denied: vehicle in the air"
            self.disarm("disarmed by command")
            return ""
        if vehicle.crashed:
            return "Arming denied: crashed, reset the vehicle"
        if self.mode == modes.LAND:
            return "Arming denied: switch out of LAND first"
        if self.mode == modes.OFFBOARD and not self.stream_present(t_s):
            return "Arming denied: no offboard signal"
        if self.mode in modes.STICK_MODES and not self.sticks_present(t_s):
            return "Arming denied: no manual control input"
        self.armed = True
        self.armed_t = t_s
        self.flown_since_arming = vehicle.airborne
        self.landed_since_t = math.inf
        vehicle.release()
        if self.mode == modes.LOITER:
            self._hold_here(vehicle.x)
        if self.mode == modes.TAKEOFF:
            self._takeoff_setpoint(vehicle.x, self.params["MIS_TAKEOFF_ALT"])
        self.stick_flight.reset()
        self.events.say(6, "Armed")
        return ""

    def request_mode(self, mode: tuple[int, int], t_s: float, vehicle) -> str:
        """DO_SET_MODE / SET_MODE to a PX4 (main, sub) mode."""
        name = modes.MODE_NAMES.get(mode)
        if name is None or mode == modes.ORBIT:
            hint = " (use DO_ORBIT)" if mode == modes.ORBIT else ""
            return f"Mode {name or mode} not supported{hint}"
        if mode == modes.MISSION and not self.plans.items[MISSION]:
            return "Switching to AUTO.MISSION denied: no mission uploaded"
        if mode == modes.OFFBOARD and not self.stream_present(t_s):
            return "Switching to OFFBOARD denied: no offboard signal"
        if mode in modes.STICK_MODES and not self.sticks_present(t_s):
            return f"Switching to {name} denied: no manual control input"
        if mode in POSITION_MODES and self.failures.gps_off:
            return f"Switching to {name} denied: no position (GPS lost)"
        if mode == modes.TAKEOFF:
            return self.request_takeoff(self.params["MIS_TAKEOFF_ALT"], vehicle)
        if mode == modes.RTL:
            return self.request_return(vehicle)
        if mode == modes.MISSION:
            self._start_mission(vehicle)
            return ""
        self._enter(mode, vehicle.x)
        return ""

    def set_current_item(self, seq: int, vehicle) -> str:
        """MISSION_SET_CURRENT / DO_SET_MISSION_CURRENT: the mission item to fly next."""
        items = self.plans.items[MISSION]
        if not 0 <= seq < len(items):
            return f"Mission item {seq} does not exist ({len(items)} items)"
        self.plans.current = seq
        if self.mode == modes.MISSION:
            self._start_mission(vehicle)
        self._announce_current()
        return ""

    def plans_changed(self, kind: int, vehicle) -> None:
        """A plan was uploaded or cleared: re-read the fence; a new mission starts over."""
        if kind == FENCE:
            self.fence_areas = fence.areas_from_items(self.plans.items[FENCE], self.origin)
            self.fence_breach = ""
        elif kind == MISSION:
            self.mission_state = (mavlink.MISSION_STATE_NOT_STARTED if self.plans.items[MISSION]
                                  else mavlink.MISSION_STATE_NO_MISSION)
            if self.mode == modes.MISSION:
                self.flight = None
                self._enter(modes.LOITER, vehicle.x)
            self._announce_current()

    def _start_mission(self, vehicle) -> None:
        """Fly the mission from its current item (climbing first when on the ground)."""
        legs = legs_from_items(self.plans.items[MISSION], self.origin, self._home_amsl_m(),
                               self.params["NAV_ACC_RAD"])
        on_ground = not vehicle.airborne
        first = legs[self.plans.current] if self.plans.current < len(legs) else None
        self.flight = MissionFlight(
            legs, self.plans.current, self._cruise(), self.params["MIS_TAKEOFF_ALT"],
            climbing=on_ground and (first is None or first.command != mavlink.MAV_CMD_NAV_TAKEOFF))
        self.mission_state = mavlink.MISSION_STATE_ACTIVE
        self._enter(modes.MISSION, vehicle.x)
        self._announce_current()

    def _announce_current(self) -> None:
        """MISSION_CURRENT now (as well as at its stream rate)."""
        self.events.messages.append(self.mission_current())

    def mission_status(self) -> tuple[int, int, int, int]:
        """MISSION_CURRENT's values: the next item, the count, the mission's state and mode
        (1 while flying it, else 2)."""
        in_mission = 1 if self.mode == modes.MISSION else 2
        return self.plans.current, len(self.plans.items[MISSION]), self.mission_state, in_mission

    def mission_current(self):
        """MISSION_CURRENT of this moment (the message table's)."""
        seq, total, state, mode = self.mission_status()
        return messages.build("MISSION_CURRENT", messages.record(
            mission_seq=seq, mission_total=total, mission_state=state, mission_mode=mode))

    def _home_amsl_m(self) -> float:
        """Altitude of home above mean sea level."""
        return self.origin[2] - float(self.home_ned_m[2])

    def request_takeoff(self, altitude_m: float, vehicle) -> str:
        """MAV_CMD_NAV_TAKEOFF to an altitude above the ground (NaN: MIS_TAKEOFF_ALT)."""
        if not math.isfinite(altitude_m):
            altitude_m = self.params["MIS_TAKEOFF_ALT"]
        ceiling = vehicle.world.crash_altitude_m - CRASH_ALTITUDE_MARGIN_M
        if not 0.3 < altitude_m <= ceiling:
            return f"Takeoff altitude {altitude_m:.2f} m outside (0.3, {ceiling:.2f}] m"
        if self.failures.gps_off:
            return "Takeoff denied: no position (GPS lost)"
        self.mode = modes.TAKEOFF
        self._takeoff_setpoint(vehicle.x, altitude_m)
        self.events.say(6, f"Takeoff to {altitude_m:.1f} m")
        return ""

    def request_land(self, vehicle) -> str:
        """MAV_CMD_NAV_LAND at the current horizontal position."""
        self._enter(modes.LAND, vehicle.x)
        return ""

    def request_return(self, vehicle) -> str:
        """AUTO.RTL (MAV_CMD_NAV_RETURN_TO_LAUNCH): climb, fly home, descend and land."""
        if not self.armed or not vehicle.airborne:
            return "Return denied: not flying"
        if self.failures.gps_off:
            return "Return denied: no position (GPS lost)"
        x = vehicle.x
        home = self._return_point(x)
        altitude = float(home[2] - x[2])
        ceiling = float(home[2]) + vehicle.world.crash_altitude_m - CRASH_ALTITUDE_MARGIN_M
        wanted = max(altitude, self.params["RTL_RETURN_ALT"])
        target = min(wanted, max(altitude, ceiling))
        if target < wanted:
            self.events.say(5, f"Return altitude {target:.1f} m: the world's obstacles end "
                               "above it")
        self.flight = Return(home.copy(), target,
                             min(self.params["RTL_DESCEND_ALT"], target), self._cruise())
        self._enter(modes.RTL, x)
        return ""

    def _return_point(self, x: np.ndarray) -> np.ndarray:
        """Home, or the rally point nearest to the vehicle when one is nearer (on the ground)."""
        best = self.home_ned_m
        best_m = math.hypot(x[0] - best[0], x[1] - best[1])
        for item in self.plans.items[RALLY]:
            point = local_from_global((*item.lat_lon_deg, math.nan), item.frame, self.origin,
                                      self._home_amsl_m())
            point[2] = self.home_ned_m[2]
            distance = math.hypot(x[0] - point[0], x[1] - point[1])
            if distance < best_m:
                best, best_m = point, distance
        return best

    def request_reposition(self, target_ned_m: np.ndarray, speed_m_s: float, yaw_rad: float,
                           vehicle) -> str:
        """MAV_CMD_DO_REPOSITION: fly to a point and hold there (AUTO.LOITER), as PX4's goto.

        NaN components of the target keep the present ones; a NaN heading faces the target.
        """
        if not self.armed or not vehicle.airborne:
            return "Reposition denied: not flying"
        if self.failures.gps_off:
            return "Reposition denied: no position (GPS lost)"
        x = vehicle.x
        target = np.where(np.isnan(target_ned_m), x[STATE.p_ned], target_ned_m)
        ceiling = vehicle.world.crash_altitude_m - CRASH_ALTITUDE_MARGIN_M
        if -target[2] > ceiling:
            return f"Reposition altitude {-target[2]:.1f} m above the world's limit {ceiling:.1f} m"
        if math.isfinite(speed_m_s) and speed_m_s > 0:
            self.cruise_m_s = speed_m_s
        if not math.isfinite(yaw_rad):
            far = math.hypot(target[0] - x[0], target[1] - x[1]) > 1.0
            yaw_rad = math.atan2(target[1] - x[1], target[0] - x[0]) if far else self._yaw(x)
        self._enter(modes.LOITER, x)
        self.setpoint = Setpoint(target, yaw_rad, self._cruise(), self.params["MPC_Z_VEL_MAX_UP"],
                                 self.params["MPC_Z_VEL_MAX_DN"])
        return ""

    def request_orbit(self, centre_ne_m: tuple[float, float], radius_m: float, speed_m_s: float,
                      down_m: float, vehicle) -> str:
        """MAV_CMD_DO_ORBIT: circle a centre at a tangential speed (mode POSCTL/ORBIT)."""
        if not self.armed or not vehicle.airborne:
            return "Orbit denied: not flying"
        if self.failures.gps_off:
            return "Orbit denied: no position (GPS lost)"
        if not 1.0 <= abs(radius_m) <= 1000.0:
            return f"Orbit radius {radius_m:g} m outside [1, 1000] m"
        if not 0.0 < speed_m_s <= self.params["MPC_XY_VEL_MAX"]:
            return f"Orbit speed {speed_m_s:g} m/s outside (0, MPC_XY_VEL_MAX]"
        self.flight = Orbit(centre_ne_m, radius_m, speed_m_s, down_m)
        self._enter(modes.ORBIT, vehicle.x)
        return ""

    def change_speed(self, speed_m_s: float) -> str:
        """MAV_CMD_DO_CHANGE_SPEED: the horizontal speed of goto and return (-2: default)."""
        if speed_m_s == -2.0:
            self.cruise_m_s = math.nan
        elif speed_m_s == -1.0:
            return ""
        elif not 0.0 < speed_m_s <= self.params["MPC_XY_VEL_MAX"]:
            return f"Speed {speed_m_s:g} m/s outside (0, MPC_XY_VEL_MAX]"
        else:
            self.cruise_m_s = speed_m_s
        if self.mode == modes.LOITER:
            self.setpoint = Setpoint(self.setpoint.p_ned_m, self.setpoint.yaw_rad, self._cruise(),
                                     self.setpoint.max_up_m_s, self.setpoint.max_down_m_s)
        if isinstance(self.flight, Return):
            self.flight.cruise_m_s = self._cruise()
        return ""

    def inject_failure(self, unit: int, kind: int, instance: int) -> str:
        """MAV_CMD_INJECT_FAILURE for motors and GPS (SYS_FAILURE_EN must be 1)."""
        if self.params["SYS_FAILURE_EN"] != 1:
            return "Failure injection disabled (set SYS_FAILURE_EN to 1)"
        if kind not in (FAILURE_TYPE_OK, FAILURE_TYPE_OFF):
            return f"Failure type {kind} not supported (OK or OFF)"
        broken = kind == FAILURE_TYPE_OFF
        if unit == FAILURE_UNIT_MOTOR:
            if not 0 <= instance <= 4:
                return f"Motor instance {instance} outside 0 (all) .. 4"
            which = slice(None) if instance == 0 else slice(instance - 1, instance)
            self.failures.motors_off[which] = broken
            self.events.say(2 if broken else 6, f"Failure injected: motor {instance or 'all'} "
                                                f"{'off' if broken else 'ok'}")
        elif unit == FAILURE_UNIT_GPS:
            self.failures.gps_off = broken
            self.events.say(2 if broken else 6,
                            f"Failure injected: GPS {'off' if broken else 'ok'}")
        else:
            return f"Failure unit {unit} not supported (GPS 4 or motor 101)"
        return ""

    def request_motor_test(self, motor: int, throttle: float, duration_s: float, t_s: float,
                           vehicle) -> str:
        """MAV_CMD_DO_MOTOR_TEST: spin one motor (1..4) at a throttle fraction for a while, only
        disarmed on the ground."""
        if self.armed or vehicle.airborne:
            return "Motor test denied: disarm on the ground first"
        if not (1 <= motor <= 4 and 0.0 <= throttle <= 1.0 and 0.0 <= duration_s <= 30.0):
            return "Motor test needs motor 1..4, throttle 0..100 % and a timeout of 0..30 s"
        self.motor_test = (motor - 1, rotor_speed_from_command([throttle])[0], t_s + duration_s)
        return ""

    def terminate(self) -> None:
        """MAV_CMD_DO_FLIGHTTERMINATION: motors off at once, in the air too."""
        self.armed = False
        self.events.say(0, "Flight termination: motors off")

    # ---- per-step logic ----------------------------------------------------------------------

    def disarm(self, why: str) -> None:
        """Stop the motors."""
        if self.armed:
            self.armed = False
            self.events.say(6, f"Disarmed ({why})")

    def on_crash(self, reason: str) -> None:
        """The vehicle crashed: disarm and report (docs/design.md §2)."""
        self.armed = False
        self.events.say(0, f"CRASH: {reason}")

    def on_reset(self) -> None:
        """After an episode reset: disarmed, hold mode, fresh offboard stream, no failures."""
        self.armed = False
        self.mode = modes.LOITER
        self.last_command_t = -math.inf
        self.command_rad_s = np.zeros(4)
        self.offboard_kind = ""
        self.offboard_setpoint = None
        self.flight = None
        self.failures = Failures()
        self.motor_test = None
        self.landed = True
        self.landed_since_t = math.inf

    def check_failsafe(self, t_s: float, vehicle) -> None:
        """Offboard loss -> LAND; stick loss -> RTL (LAND without GPS); GPS loss in a mode that
        needs a position -> LAND (docs/design.md §2)."""
        if self.mode == modes.OFFBOARD:
            if t_s - self.last_command_t > self.params["COM_OF_LOSS_T"]:
                self._enter(modes.LAND, vehicle.x)
                self.events.say(4, "Failsafe: offboard control lost, landing")
                return
            if (self.failures.gps_off and self.offboard_kind == TRAJECTORY
                    and not np.all(np.isnan(self.offboard_setpoint.p_ned_m))):
                self._enter(modes.LAND, vehicle.x)
                self.events.say(4, "Failsafe: no position (GPS lost), landing")
                return
        if self.mode in modes.STICK_MODES and self.armed and not self.sticks_present(t_s):
            refused = self.request_return(vehicle)
            if refused:
                self._enter(modes.LAND, vehicle.x)
            self.events.say(4, "Failsafe: manual control lost, "
                               f"{'landing' if refused else 'returning'}")
            return
        if self.failures.gps_off and self.mode in POSITION_MODES and self.armed:
            self._enter(modes.LAND, vehicle.x)
            self.events.say(4, "Failsafe: no position (GPS lost), landing")
            return
        self._check_fence(vehicle)

    def _check_fence(self, vehicle) -> None:
        """On entering a breach of the geofence, act as GF_ACTION says (once per breach)."""
        p = self.params
        if not (self.fence_areas or p["GF_MAX_HOR_DIST"] > 0 or p["GF_MAX_VER_DIST"] > 0):
            return
        x = vehicle.x
        breach = fence.breached(self.fence_areas, x[STATE.p_ned], self.home_ned_m,
                                p["GF_MAX_HOR_DIST"], p["GF_MAX_VER_DIST"])
        was_inside, self.fence_breach = not self.fence_breach, breach
        if not (breach and was_inside and self.armed and vehicle.airborne):
            return
        action = int(p["GF_ACTION"])
        self.events.say(2 if action != fence.GF_NONE else 4, f"Geofence breached: {breach}")
        if action == fence.GF_HOLD:
            self._enter(modes.LOITER, x)
        elif action == fence.GF_RETURN and self.request_return(vehicle):
            self._enter(modes.LAND, x)
        elif action == fence.GF_LAND:
            self._enter(modes.LAND, x)
        elif action == fence.GF_TERMINATE:
            self.terminate()

    def landing_allowed(self) -> bool:
        """Ground contact is a landing unless the motors are flown directly (motor-level
        OFFBOARD, the paper's flights: there the ground is a crash, docs/design.md §2)."""
        return not (self.armed and self.flies_motors())

    def flies_motors(self) -> bool:
        """OFFBOARD on motor commands: the rotor targets are the command itself."""
        return self.mode == modes.OFFBOARD and self.offboard_kind == MOTORS

    def uses_builtin_controller(self) -> bool:
        """Armed in a mode the built-in controller flies (all but motor-level OFFBOARD)."""
        return self.armed and not self.flies_motors()

    def slice_targets(self, x: np.ndarray) -> tuple[np.ndarray, float]:
        """Rotor speeds for the next 0.01 s slice and the lower speed limit to apply."""
        if not self.armed:
            speeds = np.zeros(4)
            if self.motor_test is not None:
                speeds[self.motor_test[0]] = self.motor_test[1]
            return speeds, 0.0
        low = self.nominal.min_speed_rad_s
        if self.flies_motors():
            return self.command_rad_s, low
        if self.landed and self.landing():
            return np.full(4, low), low
        return self._builtin_speeds(x), low

    def _builtin_speeds(self, x: np.ndarray) -> np.ndarray:
        """The built-in controller's rotor speeds for the present mode."""
        mode, controller = self.mode, self.controller
        if mode == modes.OFFBOARD:
            target = self.offboard_setpoint
            if isinstance(target, Setpoint):
                return controller.rotor_speeds(x, target)
            return controller.rotor_speeds_for_attitude(x, target)
        if mode == modes.POSCTL:
            return controller.rotor_speeds(x, self.stick_flight.position_mode(
                x, self.sticks, self.limits()))
        if mode == modes.ALTCTL:
            return controller.rotor_speeds(x, self.stick_flight.altitude_mode(
                x, self.sticks, self.limits()))
        if mode in (modes.STABILIZED, modes.MANUAL):
            return controller.rotor_speeds_for_attitude(x, attitude_from_sticks(
                x, self.sticks, math.radians(self.params["MPC_MAN_TILT_MAX"]),
                math.radians(self.params["MPC_MAN_Y_MAX"])))
        if mode == modes.ACRO:
            return controller.rotor_speeds_for_attitude(x, rates_from_sticks(
                self.sticks, math.radians(self.params["MC_ACRO_R_MAX"])))
        if mode in (modes.RTL, modes.ORBIT, modes.MISSION):
            return controller.rotor_speeds(x, self.flight.setpoint(x, self.limits()))
        return controller.rotor_speeds(x, self.setpoint)

    def rotor_failures(self) -> np.ndarray:
        """Motors that produce no thrust (injected failures), in motor order."""
        return self.failures.motors_off

    def after_step(self, t_s: float, vehicle, on_ground: bool) -> None:
        """Mode transitions at the end of a control step: takeoff done, mission progress,
        landed, auto-disarm."""
        x = vehicle.x
        self.landed = on_ground
        if self.motor_test is not None and (self.armed or t_s >= self.motor_test[2]):
            self.motor_test = None
        if self.armed and not on_ground:
            self.flown_since_arming = True
        if self.mode == modes.TAKEOFF and self.armed:
            if abs(x[2] - self.setpoint.p_ned_m[2]) < TAKEOFF_REACHED_M:
                target = self.setpoint
                self._enter(modes.LOITER, x)
                self.setpoint = target
        if self.mode == modes.MISSION and self.armed and isinstance(self.flight, MissionFlight):
            self._mission_progress(t_s, vehicle, on_ground)
        if not (self.armed and on_ground) or self.flies_motors():
            self.landed_since_t = math.inf
            return
        if not self.flown_since_arming:
            wait = self.params["COM_DISARM_PRFLT"]
            if wait > 0 and t_s - self.armed_t >= wait:
                self.disarm("not taken off")
            return
        if self.landed_since_t == math.inf:
            self.landed_since_t = t_s
            self.events.say(6, "Landing detected")
        elif t_s - self.landed_since_t >= self.params["COM_DISARM_LAND"]:
            self.disarm("landed")

    def _mission_progress(self, t_s: float, vehicle, on_ground: bool) -> None:
        """Report reached items, and act on a return item or the mission's end."""
        x = vehicle.x
        for event, seq in self.flight.update(t_s, x, on_ground):
            if event == "reached":
                self.events.messages.append(mavlink.MAVLink_mission_item_reached_message(seq))
                self.plans.current = min(seq + 1, len(self.plans.items[MISSION]) - 1)
                self._announce_current()
            elif event == "return":
                self.plans.current = seq
                self.mission_state = mavlink.MISSION_STATE_COMPLETE
                self._announce_current()
                if self.request_return(vehicle):
                    self._enter(modes.LAND, x)
            elif event == "done":
                self.mission_state = mavlink.MISSION_STATE_COMPLETE
                self.events.say(6, "Mission finished")
                self._announce_current()
                if not on_ground:
                    self._enter(modes.LOITER, x)

    def _returning_to_ground(self) -> bool:
        """RTL in its landing phase."""
        return (self.mode == modes.RTL and isinstance(self.flight, Return)
                and self.flight.phase == RETURN_LANDING)

    def landing(self) -> bool:
        """Descending to land: LAND, RTL's landing phase or a mission's landing (or its end on
        the ground): EXTENDED_SYS_STATE LANDING, and idle rotors once down."""
        if self.mode == modes.MISSION and isinstance(self.flight, MissionFlight):
            return self.flight.landing or (self.flight.leg is None and self.landed)
        return self.mode == modes.LAND or self._returning_to_ground()

    def _enter(self, mode: tuple[int, int], x: np.ndarray) -> None:
        """Switch mode, setting the built-in controller's setpoint for it."""
        if mode != self.mode:
            self.events.say(6, f"Mode {modes.MODE_NAMES[mode]}")
        self.mode = mode
        if mode in modes.STICK_MODES:
            self.stick_flight.reset()
        if mode == modes.LOITER:
            self._hold_here(x)
        elif mode == modes.LAND:
            self.setpoint = Setpoint(
                np.array([x[0], x[1], 5.0]), self._yaw(x), self.params["MPC_XY_VEL_MAX"],
                max_down_m_s=self.params["MPC_LAND_SPEED"],
            )
            self.landed_since_t = math.inf

    def _hold_here(self, x: np.ndarray) -> None:
        """Hold the current position and heading."""
        self.setpoint = Setpoint(x[STATE.p_ned].copy(), self._yaw(x), self.params["MPC_XY_VEL_MAX"])

    def _takeoff_setpoint(self, x: np.ndarray, altitude_m: float) -> None:
        """Climb above the current position."""
        self.setpoint = Setpoint(
            np.array([x[0], x[1], -altitude_m]), self._yaw(x), self.params["MPC_XY_VEL_MAX"],
            max_up_m_s=self.params["MPC_TKO_SPEED"],
        )

    def _cruise(self) -> float:
        """Horizontal speed of goto and return."""
        return self.cruise_m_s if math.isfinite(self.cruise_m_s) else self.params["MPC_XY_CRUISE"]

    def limits(self) -> dict[str, float]:
        """The speed, tilt and rate limits of the position and stick modes (PX4 parameters)."""
        params = self.params
        return {"max_xy_m_s": params["MPC_XY_VEL_MAX"], "max_up_m_s": params["MPC_Z_VEL_MAX_UP"],
                "max_down_m_s": params["MPC_Z_VEL_MAX_DN"],
                "land_m_s": params["MPC_LAND_SPEED"], "manual_m_s": params["MPC_VEL_MANUAL"],
                "tilt_rad": math.radians(params["MPC_MAN_TILT_MAX"]),
                "yaw_rate_rad_s": math.radians(params["MPC_MAN_Y_MAX"])}

    @staticmethod
    def _yaw(x: np.ndarray) -> float:
        """Heading of state x."""
        return float(quat_to_euler(x[STATE.q_wxyz])[2])
