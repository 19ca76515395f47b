"""The automatic flights that move the vehicle somewhere: return to launch, orbit, missions.

Each gives the position loop a ``Setpoint`` for the present state, as PX4's navigator feeds its
position controller. RTL follows PX4's multicopter return (docs/design.md §2): climb to the
return altitude, fly to home (or the nearest rally point) at cruise speed facing it, descend to
RTL_DESCEND_ALT, land. ORBIT flies a circle at a tangential speed, facing its centre (DO_ORBIT,
yaw behaviour 0). AUTO.MISSION flies the mission's legs in order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightstack.cascade import Setpoint
from flightstack.core import codec
from flightstack.core.codec import mavlink
from flightstack.core.layout import STATE
from flightstack.mission import Item
from flightstack.offboard import local_from_global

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


WAYPOINT_ALTITUDE_M = 0.8
"""Vertical acceptance of a waypoint (PX4's NAV_MC_ALT_RAD)."""


@dataclass(frozen=True)
class Leg:
    """One mission item as the vehicle flies it, in local NED."""

    seq: int
    """Index of the item in the mission."""
    command: int
    """MAV_CMD of the item."""
    target_ned_m: np.ndarray
    """Where it goes (NaN components: where the vehicle is when the leg starts)."""
    hold_s: float = 0.0
    """Time to stay once there (NAV_WAYPOINT param1, NAV_LOITER_TIME param1)."""
    acceptance_m: float = 2.0
    """Horizontal distance at which the target counts as reached."""
    yaw_rad: float = math.nan
    """Heading at the target (NaN: face the direction of travel)."""
    speed_m_s: float = math.nan
    """DO_CHANGE_SPEED's speed."""


@dataclass
class MissionFlight:
    """AUTO.MISSION: the legs in order, each reached before the next one starts.

    From the ground it first climbs to ``takeoff_altitude_m`` (PX4's implicit takeoff).
    ``update`` says what happened at each step; the autopilot reports it (MISSION_ITEM_REACHED,
    MISSION_CURRENT) and acts on a return or the end of the mission.
    """

    legs: tuple[Leg, ...]
    """The mission."""
    index: int
    """Position of the present leg in ``legs``."""
    cruise_m_s: float
    """Horizontal speed between waypoints."""
    takeoff_altitude_m: float
    """Altitude of the implicit takeoff from the ground."""
    climbing: bool = False
    """In the implicit takeoff."""
    leg_start_ned_m: np.ndarray | None = None
    """Where the present leg began (for its NaN components and its heading)."""
    arrived_t_s: float = math.nan
    """When the present leg's target was reached (holding since)."""
    landing: bool = False
    """A NAV_LAND leg has reached its descent."""

    @property
    def leg(self) -> Leg | None:
        """The present leg, None after the last."""
        return self.legs[self.index] if self.index < len(self.legs) else None

    def target(self, x: np.ndarray) -> np.ndarray:
        """The present leg's target with its unset components filled in."""
        if self.leg_start_ned_m is None:
            self.leg_start_ned_m = x[STATE.p_ned].copy()
        t = self.leg.target_ned_m
        return np.where(np.isnan(t), self.leg_start_ned_m, t)

    def setpoint(self, x: np.ndarray, limits: dict[str, float]) -> Setpoint:
        """The position-loop target of the present leg."""
        up, down = limits["max_up_m_s"], limits["max_down_m_s"]
        if self.climbing:
            return Setpoint(np.array([x[0], x[1], -self.takeoff_altitude_m]), math.nan,
                            limits["max_xy_m_s"], up, down)
        target = self.target(x)
        if self.leg.command == mavlink.MAV_CMD_NAV_TAKEOFF:
            target = np.array([self.leg_start_ned_m[0], self.leg_start_ned_m[1], target[2]])
        if self.landing:
            return Setpoint(np.array([target[0], target[1], 5.0]), math.nan, limits["max_xy_m_s"],
                            up, limits["land_m_s"])
        yaw = self.leg.yaw_rad
        start = self.leg_start_ned_m
        if math.isnan(yaw) and math.hypot(target[0] - start[0], target[1] - start[1]) > 1.0:
            yaw = math.atan2(target[1] - start[1], target[0] - start[0])
        return Setpoint(target, yaw, min(self.cruise_m_s, limits["max_xy_m_s"]), up, down)

    def update(self, t_s: float, x: np.ndarray, on_ground: bool) -> list[tuple[str, int]]:
        """Advance through the legs; returns events ('reached', seq), ('return', seq),
        ('done', seq of the last item)."""
        events: list[tuple[str, int]] = []
        if self.climbing:
            if -x[2] >= self.takeoff_altitude_m - WAYPOINT_ALTITUDE_M:
                self.climbing = False
            return events
        while (leg := self.leg) is not None:
            if leg.command == mavlink.MAV_CMD_DO_CHANGE_SPEED:
                if math.isfinite(leg.speed_m_s) and leg.speed_m_s > 0:
                    self.cruise_m_s = leg.speed_m_s
                events.append(("reached", leg.seq))
                self._next()
                continue
            if leg.command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                events.append(("return", leg.seq))
                return events
            if not self._done(t_s, x, on_ground):
                return events
            events.append(("reached", leg.seq))
            self._next()
        events.append(("done", self.legs[-1].seq if self.legs else 0))
        return events

    def _done(self, t_s: float, x: np.ndarray, on_ground: bool) -> bool:
        """Whether the present (moving) leg is finished."""
        leg = self.leg
        target = self.target(x)
        if leg.command == mavlink.MAV_CMD_NAV_LAND:
            if not self.landing and math.hypot(x[0] - target[0], x[1] - target[1]) < ARRIVED_M:
                self.landing = True
            return self.landing and on_ground
        if leg.command == mavlink.MAV_CMD_NAV_TAKEOFF:
            return abs(x[2] - target[2]) < WAYPOINT_ALTITUDE_M
        close = (math.hypot(x[0] - target[0], x[1] - target[1]) < leg.acceptance_m
                 and abs(x[2] - target[2]) < WAYPOINT_ALTITUDE_M)
        if not close and math.isnan(self.arrived_t_s):
            return False
        if math.isnan(self.arrived_t_s):
            self.arrived_t_s = t_s
        return t_s - self.arrived_t_s >= leg.hold_s

    def _next(self) -> None:
        """Start the following leg."""
        self.index += 1
        self.leg_start_ned_m = None
        self.arrived_t_s = math.nan
        self.landing = False


def legs_from_items(items: tuple[Item, ...], origin, home_alt_amsl_m: float,
                    acceptance_m: float) -> tuple[Leg, ...]:
    """The mission plan's items as legs in local NED (acceptance_m: NAV_ACC_RAD, for items whose
    param2 is 0)."""
    legs = []
    for seq, item in enumerate(items):
        p = item.params
        if item.command == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            legs.append(Leg(seq, item.command, np.full(3, math.nan), speed_m_s=p[1]))
            continue
        target = local_from_global((*item.lat_lon_deg, item.z), item.frame, origin,
                                   home_alt_amsl_m)
        if item.command == mavlink.MAV_CMD_NAV_TAKEOFF:
            target[:2] = math.nan
        holds = item.command in (mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_TIME)
        hold = p[0] if holds else 0.0
        radius = p[1] if item.command == mavlink.MAV_CMD_NAV_WAYPOINT and p[1] > 0 else acceptance_m
        legs.append(Leg(seq, item.command, target, max(hold, 0.0) if math.isfinite(hold) else 0.0,
                        radius, codec.yaw_param_rad(p[3])))
    return tuple(legs)
