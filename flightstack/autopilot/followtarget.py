"""AUTO.FOLLOW_TARGET: follow a moving target from a set distance, angle and height, as PX4's
follow-me flight task (src/modules/flight_mode_manager/tasks/AutoFollowTarget).

A ground station streams the target's position (and, if it has one, its velocity) as FOLLOW_TARGET
(``TargetFix``). ``TargetEstimator`` smooths the fixes into a position and velocity, as PX4's
TargetEstimator does, with the responsiveness FLW_TGT_RS (0: follow each fix, 1: barely move); it
needs a position to start from, so velocities alone never move the vehicle, and a target silent for
``STALE_S`` is lost. ``FollowFlight`` then puts the vehicle FLW_TGT_DST from the target at the
angle FLW_TGT_FA from the target's course (0 in front, 180 behind, positive clockwise seen from
above), FLW_TGT_HT above home (FLW_TGT_ALT_M 0 and 1; 2: above the target), facing the target. It
moves around the target no faster than FLW_TGT_MAX_VEL, and only once it is near its height.
Lower than ``MIN_SAFETY_HEIGHT_M`` above home it stops moving sideways and climbs slowly (PX4's
emergency ascent), so a target whose altitude puts the place at the ground (FLW_TGT_ALT_M 2) keeps
the vehicle just above it. Held sticks adjust the flight as PX4's do: throttle the height, pitch
the distance, roll the angle. Without a target it holds where it is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from flightstack.autopilot.cascade import Setpoint
from flightstack.autopilot.manual import DEADZONE, Sticks
from flightstack.autopilot.paramtable import ParameterTable
from flightstack.core.layout import STATE
from flightstack.core.quaternion import quat_to_euler

STALE_S = 3.0
"""A target not heard from for this long is lost (PX4's GNSS_MESSAGE_STALE_TIMEOUT_MS)."""
COURSE_MIN_M_S = 0.5
"""Target speed below which its course is kept, not re-read from its velocity."""
ALTITUDE_ACCEPTANCE_M = 3.0
"""The vehicle moves to its place around the target only within this of its height (PX4's
ALT_ACCEPTANCE_THRESHOLD): it reaches the height first."""
FACE_TARGET_MIN_M = 1.0
"""Nearer than this to the target, the heading is kept rather than turned to face it."""
HEIGHT_ADJUST_M_S = 1.5
"""Follow-height change at full throttle deflection (FlightTaskAutoFollowTarget.hpp)."""
DISTANCE_ADJUST_M_S = 2.0
"""Follow-distance change at full pitch deflection."""
ANGLE_ADJUST_RAD_S = 1.5
"""Follow-angle change at full roll deflection (also held to FLW_TGT_MAX_VEL / distance)."""
DISTANCE_ADJUST_WITHIN_M = 1.0
"""The distance setting grows or shrinks only while the vehicle is this near it."""
MIN_HEIGHT_M = 1.0
"""Lowest follow height the sticks can set."""
MIN_DISTANCE_M = 1.0
"""Shortest follow distance the sticks can set (FLW_TGT_DST's minimum)."""
ALTITUDE_MODE_TARGET = 2
"""FLW_TGT_ALT_M: the height is above the target's altitude (0 and 1: above home)."""
MIN_SAFETY_HEIGHT_M = 1.0
"""Height above home below which the flight only climbs (FlightTaskAutoFollowTarget.hpp's
MINIMUM_SAFETY_ALTITUDE; PX4 measures it to home without a distance sensor, as here)."""
EMERGENCY_ASCENT_M_S = 0.2
"""Climb rate of that ascent (EMERGENCY_ASCENT_SPEED)."""


class TargetFix(NamedTuple):
    """One FOLLOW_TARGET, decoded: where the target is and how it moves."""

    t_s: float
    """Simulated time it arrived."""
    lat_lon_alt: tuple[float, float, float]
    """Latitude, longitude (deg) and altitude above mean sea level (m); NaN: no valid
    position."""
    v_ned_m_s: np.ndarray
    """Target velocity, local NED (all NaN: none)."""


@dataclass
class TargetEstimator:
    """The target's position and velocity from its fixes: an alpha-beta filter per axis whose
    gain is 1 - FLW_TGT_RS."""

    p_ned_m: np.ndarray = field(default_factory=lambda: np.full(3, math.nan))
    """Estimated position at ``t_s``."""
    v_ned_m_s: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """Estimated velocity."""
    t_s: float = -math.inf
    """Time of the last fix."""

    def fuse(self, fix: TargetFix, p_ned_m: np.ndarray, responsiveness: float) -> None:
        """Take one fix, its position as local NED ``p_ned_m``; velocities alone count only
        once a position is known."""
        gain = 1.0 - min(max(responsiveness, 0.0), 1.0)
        has_position = bool(np.all(np.isfinite(p_ned_m)))
        has_velocity = bool(np.all(np.isfinite(fix.v_ned_m_s)))
        if self.stale(fix.t_s):
            if not has_position:
                return
            self.p_ned_m = p_ned_m.copy()
            self.v_ned_m_s = fix.v_ned_m_s.copy() if has_velocity else np.zeros(3)
            self.t_s = fix.t_s
            return
        dt = fix.t_s - self.t_s
        predicted = self.p_ned_m + self.v_ned_m_s * dt
        if has_position:
            residual = p_ned_m - predicted
            self.p_ned_m = predicted + gain * residual
            if not has_velocity and dt > 0:
                beta = gain * gain / (2.0 - gain)
                self.v_ned_m_s = self.v_ned_m_s + beta * residual / dt
        else:
            self.p_ned_m = predicted
        if has_velocity:
            self.v_ned_m_s = self.v_ned_m_s + gain * (fix.v_ned_m_s - self.v_ned_m_s)
        self.t_s = fix.t_s

    def stale(self, t_s: float) -> bool:
        """No position for the target, or none for ``STALE_S`` (or one from before a reset
        turned the clock back)."""
        return not 0.0 <= t_s - self.t_s <= STALE_S or not np.all(np.isfinite(self.p_ned_m))

    def predict(self, t_s: float) -> tuple[np.ndarray, np.ndarray] | None:
        """Position and velocity at ``t_s``; None when the target is lost."""
        if self.stale(t_s):
            return None
        return self.p_ned_m + self.v_ned_m_s * (t_s - self.t_s), self.v_ned_m_s


@dataclass
class FollowFlight:
    """One AUTO.FOLLOW_TARGET flight (module docstring)."""

    hold_ned_m: np.ndarray
    """Where the vehicle waits while it has no target."""
    yaw_rad: float
    """Heading while the target is too near to face."""
    height_offset_m: float = 0.0
    """What the sticks have added to FLW_TGT_HT."""
    distance_offset_m: float = 0.0
    """What the sticks have added to FLW_TGT_DST."""
    angle_offset_rad: float = 0.0
    """What the sticks have added to FLW_TGT_FA."""
    course_rad: float = 0.0
    """The target's course, as last read from a velocity fast enough."""
    orbit_rad: float = math.nan
    """Present bearing of the vehicle's place from the target (NaN: not placed yet)."""
    t_s: float = math.nan
    """Time of the previous setpoint."""

    def setpoint(self, x: np.ndarray, target: tuple[np.ndarray, np.ndarray] | None,
                 params: ParameterTable, home_down_m: float, sticks: Sticks | None,
                 t_s: float, limits: dict[str, float]) -> Setpoint:
        """The position-loop target at ``t_s`` for the target's estimate (None: lost) and
        the sticks held (None: no stick input)."""
        dt = 0.0 if math.isnan(self.t_s) else max(t_s - self.t_s, 0.0)
        self.t_s = t_s
        speeds = (limits["max_xy_m_s"], limits["max_up_m_s"], limits["max_down_m_s"])
        if target is None:
            return Setpoint(self.hold_ned_m.copy(), self.yaw_rad, *speeds)
        p, v = target
        if sticks is not None:
            self._adjust(sticks, x, p, params, dt)
        height = max(params["FLW_TGT_HT"] + self.height_offset_m, MIN_HEIGHT_M)
        distance = max(params["FLW_TGT_DST"] + self.distance_offset_m, MIN_DISTANCE_M)
        max_rate = params["FLW_TGT_MAX_VEL"] / distance
        if math.hypot(v[0], v[1]) >= COURSE_MIN_M_S:
            self.course_rad = math.atan2(v[1], v[0])
        wanted = _wrap(self.course_rad + math.radians(params["FLW_TGT_FA"])
                       + self.angle_offset_rad)
        if math.isnan(self.orbit_rad):
            self.orbit_rad = wanted
        step = _wrap(wanted - self.orbit_rad)
        limit = max_rate * dt
        self.orbit_rad = wanted if abs(step) <= limit else _wrap(
            self.orbit_rad + math.copysign(limit, step))
        above = p[2] if int(params["FLW_TGT_ALT_M"]) == ALTITUDE_MODE_TARGET else home_down_m
        down = above - height
        to_target = (p[0] - x[0], p[1] - x[1])
        if math.hypot(*to_target) > FACE_TARGET_MIN_M:
            self.yaw_rad = math.atan2(to_target[1], to_target[0])
        if abs(down - x[2]) >= ALTITUDE_ACCEPTANCE_M:
            self.hold_ned_m = np.array([self.hold_ned_m[0], self.hold_ned_m[1], down])
            setpoint = Setpoint(self.hold_ned_m.copy(), self.yaw_rad, *speeds)
        else:
            place = np.array([p[0] + distance * math.cos(self.orbit_rad),
                              p[1] + distance * math.sin(self.orbit_rad), down])
            self.hold_ned_m = x[STATE.p_ned].copy()
            setpoint = Setpoint(place, self.yaw_rad, *speeds,
                                v_ned_m_s=np.array([v[0], v[1], math.nan]))
        if home_down_m - x[2] < MIN_SAFETY_HEIGHT_M:
            return Setpoint(np.array([math.nan, math.nan, x[2]]), self.yaw_rad, *speeds,
                            v_ned_m_s=np.array([0.0, 0.0, -EMERGENCY_ASCENT_M_S]))
        return setpoint

    def _adjust(self, sticks: Sticks, x: np.ndarray, target_ned_m: np.ndarray,
                params: ParameterTable, dt: float) -> None:
        """Held sticks change the height (throttle), distance (pitch) and angle (roll)."""
        climb, pitch, roll = (_outside_deadzone(sticks.climb), _outside_deadzone(sticks.pitch),
                              _outside_deadzone(sticks.roll))
        height = params["FLW_TGT_HT"] + self.height_offset_m
        self.height_offset_m += max(climb * HEIGHT_ADJUST_M_S * dt, MIN_HEIGHT_M - height)
        distance = max(params["FLW_TGT_DST"] + self.distance_offset_m, MIN_DISTANCE_M)
        away = math.hypot(x[0] - target_ned_m[0], x[1] - target_ned_m[1])
        if abs(away - distance) < DISTANCE_ADJUST_WITHIN_M:
            self.distance_offset_m += max(pitch * DISTANCE_ADJUST_M_S * dt,
                                          MIN_DISTANCE_M - distance)
        rate = min(ANGLE_ADJUST_RAD_S, params["FLW_TGT_MAX_VEL"] / distance)
        self.angle_offset_rad = _wrap(self.angle_offset_rad + roll * rate * dt)


def start(x: np.ndarray) -> FollowFlight:
    """A follow flight from state x (it reads the FLW_TGT_* settings as it flies)."""
    return FollowFlight(x[STATE.p_ned].copy(), float(quat_to_euler(x[STATE.q_wxyz])[2]))


def _outside_deadzone(stick: float) -> float:
    """A stick deflection with the centre's dead zone taken out (0 inside it)."""
    return 0.0 if abs(stick) < DEADZONE else stick


def _wrap(angle_rad: float) -> float:
    """An angle wrapped into [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi
