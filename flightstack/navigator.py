"""The automatic flights that move the vehicle somewhere: return to launch and orbit.

Each gives the position loop a ``Setpoint`` for the present state, as PX4's navigator feeds its
position controller. RTL follows PX4's multicopter return (docs/design.md §2): climb to the
return altitude, fly home at cruise speed facing home, descend to RTL_DESCEND_ALT, land. ORBIT
flies a circle at a tangential speed, facing its centre (DO_ORBIT, yaw behaviour 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightstack.controller import Setpoint

ARRIVED_M = 0.5
"""Horizontal distance at which a return counts as over home."""
ALTITUDE_REACHED_M = 0.3
"""Vertical distance at which a climb or descent counts as done."""
ORBIT_RADIAL_GAIN = 1.0
"""Radial error to radial speed of the orbit, 1/s."""

CLIMB, RETURN, DESCEND, LAND = "climb", "return", "descend", "land"
"""The phases of a return to launch, in order."""


@dataclass
class Return:
    """One return to launch in progress."""

    home_ned_m: np.ndarray
    """Where to land."""
    altitude_m: float
    """Return altitude above home."""
    descend_altitude_m: float
    """Altitude above home to descend to over home before landing."""
    cruise_m_s: float
    """Horizontal speed of the return."""
    phase: str = CLIMB
    """Present phase."""

    def setpoint(self, x: np.ndarray, limits: dict[str, float]) -> Setpoint:
        """The position-loop target for this phase (advancing the phase when it is done)."""
        self._advance(x)
        home = self.home_ned_m
        yaw = math.nan
        if self.phase == CLIMB:
            target = np.array([x[0], x[1], home[2] - self.altitude_m])
        elif self.phase == RETURN:
            target = np.array([home[0], home[1], home[2] - self.altitude_m])
            yaw = math.atan2(home[1] - x[1], home[0] - x[0])
        elif self.phase == DESCEND:
            target = np.array([home[0], home[1], home[2] - self.descend_altitude_m])
        else:
            target = np.array([home[0], home[1], home[2] + 5.0])
        down = limits["land_m_s"] if self.phase == LAND else limits["max_down_m_s"]
        return Setpoint(target, yaw, min(self.cruise_m_s, limits["max_xy_m_s"]),
                        limits["max_up_m_s"], down)

    def _advance(self, x: np.ndarray) -> None:
        """Move to the next phase when the present one is done."""
        home = self.home_ned_m
        altitude = home[2] - x[2]
        if self.phase == CLIMB and altitude >= self.altitude_m - ALTITUDE_REACHED_M:
            self.phase = RETURN
        if self.phase == RETURN and math.hypot(x[0] - home[0], x[1] - home[1]) < ARRIVED_M:
            self.phase = DESCEND
        if self.phase == DESCEND and altitude <= self.descend_altitude_m + ALTITUDE_REACHED_M:
            self.phase = LAND


@dataclass
class Orbit:
    """A circle about a centre at a fixed altitude (DO_ORBIT)."""

    centre_ne_m: tuple[float, float]
    """Circle centre, north and east."""
    radius_m: float
    """Radius; positive clockwise seen from above, negative counter-clockwise."""
    speed_m_s: float
    """Tangential speed."""
    down_m: float
    """Altitude as local down."""

    def setpoint(self, x: np.ndarray, limits: dict[str, float]) -> Setpoint:
        """Tangential velocity, a radial correction toward the circle and the centripetal
        acceleration as feed-forward, facing the centre."""
        dn, de = x[0] - self.centre_ne_m[0], x[1] - self.centre_ne_m[1]
        distance = math.hypot(dn, de)
        if distance < 1e-3:
            dn, de, distance = 1e-3, 0.0, 1e-3
        un, ue = dn / distance, de / distance
        turn = 1.0 if self.radius_m >= 0 else -1.0
        radial = ORBIT_RADIAL_GAIN * (abs(self.radius_m) - distance)
        v_ne = (turn * self.speed_m_s * -ue + radial * un,
                turn * self.speed_m_s * un + radial * ue)
        centripetal = self.speed_m_s ** 2 / max(abs(self.radius_m), 0.5)
        return Setpoint(np.array([math.nan, math.nan, self.down_m]), math.atan2(-de, -dn),
                        limits["max_xy_m_s"], limits["max_up_m_s"], limits["max_down_m_s"],
                        v_ned_m_s=np.array([v_ne[0], v_ne[1], math.nan]),
                        a_ned_m_s2=np.array([-centripetal * un, -centripetal * ue, math.nan]))
