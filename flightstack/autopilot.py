"""Flight modes, arming, offboard motor commands and the offboard-loss failsafe (docs/design.md §2).

PX4's custom-mode encoding is used on the wire: custom_mode = main << 16 | sub << 24, with
OFFBOARD = main 6 and AUTO (main 4) sub-modes TAKEOFF 2, LOITER 3, LAND 6. The autopilot turns
the mode and the latest motor command into rotor targets for each 0.01 s slice of a control
period, and says when a ground contact is a landing.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from flightstack.controller import CascadedController, Setpoint
from flightstack.core.codec import rotor_speed_from_command
from flightstack.core.params import QuadrotorParams
from flightstack.core.quaternion import quat_to_euler
from flightstack.parameters import ParameterTable

log = logging.getLogger(__name__)

MAIN_AUTO = 4
MAIN_OFFBOARD = 6
SUB_TAKEOFF = 2
SUB_LOITER = 3
SUB_LAND = 6

MODE_NAMES = {
    (MAIN_AUTO, SUB_TAKEOFF): "AUTO.TAKEOFF",
    (MAIN_AUTO, SUB_LOITER): "AUTO.LOITER",
    (MAIN_AUTO, SUB_LAND): "AUTO.LAND",
    (MAIN_OFFBOARD, 0): "OFFBOARD",
}
"""The modes this vehicle flies, keyed by (main, sub)."""

STREAM_PRESENT_S = 1.0
"""OFFBOARD needs a valid motor command within this much simulated time (PX4's rule)."""
CONTROL_SLICES = 5
"""Built-in controller updates per 0.05 s control period (100 Hz)."""


def custom_mode(mode: tuple[int, int]) -> int:
    """PX4 custom_mode field of a (main, sub) mode."""
    return (mode[0] << 16) | (mode[1] << 24)


def mode_from_custom(custom: int) -> tuple[int, int]:
    """(main, sub) of a PX4 custom_mode."""
    return (custom >> 16) & 0xFF, (custom >> 24) & 0xFF


@dataclass
class Events:
    """Messages the autopilot wants the links to announce (STATUSTEXT severity, text)."""

    texts: list[tuple[int, str]] = field(default_factory=list)
    """Queued (severity, text) pairs."""

    def say(self, severity: int, text: str) -> None:
        """Queue a STATUSTEXT and log it."""
        self.texts.append((severity, text))
        log.info("%s", text)


class Autopilot:
    """Mode logic and rotor targets for one vehicle."""

    def __init__(self, nominal: QuadrotorParams, params: ParameterTable):
        self.nominal = nominal
        self.params = params
        self.controller = CascadedController(nominal)
        self.mode = (MAIN_AUTO, SUB_LOITER)
        self.armed = False
        self.events = Events()
        self.setpoint = Setpoint(np.zeros(3), 0.0)
        self.last_command_t = -math.inf
        self.command_rad_s = np.zeros(4)
        self.landed_since_t = math.inf
        self.landed = True

    @property
    def mode_name(self) -> str:
        """Human-readable mode."""
        return MODE_NAMES.get(self.mode, f"{self.mode}")

    def stream_present(self, t_s: float) -> bool:
        """A valid motor command arrived within the last second."""
        return t_s - self.last_command_t <= STREAM_PRESENT_S

    def motor_command(self, t_s: float, command) -> None:
        """A valid SET_ACTUATOR_CONTROL_TARGET (finite; clamped to [0, 1] here)."""
        self.command_rad_s = rotor_speed_from_command(command)
        self.last_command_t = t_s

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
        if self.mode == (MAIN_AUTO, SUB_LAND):
            return "Arming denied: switch out of LAND first"
        if self.mode[0] == MAIN_OFFBOARD and not self.stream_present(t_s):
            return "Arming denied: no offboard signal"
        self.armed = True
        self.landed_since_t = math.inf
        vehicle.release()
        if self.mode == (MAIN_AUTO, SUB_LOITER):
            self._hold_here(vehicle.x)
        if self.mode == (MAIN_AUTO, SUB_TAKEOFF):
            self._takeoff_setpoint(vehicle.x, self.params["MIS_TAKEOFF_ALT"])
        self.events.say(6, "Armed")
        return ""

    def request_mode(self, mode: tuple[int, int], t_s: float, vehicle) -> str:
        """DO_SET_MODE / SET_MODE to a PX4 (main, sub) mode."""
        if mode not in MODE_NAMES:
            return f"Mode {mode} not supported (use OFFBOARD, AUTO.TAKEOFF, LOITER or LAND)"
        if mode[0] == MAIN_OFFBOARD and not self.stream_present(t_s):
            return "Switching to OFFBOARD denied: no offboard signal"
        if mode == (MAIN_AUTO, SUB_TAKEOFF):
            return self.request_takeoff(self.params["MIS_TAKEOFF_ALT"], vehicle)
        self._enter(mode, vehicle.x)
        return ""

    def request_takeoff(self, altitude_m: float, vehicle) -> str:
        """MAV_CMD_NAV_TAKEOFF to an altitude above the ground (NaN: MIS_TAKEOFF_ALT)."""
        if not math.isfinite(altitude_m):
            altitude_m = self.params["MIS_TAKEOFF_ALT"]
        ceiling = vehicle.world.max_obstacle_height_m - 0.3
        if not 0.3 < altitude_m <= ceiling:
            return f"Takeoff altitude {altitude_m:.2f} m outside (0.3, {ceiling:.2f}] m"
        self.mode = (MAIN_AUTO, SUB_TAKEOFF)
        self._takeoff_setpoint(vehicle.x, altitude_m)
        self.events.say(6, f"Takeoff to {altitude_m:.1f} m")
        return ""

    def request_land(self, vehicle) -> str:
        """MAV_CMD_NAV_LAND at the current horizontal position."""
        self._enter((MAIN_AUTO, SUB_LAND), vehicle.x)
        return ""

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
        """After an episode reset: disarmed, hold mode, fresh offboard stream."""
        self.armed = False
        self.mode = (MAIN_AUTO, SUB_LOITER)
        self.last_command_t = -math.inf
        self.command_rad_s = np.zeros(4)
        self.landed = True
        self.landed_since_t = math.inf

    def check_failsafe(self, t_s: float, vehicle) -> None:
        """Offboard loss: no valid command for COM_OF_LOSS_T -> LAND (docs/design.md §2)."""
        if self.mode[0] != MAIN_OFFBOARD:
            return
        if t_s - self.last_command_t > self.params["COM_OF_LOSS_T"]:
            self._enter((MAIN_AUTO, SUB_LAND), vehicle.x)
            self.events.say(4, "Failsafe: offboard control lost, landing")

    def landing_allowed(self) -> bool:
        """Ground contact is a landing (not a crash) when disarmed or in LAND."""
        return not self.armed or self.mode == (MAIN_AUTO, SUB_LAND)

    def uses_builtin_controller(self) -> bool:
        """Armed in a mode the built-in controller flies (not OFFBOARD, not idle on ground)."""
        return self.armed and self.mode[0] != MAIN_OFFBOARD

    def slice_targets(self, x: np.ndarray) -> tuple[np.ndarray, float]:
        """Rotor speeds for the next 0.01 s slice and the lower speed limit to apply."""
        if not self.armed:
            return np.zeros(4), 0.0
        low = self.nominal.min_speed_rad_s
        if self.mode[0] == MAIN_OFFBOARD:
            return self.command_rad_s, low
        if self.mode == (MAIN_AUTO, SUB_LAND) and self.landed:
            return np.full(4, low), low
        return self.controller.rotor_speeds(x, self.setpoint), low

    def after_step(self, t_s: float, x: np.ndarray, on_ground: bool) -> None:
        """Mode transitions at the end of a control step: takeoff done, landed, auto-disarm."""
        self.landed = on_ground
        if self.mode == (MAIN_AUTO, SUB_TAKEOFF) and self.armed:
            if abs(x[2] - self.setpoint.p_ned_m[2]) < 0.15:
                target = self.setpoint
                self._enter((MAIN_AUTO, SUB_LOITER), x)
                self.setpoint = target
        if self.mode == (MAIN_AUTO, SUB_LAND) and self.armed and on_ground:
            if self.landed_since_t == math.inf:
                self.landed_since_t = t_s
                self.events.say(6, "Landing detected")
            elif t_s - self.landed_since_t >= self.params["COM_DISARM_LAND"]:
                self.disarm("landed")
        elif not on_ground:
            self.landed_since_t = math.inf

    def _enter(self, mode: tuple[int, int], x: np.ndarray) -> None:
        """Switch mode, setting the built-in controller's setpoint for it."""
        if mode != self.mode:
            self.events.say(6, f"Mode {MODE_NAMES[mode]}")
        self.mode = mode
        if mode == (MAIN_AUTO, SUB_LOITER):
            self._hold_here(x)
        elif mode == (MAIN_AUTO, SUB_LAND):
            self.setpoint = Setpoint(
                np.array([x[0], x[1], 5.0]), self._yaw(x), self.params["MPC_XY_VEL_MAX"],
                max_down_m_s=self.params["MPC_LAND_SPEED"],
            )
            self.landed_since_t = math.inf

    def _hold_here(self, x: np.ndarray) -> None:
        """Hold the current position and heading."""
        self.setpoint = Setpoint(x[0:3].copy(), self._yaw(x), self.params["MPC_XY_VEL_MAX"])

    def _takeoff_setpoint(self, x: np.ndarray, altitude_m: float) -> None:
        """Climb above the current position."""
        self.setpoint = Setpoint(
            np.array([x[0], x[1], -altitude_m]), self._yaw(x), self.params["MPC_XY_VEL_MAX"],
            max_up_m_s=self.params["MPC_TKO_SPEED"],
        )

    @staticmethod
    def _yaw(x: np.ndarray) -> float:
        """Heading of state x."""
        return float(quat_to_euler(x[6:10])[2])
