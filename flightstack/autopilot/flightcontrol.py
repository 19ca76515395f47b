"""The flight control: the rotor targets of every mode, for each 0.01 s slice of a control
period (docs/design.md §2), as PX4's flight tasks, position and attitude controllers and
control allocation together.

OFFBOARD takes one of three signals: motor commands (SET_ACTUATOR_CONTROL_TARGET, flown as they are:
the paper's path), trajectory setpoints (position, velocity, acceleration, heading) or attitude
setpoints, both flown by the built-in cascaded controller (flightstack/autopilot/cascade.py). Every
other mode is flown by that controller too, from the setpoint the mode makes: the navigator's (hold,
takeoff, land, return to launch, orbit, mission: flightstack/autopilot/navigator.py) or the sticks'
(flightstack/autopilot/manual.py). Which mode, armed or not, and what the step's crash check must
know come from the commander's ``VehicleStatus`` (flightstack/autopilot/commander.py).
"""

from __future__ import annotations

import logging
import math

import numpy as np

from flightstack.autopilot.cascade import AttitudeSetpoint, CascadedController, Gains, Setpoint
from flightstack.autopilot.commander import VehicleStatus
from flightstack.autopilot.manual import (
    CENTRED,
    StickFlight,
    Sticks,
    attitude_from_sticks,
    rates_from_sticks,
    waits_for_takeoff,
)
from flightstack.autopilot.navigator import Navigator, limits
from flightstack.autopilot.paramtable import ParameterTable
from flightstack.core import modes
from flightstack.core.codec import rotor_speed_from_command
from flightstack.core.layout import CONTROL_PERIOD_S
from flightstack.core.params import QuadrotorParams

log = logging.getLogger(__name__)

CONTROL_SLICES = 5
"""Built-in controller updates per 0.05 s control period (100 Hz)."""
SLICE_S = CONTROL_PERIOD_S / CONTROL_SLICES
"""Length of one built-in controller update."""
VEHICLE_GAINS = Gains(rate_integral=(0.2 / 0.15, 0.2 / 0.15, 0.1 / 0.2),
                      rate_integral_limit_rad_s=(0.3 / 0.15, 0.3 / 0.15, 0.3 / 0.2),
                      velocity_z_integral=2.0, update_s=SLICE_S)
"""The vehicle's own controller: the default gains with PX4's integrators at PX4's default
ratios to its proportional gains (MC_ROLLRATE_I / MC_ROLLRATE_P = 0.2 / 0.15, the same for
pitch, MC_YAWRATE_I / MC_YAWRATE_P = 0.1 / 0.2; MC_RR_INT_LIM, MC_PR_INT_LIM and
MC_YR_INT_LIM 0.3 over the same P), MPC_Z_VEL_I_ACC 2.0 beside MPC_Z_VEL_P_ACC 4.0, the
default ``velocity_z`` (no MC_YAW_TQ_CUTOFF: flightstack/autopilot/cascade.py)."""


class FlightControl:
    """The offboard signal and the sticks as they arrived, and the rotor targets of the mode
    the status says."""

    def __init__(self, nominal: QuadrotorParams, params: ParameterTable,
                 navigator: Navigator) -> None:
        self.params = params
        self.navigator = navigator
        self.controller = CascadedController(nominal, VEHICLE_GAINS)
        """The built-in controller, on the nominal model, with PX4's integrators."""
        self.min_speed_rad_s = nominal.min_speed_rad_s
        """Lower rotor limit while the motors run."""
        self.motors = nominal.rotor_count
        """The airframe's motors."""
        self.command_rad_s = np.zeros(self.motors)
        """The latest motor command as rotor speeds."""
        self.offboard_setpoint: Setpoint | AttitudeSetpoint | None = None
        """The latest trajectory or attitude setpoint."""
        self.sticks = CENTRED
        """The latest MANUAL_CONTROL sample."""
        self.sticks_t_s = -math.inf
        """When it arrived (simulated time)."""
        self.stick_flight = StickFlight()
        self.flown: Setpoint | AttitudeSetpoint | None = None
        """What the built-in controller flew in the latest slice (None: it flew none, the
        motors stopped, idle on the ground or commanded directly)."""
        self._activation = 0

    @property
    def position_target(self) -> Setpoint | None:
        """The position loop's setpoints of the latest slice
        (``CascadedController.position_target``: PX4's vehicle_local_position_setpoint), or
        None when the built-in controller flew no position-loop setpoint (PX4's position
        controller publishes none outside its modes)."""
        return self.controller.position_target if isinstance(self.flown, Setpoint) else None

    @property
    def trajectory_setpoint(self) -> Setpoint | None:
        """The setpoint the position loop was given in the latest slice (PX4's
        trajectory_setpoint: NaN where not set), or None when it flew none."""
        return self.flown if isinstance(self.flown, Setpoint) else None

    @property
    def attitude_target(self) -> AttitudeSetpoint | None:
        """The attitude and rate loops' setpoints of the latest slice
        (``CascadedController.attitude_target``), or None when the built-in controller did
        not fly it."""
        return None if self.flown is None else self.controller.attitude_target

    def motor_command(self, controls) -> None:
        """A motor command (normalized, clamped to [0, 1] here)."""
        self.command_rad_s = rotor_speed_from_command(controls)

    def offboard_target(self, setpoint: Setpoint | AttitudeSetpoint) -> None:
        """A trajectory or attitude setpoint for OFFBOARD."""
        self.offboard_setpoint = setpoint

    def manual_control(self, sticks: Sticks, t_s: float) -> None:
        """A MANUAL_CONTROL sample, arrived at ``t_s``."""
        self.sticks = sticks
        self.sticks_t_s = t_s

    def on_reset(self) -> None:
        """After an episode reset: no offboard signal kept, every motor allocated, the
        integrators empty."""
        self.command_rad_s = np.zeros(self.motors)
        self.offboard_setpoint = None
        self.flown = None
        self.controller.allocator.restore()
        self.controller.reset_integrators()

    def allocate(self, status: VehicleStatus) -> tuple[bool, ...]:
        """The control allocation takes the failure detector's failed motors under
        CA_FAILURE_MODE (flightstack/autopilot/allocation.py); the motors it has removed,
        which the step stops (logged, as PX4's allocator logs it)."""
        allocator = self.controller.allocator
        if any(status.motor_failures) or any(allocator.removed):
            said = allocator.update(self.params["CA_FAILURE_MODE"], status.motor_failures)
            if said:
                log.warning("%s", said)
        return allocator.removed

    def slice_targets(self, status: VehicleStatus, x: np.ndarray,
                      t_s: float) -> tuple[np.ndarray, float]:
        """Rotor speeds for the next 0.01 s slice of the step at ``t_s`` and the lower speed
        limit to apply."""
        if not status.armed:
            self.controller.reset_integrators()
        if not status.armed or status.flies_motors:
            return self.direct_targets(status)
        low = self.min_speed_rad_s
        self.controller.airborne = not status.landed
        self.controller.allocator.airmode = self.params["MC_AIRMODE"]
        if (status.landed and self.navigator.landing(status.mode, True)
                or waits_for_takeoff(status.mode, self.sticks, status.landed)):
            self.flown = None
            return np.full(self.motors, low), low
        target = self.flown = self._mode_target(status, x, t_s)
        if isinstance(target, Setpoint):
            return self.controller.rotor_speeds(x, target), low
        return self.controller.rotor_speeds_for_attitude(x, target), low

    def direct_targets(self, status: VehicleStatus) -> tuple[np.ndarray, float]:
        """Rotor speeds and their lower limit while no built-in controller flies (for a whole
        step, the state unread): disarmed, stopped or the motor under test; in motor-level
        OFFBOARD, the motor command."""
        self.flown = None
        if not status.armed:
            speeds = np.zeros(self.motors)
            if status.motor_test is not None:
                speeds[status.motor_test[0]] = status.motor_test[1]
            return speeds, 0.0
        return self.command_rad_s, self.min_speed_rad_s

    def _mode_target(self, status: VehicleStatus, x: np.ndarray,
                     t_s: float) -> Setpoint | AttitudeSetpoint:
        """What the built-in controller flies in the present mode: a position-loop setpoint
        or an attitude (or body-rate) setpoint."""
        if status.activation != self._activation:
            self._activation = status.activation
            self.stick_flight.reset()
        mode, params = status.mode, self.params
        if mode == modes.OFFBOARD:
            return self.offboard_setpoint
        if mode == modes.POSCTL:
            return self.stick_flight.position_mode(x, self.sticks, limits(params))
        if mode == modes.ALTCTL:
            return self.stick_flight.altitude_mode(x, self.sticks, limits(params))
        if mode in (modes.STABILIZED, modes.MANUAL):
            return attitude_from_sticks(x, self.sticks, math.radians(params["MPC_MAN_TILT_MAX"]),
                                        math.radians(params["MPC_MAN_Y_MAX"]))
        if mode == modes.ACRO:
            return rates_from_sticks(self.sticks, math.radians(params["MC_ACRO_R_MAX"]))
        if mode in (modes.RTL, modes.ORBIT, modes.MISSION):
            return self.navigator.flight_setpoint(x, limits(params))
        if mode == modes.FOLLOW_TARGET:
            held = t_s - self.sticks_t_s <= params["COM_RC_LOSS_T"]
            return self.navigator.follow_setpoint(x, self.sticks if held else None, t_s,
                                                  limits(params))
        return self.navigator.setpoint
