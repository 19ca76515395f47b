"""One simulated vehicle in its world: physics, sensors and simulated time, without links,
commander or flight control.

Both the SITL vehicle process (``SitlServer.tick``) and the in-process evaluator
(``training/inprocess.py``) step this one class: the same reset checks, rotor targets,
integration and sensor sampling, so a policy flown in process meets the plant it meets over
MAVLink (tests/unit/test_simulation.py checks them step for step).
"""

from __future__ import annotations

import numpy as np

from flightstack.core import codec
from flightstack.core.geometry import signed_distance
from flightstack.core.layout import CONTROL_PERIOD_S
from flightstack.core.params import QuadrotorParams
from flightstack.core.world import World
from flightstack.sim.airframe import StepResult, Vehicle
from flightstack.sim.sensors import SensorFrame, Sensors

CONTROL_PERIOD_NS = codec.time_nsec(CONTROL_PERIOD_S)
"""One control step in nanoseconds."""
DEFAULT_HOME = (47.397742, 8.545594, 488.0)
"""PX4 SITL's default home (Zurich): latitude, longitude (deg), altitude AMSL (m)."""
RESET_MIN_CLEARANCE_M = 0.35
"""Least clearance of a reset position from any obstacle."""
RESET_SEARCH_RADIUS_M = 2.0
"""Radius around a reset position within which obstacles are checked."""


def reset_refusal(world: World, p_ned_m: np.ndarray) -> str:
    """'' when the vehicle may be placed at p_ned_m, else why not (docs/design.md §2 reset)."""
    if p_ned_m[2] > 0:
        return f"Reset below the ground (down {p_ned_m[2]:.2f} m > 0)"
    cylinders, walls = world.obstacles_near(p_ned_m[0], p_ned_m[1], RESET_SEARCH_RADIUS_M)
    clearance = signed_distance(p_ned_m, cylinders, walls, world.ceiling_m, False)
    if clearance < RESET_MIN_CLEARANCE_M:
        return f"Reset inside or touching an obstacle (clearance {clearance:.2f} m)"
    return ""


class Simulation:
    """The vehicle's physics and sensors and the simulated clock of one flight."""

    def __init__(self, params: QuadrotorParams, world: World, sensors: Sensors) -> None:
        self.world = world
        self.vehicle = Vehicle(params, world)
        self.sensors = sensors
        self.t_s = 0.0
        """Simulated time: ``t_ns`` in seconds."""
        self.t_ns = 0
        """Simulated time in whole nanoseconds, the clock itself (stamps stay exact)."""
        self.targets = np.zeros(params.rotor_count)
        """The rotor targets of the latest step (zero while stopped)."""
        self.commanded = np.zeros(params.rotor_count)
        """The latest rotor targets before a failed motor's were taken out: what the output
        stage commands, a motor failed unseen included."""
        self.frame: SensorFrame | None = None
        """The sensor frame of the present state."""

    def place(self, p_ned_m, yaw_rad: float, v_ned_m_s=(0.0, 0.0, 0.0),
              rng: np.random.Generator | None = None) -> str:
        """Reset the vehicle there (held in the air, or resting on the ground) and sample the
        frame with the rotors' targets at zero; '' or why the place is refused. With ``rng``
        the sensors draw from it from now on (a fresh noise sequence for the episode)."""
        p_ned_m = np.asarray(p_ned_m, dtype=np.float64)
        refused = reset_refusal(self.world, p_ned_m)
        if refused:
            return refused
        self.vehicle.reset(p_ned_m, yaw_rad, v_ned_m_s)
        if rng is not None:
            self.sensors.rng = rng
        self.targets = np.zeros(self.vehicle.params.rotor_count)
        self.commanded = np.zeros(self.vehicle.params.rotor_count)
        self.sample()
        return ""

    def rotor_targets(self, rotor_speed_rad_s, low_rad_s: float,
                      failed: tuple[bool, ...] | None = None) -> np.ndarray:
        """The true rotors' targets for commanded speeds (bias and limits of the true vehicle,
        ``low_rad_s`` the lower limit); a failed motor (True in ``failed``, motor order) gives
        none."""
        targets = self.vehicle.targets(rotor_speed_rad_s, low_rad_s)
        self.commanded = targets
        if failed is not None and any(failed):
            targets = targets.copy()
            targets[np.array(failed)] = 0.0
        return targets

    def step(self, targets: np.ndarray, landing_allowed: bool, dt: float = CONTROL_PERIOD_S,
             checks: int | None = None) -> StepResult:
        """Integrate dt under the rotor targets (the vehicle's own contact checks)."""
        self.targets = targets
        if checks is None:
            return self.vehicle.step(targets, landing_allowed, dt)
        return self.vehicle.step(targets, landing_allowed, dt, checks=checks)

    def motor_step(self, rotor_speed_rad_s, low_rad_s: float, landing_allowed: bool,
                   failed: tuple[bool, ...] | None = None) -> StepResult:
        """One control period under commanded rotor speeds, held for the period (the paper's
        motor-level OFFBOARD step); the clock advances, the frame is not yet sampled."""
        result = self.step(self.rotor_targets(rotor_speed_rad_s, low_rad_s, failed),
                           landing_allowed)
        self.advance_clock()
        return result

    def advance_clock(self, nanoseconds: int = CONTROL_PERIOD_NS) -> None:
        """That much later: one control period, or a built-in controller's slice of one.
        Counting integer nanoseconds gives the double nearest the exact time, as rounding the
        sum of seconds to 9 digits would, without the decimal rounding's cost."""
        self.t_ns += nanoseconds
        self.t_s = codec.seconds_from_nsec(self.t_ns)

    def sample(self) -> None:
        """Read the sensors at the present state, contact on."""
        v = self.vehicle
        self.frame = self.sensors.sample(self.t_s, v.s, self.targets, v.packed, self.world,
                                         True, not v.quad)
