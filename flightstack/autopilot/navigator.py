"""The navigator: the setpoints of the automatic modes, the plans they fly and the geofence,
as PX4's navigator feeds its position controller (docs/design.md §2).

``Navigator`` holds the target of TAKEOFF, LOITER (hold and goto) and LAND, the flight of RTL,
ORBIT, AUTO.MISSION and AUTO.FOLLOW_TARGET in progress, the follow target's estimate, the plans
(mission, fence, rally points), the mission's current item and state, home, and whether the
vehicle is outside the fence. The commander
(flightstack/autopilot/commander.py) switches the modes and asks the navigator for each mode's
flight; the flight control (flightstack/autopilot/flightcontrol.py) asks it for the setpoint of the
present one. It publishes ``NavigatorStatus`` (mission, home, fence), which goes into the vehicle's
status.

Each flight gives the position loop a ``Setpoint`` for the present state. RTL follows PX4's
multicopter return: climb to the return altitude (RTL_RETURN_ALT, or lower near home within
PX4's return cone), fly to home (or the nearest rally point) at
cruise speed facing it, descend to RTL_DESCEND_ALT, land. ORBIT flies a circle at a tangential
speed, facing its centre (DO_ORBIT, yaw behaviour 0). AUTO.MISSION flies the mission's legs in
order. AUTO.FOLLOW_TARGET follows the target FOLLOW_TARGET reports
(flightstack/autopilot/followtarget.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from flightstack.autopilot import fence, followtarget
from flightstack.autopilot.cascade import Setpoint
from flightstack.autopilot.events import Events
from flightstack.autopilot.followtarget import FollowFlight, TargetEstimator, TargetFix
from flightstack.autopilot.manual import Sticks
from flightstack.autopilot.mission import FENCE, MISSION, RALLY, Item
from flightstack.autopilot.offboard import local_from_global
from flightstack.autopilot.paramtable import ParameterTable
from flightstack.core import codec, messages, modes
from flightstack.core.codec import mavlink
from flightstack.core.layout import STATE
from flightstack.core.quaternion import quat_to_euler

ARRIVED_M = 0.5
"""Horizontal distance at which a return counts as over home."""
ALTITUDE_REACHED_M = 0.3
"""Vertical distance at which a climb or descent counts as done."""
TAKEOFF_REACHED_M = 0.15
"""Distance below the takeoff altitude at which TAKEOFF hands over to LOITER."""
ORBIT_RADIAL_GAIN = 1.0
"""Radial error to radial speed of the orbit, 1/s."""

CLIMB, RETURN, DESCEND, LAND = "climb", "return", "descend", "land"
"""The phases of a return to launch, in order."""
CRASH_ALTITUDE_MARGIN_M = 0.3
"""Takeoff, goto and return altitudes stay this far below a world's crash altitude."""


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


REPOSITION_OUTSIDE_FENCE = "Reposition is outside geofence"
"""Why ``goto`` leaves a target out (PX4's navigator's critical message; PX4 acknowledges the
command and holds)."""
REPOSITION_OUTSIDE_CONT_FENCE = "Reposition is outside contingency geofence"
"""Why ``goto`` leaves out a target within GF_CONT_H_MARGIN (the event is PX4's
navigator_reposition_outside_cont_geofence; acknowledged and held as the emergency one)."""
WAYPOINT_ALTITUDE_M = 0.8
"""Vertical acceptance of a waypoint (PX4's NAV_MC_ALT_RAD)."""
POSITION_ITEMS = frozenset({mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_UNLIM,
                            mavlink.MAV_CMD_NAV_LOITER_TIME, mavlink.MAV_CMD_NAV_LAND})
"""Mission items that fly to a position: a waypoint flown through toward one of them keeps
its speed (``MissionFlight``)."""
NON_POSITION_ITEMS = frozenset({mavlink.MAV_CMD_DO_CHANGE_SPEED,
                                mavlink.MAV_CMD_DO_SET_ACTUATOR})
"""Mission items passed over when looking for the next position (a DO_JUMP is not: where it
leads depends on its count)."""
BRAKING_DELAY_SHARE = 0.6
"""The acceleration that sets a hold's braking delay, as a share of MPC_JERK_AUTO (PX4's
Navigator::calculate_breaking_stop)."""


def braking_distance_m(speed_m_s: float, jerk_m_s3: float, accel_m_s2: float,
                       delay_accel_m_s2: float) -> float:
    """The distance to stop from a speed: a constant deceleration ``accel_m_s2`` after a delay
    of ``delay_accel_m_s2 / jerk_m_s3`` (PX4's math::trajectory::
    computeBrakingDistanceFromVelocity, lib/mathlib/math/TrajMath.hpp)."""
    return speed_m_s * (speed_m_s / (2.0 * accel_m_s2) + delay_accel_m_s2 / jerk_m_s3)


def max_speed_from_distance_m_s(jerk_m_s3: float, accel_m_s2: float, distance_m: float,
                                final_speed_m_s: float) -> float:
    """The highest speed from which a deceleration ``accel_m_s2``, reached at ``jerk_m_s3``,
    still comes down to ``final_speed_m_s`` within ``distance_m``, and never below that final
    speed (PX4's math::trajectory::computeMaxSpeedFromDistance, TrajMath.hpp)."""
    b = 4.0 * accel_m_s2 * accel_m_s2 / jerk_m_s3
    c = -2.0 * accel_m_s2 * distance_m - final_speed_m_s * final_speed_m_s
    return max(0.5 * (-b + math.sqrt(b * b - 4.0 * c)), final_speed_m_s)


def speed_in_waypoint_m_s(corner_rad: float, accel_m_s2: float, acceptance_m: float) -> float:
    """The speed at which a waypoint whose legs meet at ``corner_rad`` (pi: straight on) can be
    flown through within its acceptance radius: sqrt(a d tan(corner / 2)) (PX4's
    math::trajectory::computeMaxSpeedInWaypoint)."""
    corner = min(max(corner_rad, 0.0), math.pi - 1e-6)
    return math.sqrt(accel_m_s2 * acceptance_m * math.tan(corner / 2.0))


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
    """Time to stay once there (NAV_WAYPOINT, NAV_LOITER_TIME and NAV_DELAY param1)."""
    acceptance_m: float = 2.0
    """Horizontal distance at which the target counts as reached."""
    yaw_rad: float = math.nan
    """Heading at the target (NaN: face the direction of travel)."""
    speed_m_s: float = math.nan
    """DO_CHANGE_SPEED's speed."""
    jump_to: int = -1
    """DO_JUMP's target item (param1)."""
    repeats: int = 0
    """DO_JUMP's jumps to make (param2; -1: for ever)."""
    arm: bool = True
    """COMPONENT_ARM_DISARM's param1: 1 arm, 0 disarm."""
    params: tuple[float, ...] = ()
    """DO_SET_ACTUATOR's seven params as COMMAND_LONG carries them."""


@dataclass
class MissionFlight:
    """AUTO.MISSION: the legs in order, each reached before the next one starts.

    From the ground it first climbs to ``takeoff_altitude_m`` (PX4's implicit takeoff). A
    waypoint flown through (no hold) toward another position is passed at the speed the corner
    of its two legs allows, as PX4's FlightTaskAuto: the vehicle flies toward it no faster than
    it can still slow to that speed, so on a straight line it keeps the cruise speed; every
    other leg ends in the position loop's stop. ``update`` says what happened at each step;
    the navigator reports it (MISSION_ITEM_REACHED, MISSION_CURRENT) and the commander acts on
    a return or the end of the mission.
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
    jumps_made: dict[int, int] = field(default_factory=dict)
    """Jumps made so far by each DO_JUMP leg (by its seq)."""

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
        cruise = min(self.cruise_m_s, limits["max_xy_m_s"])
        through = self._speed_through(target, cruise, limits)
        to_target = target[:2] - x[:2]
        distance = math.hypot(*to_target)
        if through is None or distance < 1e-6:
            return Setpoint(target, yaw, cruise, up, down)
        speed = min(cruise, max_speed_from_distance_m_s(limits["jerk_m_s3"],
                                                        limits["accel_m_s2"], distance, through))
        velocity = np.array([*(to_target * (speed / distance)), math.nan])
        return Setpoint(np.array([math.nan, math.nan, target[2]]), yaw, cruise, up, down,
                        v_ned_m_s=velocity)

    def _speed_through(self, target: np.ndarray, cruise_m_s: float,
                       limits: dict[str, float]) -> float | None:
        """The speed to pass the present leg's target at, when it is a waypoint flown through
        (no hold) with a next one to fly to: as PX4's FlightTaskAuto, from the corner the two
        legs make there, at most the cruise speed. None when the leg ends in a stop."""
        leg = self.leg
        if leg.command != mavlink.MAV_CMD_NAV_WAYPOINT or leg.hold_s > 0.0:
            return None
        following = next((later for later in self.legs[self.index + 1:]
                          if later.command not in NON_POSITION_ITEMS), None)
        if following is None or following.command not in POSITION_ITEMS:
            return None
        ahead = following.target_ned_m[:2] - target[:2]
        behind = self.leg_start_ned_m[:2] - target[:2]
        if not np.all(np.isfinite(ahead)) or min(math.hypot(*ahead), math.hypot(*behind)) < 1e-3:
            return None
        cosine = float(ahead @ behind) / (math.hypot(*ahead) * math.hypot(*behind))
        corner = math.acos(min(max(cosine, -1.0), 1.0))
        return min(cruise_m_s, speed_in_waypoint_m_s(corner, limits["accel_m_s2"],
                                                     leg.acceptance_m))

    def update(self, t_s: float, x: np.ndarray, on_ground: bool) -> list[tuple[str, int]]:
        """Advance through the legs; returns events ('reached', seq), ('jump', target seq),
        ('actuators', seq), ('disarm', seq), ('return', seq), ('done', seq of the last
        item)."""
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
            if leg.command == mavlink.MAV_CMD_DO_JUMP:
                made = self.jumps_made.get(leg.seq, 0)
                events.append(("reached", leg.seq))
                if (leg.repeats == -1 or made < leg.repeats) and leg.jump_to < len(self.legs):
                    self.jumps_made[leg.seq] = made + 1
                    events.append(("jump", leg.jump_to))
                    self._go_to(leg.jump_to)
                else:
                    self._next()
                continue
            if leg.command == mavlink.MAV_CMD_DO_SET_ACTUATOR:
                events.append(("reached", leg.seq))
                events.append(("actuators", leg.seq))
                self._next()
                continue
            if leg.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                events.append(("reached", leg.seq))
                if not leg.arm and on_ground:
                    events.append(("disarm", leg.seq))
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
        self._go_to(self.index + 1)

    def _go_to(self, index: int) -> None:
        """Start the leg at index (the next one, or a jump's target)."""
        self.index = index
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
        if item.command == mavlink.MAV_CMD_DO_JUMP:
            legs.append(Leg(seq, item.command, np.full(3, math.nan), jump_to=int(p[0]),
                            repeats=int(p[1])))
            continue
        if item.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            legs.append(Leg(seq, item.command, np.full(3, math.nan), arm=p[0] == 1.0))
            continue
        if item.command == mavlink.MAV_CMD_DO_SET_ACTUATOR:
            legs.append(Leg(seq, item.command, np.full(3, math.nan),
                            params=codec.long_params(p, item.x, item.y, item.z)))
            continue
        if item.command == mavlink.MAV_CMD_NAV_DELAY:  # hold where the vehicle is
            delay = p[0] if math.isfinite(p[0]) and p[0] > 0 else 0.0
            legs.append(Leg(seq, item.command, np.full(3, math.nan), delay))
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


def yaw_of(x: np.ndarray) -> float:
    """Heading of state x."""
    return float(quat_to_euler(x[STATE.q_wxyz])[2])


def limits(params: ParameterTable) -> dict[str, float]:
    """The speed, tilt and rate limits of the position and stick modes (PX4 parameters)."""
    return {"max_xy_m_s": params["MPC_XY_VEL_MAX"], "max_up_m_s": params["MPC_Z_VEL_MAX_UP"],
            "max_down_m_s": params["MPC_Z_VEL_MAX_DN"],
            "land_m_s": params["MPC_LAND_SPEED"], "manual_m_s": params["MPC_VEL_MANUAL"],
            "tilt_rad": math.radians(params["MPC_MAN_TILT_MAX"]),
            "yaw_rate_rad_s": math.radians(params["MPC_MAN_Y_MAX"]),
            "accel_m_s2": params["MPC_ACC_HOR"], "jerk_m_s3": params["MPC_JERK_AUTO"]}


class NavigatorStatus(NamedTuple):
    """What the navigator publishes (PX4's ``mission_result``, ``home_position`` and
    ``geofence_result``): the navigator's part of the vehicle's status."""

    mission_seq: int
    """The mission's current item."""
    mission_total: int
    """Items in the mission."""
    mission_state: int
    """MISSION_STATE."""
    home_ned_m: np.ndarray
    """The home point, local NED (never changed in place: a new array when it moves)."""
    home_yaw_rad: float
    """The heading at home (HOME_POSITION.q): the vehicle's when home was set."""
    fence_breach: str
    """Why the vehicle is outside the fence ('' inside)."""


RETURN_TO_LAUNCH, HOLD, DISARM = "return", "hold", "disarm"
"""What the mission asks of the commander at a return item, at its end in the air, or at a
COMPONENT_ARM_DISARM item that disarms on the ground."""


class Navigator:
    """The automatic modes' setpoints, the plans and the mission's progress (module
    docstring)."""

    def __init__(self, params: ParameterTable, origin: tuple[float, float, float],
                 crash_altitude_m: float, events: Events) -> None:
        self.params = params
        self.origin = origin
        """Geodetic position of the local NED origin (lat, lon deg, alt AMSL m)."""
        self.ceiling_m = crash_altitude_m - CRASH_ALTITUDE_MARGIN_M
        """Highest altitude a takeoff, goto or return may aim for."""
        self.events = events
        self.plans: dict[int, tuple[Item, ...]] = {MISSION: (), FENCE: (), RALLY: ()}
        """The plans by MAV_MISSION_TYPE, as the last complete uploads left them."""
        self.fence_areas: tuple[fence.Area, ...] = ()
        self.within_margin = False
        """The vehicle was within GF_CONT_H_MARGIN of the emergency geofence at the last
        ``check_contingency``."""
        self.setpoint = Setpoint(np.zeros(3), 0.0)
        """The target of TAKEOFF, LOITER and LAND."""
        self.flight: Return | Orbit | MissionFlight | FollowFlight | None = None
        """The flight of RTL, ORBIT, MISSION or FOLLOW_TARGET."""
        self.actuator_items: list[tuple[float, ...]] = []
        """DO_SET_ACTUATOR items the mission has reached, for the commander to apply."""
        self.target = TargetEstimator()
        """Where the follow target is, from its FOLLOW_TARGET reports."""
        self.cruise_m_s = math.nan
        """Speed of goto and return (DO_CHANGE_SPEED; NaN: MPC_XY_CRUISE)."""
        self.status = NavigatorStatus(0, 0, mavlink.MISSION_STATE_NO_MISSION, np.zeros(3), 0.0,
                                      "")
        """The published status; replaced, never changed in place."""

    def _publish(self, **changes) -> None:
        """Replace the published status by one with these fields changed."""
        self.status = self.status._replace(**changes)

    # ---- plans, home, mission bookkeeping ----------------------------------------------------

    def replace_plan(self, kind: int, items: tuple[Item, ...],
                     flying_x: np.ndarray | None = None) -> None:
        """A plan uploaded or cleared: re-read the fence; a new mission starts at item 0.

        Of the fence's areas those that do not allow home are dropped, and, with a GF_ACTION,
        those that do not allow the vehicle where it flies (``flying_x``, its state; None on the
        ground), each with PX4's critical message (``fence.usable``)."""
        self.plans[kind] = items
        if kind == FENCE:
            flying = (flying_x[STATE.p_ned] if flying_x is not None
                      and self.params["GF_ACTION"] != fence.GF_NONE else None)
            self.fence_areas, dropped = fence.usable(
                fence.areas_from_items(items, self.origin), self.status.home_ned_m, flying)
            for reason in dropped:
                self.events.say(mavlink.MAV_SEVERITY_CRITICAL, reason)
            self._publish(fence_breach="")
        elif kind == MISSION:
            self._publish(mission_seq=0, mission_total=len(items), mission_state=(
                mavlink.MISSION_STATE_NOT_STARTED if items
                else mavlink.MISSION_STATE_NO_MISSION))

    def set_current(self, seq: int) -> str:
        """The mission item to fly next; '' or why there is none such."""
        total = self.status.mission_total
        if not 0 <= seq < total:
            return f"Mission item {seq} does not exist ({total} items)"
        self._publish(mission_seq=seq)
        return ""

    def boot_home(self, yaw_rad: float) -> None:
        """At boot home is the origin, facing the vehicle's heading there (as PX4 captures it
        with the first position fix, even before the local position is valid)."""
        self._publish(home_yaw_rad=float(yaw_rad))

    def set_home(self, home_ned_m: np.ndarray, yaw_rad: float) -> None:
        """DO_SET_HOME: home moves there, facing ``yaw_rad``."""
        self._publish(home_ned_m=np.array(home_ned_m, dtype=np.float64),
                      home_yaw_rad=float(yaw_rad))
        self.events.say(mavlink.MAV_SEVERITY_INFO,
                        f"Home set to n={home_ned_m[0]:.2f} e={home_ned_m[1]:.2f} "
                           f"d={home_ned_m[2]:.2f}")

    def home_amsl_m(self) -> float:
        """Altitude of home above mean sea level."""
        return self.origin[2] - float(self.status.home_ned_m[2])

    def announce_current(self, in_mission: bool) -> None:
        """MISSION_CURRENT now (as well as at its stream rate)."""
        self.events.messages.append(self.mission_current(in_mission))

    def mission_current(self, in_mission: bool):
        """MISSION_CURRENT of this moment (the message table's)."""
        st = self.status
        return messages.build("MISSION_CURRENT", messages.record(
            mission_seq=st.mission_seq, mission_total=st.mission_total,
            mission_state=st.mission_state, mission_mode=1 if in_mission else 2))

    # ---- the modes' flights; each request returns '' or the reason it is refused ------------

    def hold(self, x: np.ndarray) -> None:
        """LOITER: hold at the stopping point, at the current altitude and heading."""
        self.setpoint = Setpoint(self.stopping_point(x), yaw_of(x), self.params["MPC_XY_VEL_MAX"])

    def stopping_point(self, x: np.ndarray) -> np.ndarray:
        """Where a multicopter braking from its horizontal velocity comes to rest: the braking
        distance (MPC_ACC_HOR, MPC_JERK_AUTO) ahead along its course over ground, at its
        altitude. PX4's Loiter and a paused reposition hold there (calculate_breaking_stop),
        so that the vehicle does not overshoot its hold and fly back."""
        p = x[STATE.p_ned].copy()
        v_north, v_east = float(x[STATE.v_ned][0]), float(x[STATE.v_ned][1])
        speed = math.hypot(v_north, v_east)
        if speed > 0:
            jerk = self.params["MPC_JERK_AUTO"]
            ahead = braking_distance_m(speed, jerk, self.params["MPC_ACC_HOR"],
                                       BRAKING_DELAY_SHARE * jerk) / speed
            p[0] += v_north * ahead
            p[1] += v_east * ahead
        return p

    def land(self, x: np.ndarray) -> None:
        """LAND: descend at MPC_LAND_SPEED where the vehicle is."""
        self.setpoint = Setpoint(np.array([x[0], x[1], 5.0]), yaw_of(x),
                                 self.params["MPC_XY_VEL_MAX"],
                                 max_down_m_s=self.params["MPC_LAND_SPEED"])

    def takeoff(self, x: np.ndarray, altitude_m: float) -> None:
        """TAKEOFF: climb above the current position."""
        self.setpoint = Setpoint(np.array([x[0], x[1], -altitude_m]), yaw_of(x),
                                 self.params["MPC_XY_VEL_MAX"],
                                 max_up_m_s=self.params["MPC_TKO_SPEED"])

    def takeoff_refusal(self, altitude_m: float) -> str:
        """'' when a takeoff to this altitude is flyable, else why not."""
        if not 0.3 < altitude_m <= self.ceiling_m:
            return f"Takeoff altitude {altitude_m:.2f} m outside (0.3, {self.ceiling_m:.2f}] m"
        return ""

    def goto(self, target_ned_m: np.ndarray, speed_m_s: float, yaw_rad: float,
             x: np.ndarray) -> str:
        """DO_REPOSITION: hold at the target (NaN components: the present ones; all three NaN,
        PX4's pause: the stopping point; a NaN heading faces the target); '' or why it is
        refused (REPOSITION_OUTSIDE_FENCE: a target the fence does not allow,
        ``fence_allows``; REPOSITION_OUTSIDE_CONT_FENCE: one within GF_CONT_H_MARGIN)."""
        here = (self.stopping_point(x) if np.isnan(target_ned_m).all()
                else x[STATE.p_ned])
        target = np.where(np.isnan(target_ned_m), here, target_ned_m)
        if not self.fence_allows(target):
            return REPOSITION_OUTSIDE_FENCE
        if self._within_margin(target):
            return REPOSITION_OUTSIDE_CONT_FENCE
        if -target[2] > self.ceiling_m:
            return (f"Reposition altitude {-target[2]:.1f} m above the world's limit "
                    f"{self.ceiling_m:.1f} m")
        if math.isfinite(speed_m_s) and speed_m_s > 0:
            self.cruise_m_s = speed_m_s
        if not math.isfinite(yaw_rad):
            far = math.hypot(target[0] - x[0], target[1] - x[1]) > 1.0
            yaw_rad = math.atan2(target[1] - x[1], target[0] - x[0]) if far else yaw_of(x)
        self.setpoint = Setpoint(target, yaw_rad, self.cruise(), self.params["MPC_Z_VEL_MAX_UP"],
                                 self.params["MPC_Z_VEL_MAX_DN"])
        return ""

    def start_return(self, x: np.ndarray, landed: bool = False) -> None:
        """RTL: climb to the return altitude (``return_altitude``; below the world's obstacles'
        top), fly home or to the nearest rally point, descend and land. On the ground the
        return has arrived: it stays landed, as PX4's RTL does."""
        if landed:
            self.flight = Return(x[STATE.p_ned].copy(), 0.0, 0.0, self.cruise(), phase=LAND)
            return
        home = self._return_point(x)
        altitude = float(home[2] - x[2])
        ceiling = float(home[2]) + self.ceiling_m
        wanted = self.return_altitude(math.hypot(home[0] - x[0], home[1] - x[1]), altitude)
        target = min(wanted, max(altitude, ceiling))
        if target < wanted:
            self.events.say(mavlink.MAV_SEVERITY_NOTICE,
                            f"Return altitude {target:.1f} m: the world's obstacles end "
                               "above it")
        self.flight = Return(home.copy(), target, min(self.params["RTL_DESCEND_ALT"], target),
                             self.cruise())

    def return_altitude(self, distance_m: float, altitude_m: float) -> float:
        """Return altitude above the return point from ``distance_m`` away and ``altitude_m``
        above it, as PX4's multicopter RTL (RTL::computeReturnAltitude): RTL_RETURN_ALT,
        lowered within RTL_MIN_DIST to the cone of half angle RTL_CONE_ANG about the return
        point, never below twice NAV_ACC_RAD (within NAV_ACC_RAD: twice the distance); then
        constrained, PX4's way, to at least the present altitude and at most RTL_RETURN_ALT:
        below the present altitude it is the present altitude (no climb, no descent), above
        RTL_RETURN_ALT it is RTL_RETURN_ALT. RTL_CONE_ANG 0: RTL_RETURN_ALT, or the present
        altitude above it."""
        p = self.params
        highest = wanted = p["RTL_RETURN_ALT"]
        if p["RTL_CONE_ANG"] <= 0:
            return max(wanted, altitude_m)
        acceptance = p["NAV_ACC_RAD"]
        if distance_m <= acceptance:
            wanted = 2.0 * distance_m
        else:
            if distance_m <= p["RTL_MIN_DIST"]:
                cone_deg = min(max(p["RTL_CONE_ANG"], 1.0), 89.0)
                half_angle = math.radians(cone_deg)
                wanted = min(distance_m / math.tan(half_angle), wanted)
            wanted = max(wanted, 2.0 * acceptance)
        if wanted < altitude_m:
            return altitude_m
        return min(wanted, highest)

    def _return_point(self, x: np.ndarray) -> np.ndarray:
        """Home, or the rally point nearest to the vehicle when one is nearer (on the ground)."""
        home = self.status.home_ned_m
        best, best_m = home, math.hypot(x[0] - home[0], x[1] - home[1])
        for item in self.plans[RALLY]:
            point = local_from_global((*item.lat_lon_deg, math.nan), item.frame, self.origin,
                                      self.home_amsl_m())
            point[2] = home[2]
            distance = math.hypot(x[0] - point[0], x[1] - point[1])
            if distance < best_m:
                best, best_m = point, distance
        return best

    def start_orbit(self, centre_ne_m: tuple[float, float], radius_m: float, speed_m_s: float,
                    down_m: float) -> str:
        """DO_ORBIT: circle a centre at a tangential speed; '' or why it is refused."""
        if not 1.0 <= abs(radius_m) <= 1000.0:
            return f"Orbit radius {radius_m:g} m outside [1, 1000] m"
        if not 0.0 < speed_m_s <= self.params["MPC_XY_VEL_MAX"]:
            return f"Orbit speed {speed_m_s:g} m/s outside (0, MPC_XY_VEL_MAX]"
        self.flight = Orbit(centre_ne_m, radius_m, speed_m_s, down_m)
        return ""

    def start_mission(self, airborne: bool) -> None:
        """AUTO.MISSION from its current item (climbing first when on the ground)."""
        legs = legs_from_items(self.plans[MISSION], self.origin, self.home_amsl_m(),
                               self.params["NAV_ACC_RAD"])
        current = self.status.mission_seq
        first = legs[current] if current < len(legs) else None
        self.flight = MissionFlight(
            legs, current, self.cruise(), self.params["MIS_TAKEOFF_ALT"],
            climbing=not airborne and (first is None
                                       or first.command != mavlink.MAV_CMD_NAV_TAKEOFF))
        self._publish(mission_state=mavlink.MISSION_STATE_ACTIVE)

    def start_follow(self, x: np.ndarray) -> None:
        """AUTO.FOLLOW_TARGET: follow the target from where the vehicle is."""
        self.flight = followtarget.start(x)

    def fuse_target(self, fix: TargetFix) -> None:
        """A FOLLOW_TARGET report."""
        p = local_from_global(fix.lat_lon_alt, mavlink.MAV_FRAME_GLOBAL, self.origin,
                              self.home_amsl_m())
        self.target.fuse(fix, p, self.params["FLW_TGT_RS"])

    def take_actuator_items(self) -> list[tuple[float, ...]]:
        """The DO_SET_ACTUATOR items reached since the last call (their seven params)."""
        items, self.actuator_items = self.actuator_items, []
        return items

    def stop(self) -> None:
        """No RTL, ORBIT or MISSION flight (a reset, or the mission replaced under it)."""
        self.flight = None

    def change_speed(self, speed_m_s: float, loitering: bool) -> str:
        """DO_CHANGE_SPEED: the horizontal speed of goto and return (-2: default, -1: as
        is)."""
        if speed_m_s == -2.0:
            self.cruise_m_s = math.nan
        elif speed_m_s == -1.0:
            return ""
        elif not 0.0 < speed_m_s <= self.params["MPC_XY_VEL_MAX"]:
            return f"Speed {speed_m_s:g} m/s outside (0, MPC_XY_VEL_MAX]"
        else:
            self.cruise_m_s = speed_m_s
        if loitering:
            sp = self.setpoint
            self.setpoint = Setpoint(sp.p_ned_m, sp.yaw_rad, self.cruise(), sp.max_up_m_s,
                                     sp.max_down_m_s)
        if isinstance(self.flight, Return):
            self.flight.cruise_m_s = self.cruise()
        return ""

    def cruise(self) -> float:
        """Horizontal speed of goto and return."""
        return self.cruise_m_s if math.isfinite(self.cruise_m_s) else self.params["MPC_XY_CRUISE"]

    # ---- per step ----------------------------------------------------------------------------

    def flight_setpoint(self, x: np.ndarray, limits_now: dict[str, float]) -> Setpoint:
        """The position-loop target of the RTL, ORBIT or MISSION flight."""
        return self.flight.setpoint(x, limits_now)

    def follow_setpoint(self, x: np.ndarray, sticks: Sticks | None, t_s: float,
                        limits_now: dict[str, float]) -> Setpoint:
        """The position-loop target of the FOLLOW_TARGET flight at ``t_s`` (sticks: the ones
        held, None without stick input)."""
        return self.flight.setpoint(x, self.target.predict(t_s), self.params,
                                    float(self.status.home_ned_m[2]), sticks, t_s, limits_now)

    def takeoff_reached(self, x: np.ndarray) -> bool:
        """TAKEOFF is at its altitude (it then hands over to LOITER, holding its target)."""
        return abs(x[2] - self.setpoint.p_ned_m[2]) < TAKEOFF_REACHED_M

    def mission_progress(self, t_s: float, x: np.ndarray, on_ground: bool) -> str:
        """Report the mission's reached items; '' or what the commander must do:
        RETURN_TO_LAUNCH at a return item, HOLD at the end in the air."""
        if not isinstance(self.flight, MissionFlight):
            return ""
        last = len(self.plans[MISSION]) - 1
        action = ""
        for event, seq in self.flight.update(t_s, x, on_ground):
            if event == "reached":
                self.events.messages.append(mavlink.MAVLink_mission_item_reached_message(seq))
                self._publish(mission_seq=min(seq + 1, last))
                self.announce_current(True)
            elif event == "jump":
                self._publish(mission_seq=seq)
                self.announce_current(True)
            elif event == "disarm":
                action = DISARM
            elif event == "actuators":
                self.actuator_items.append(self.flight.legs[seq].params)
            elif event == "return":
                self._publish(mission_seq=seq, mission_state=mavlink.MISSION_STATE_COMPLETE)
                self.announce_current(True)
                action = RETURN_TO_LAUNCH
            elif event == "done":
                self._publish(mission_state=mavlink.MISSION_STATE_COMPLETE)
                self.events.say(mavlink.MAV_SEVERITY_INFO, "Mission finished")
                self.announce_current(True)
                action = "" if on_ground else HOLD
        return action

    def landing(self, mode: tuple[int, int], landed: bool) -> bool:
        """Descending to land in this mode: LAND, RTL's landing phase or a mission's landing
        (or its end on the ground)."""
        if mode == modes.MISSION and isinstance(self.flight, MissionFlight):
            return self.flight.landing or (self.flight.leg is None and landed)
        if mode == modes.LAND:
            return True
        return (mode == modes.RTL and isinstance(self.flight, Return)
                and self.flight.phase == LAND)

    def fence_enabled(self) -> bool:
        """A fence plan, or GF_MAX_HOR_DIST or GF_MAX_VER_DIST, bounds the flight."""
        p = self.params
        return bool(self.fence_areas) or p["GF_MAX_HOR_DIST"] > 0 or p["GF_MAX_VER_DIST"] > 0

    def mission_fence_breach(self) -> str:
        """'' when the mission's waypoints and its legs between them, the first from home, stay
        inside the fence's areas; else which waypoint's leg breaches it (PX4's mission
        feasibility check, "Geofence violation for waypoint N", which PX4 now applies to the
        legs too)."""
        if not self.fence_areas:
            return ""
        previous = self.status.home_ned_m[:2]
        for leg in legs_from_items(self.plans[MISSION], self.origin, self.home_amsl_m(),
                                   self.params["NAV_ACC_RAD"]):
            to = leg.target_ned_m[:2]
            if not np.all(np.isfinite(to)):
                continue
            breach = fence.leg_breached(self.fence_areas, previous, to)
            if breach:
                return f"Geofence violation for waypoint {leg.seq + 1}: its leg {breach}"
            previous = to
        return ""

    def fence_allows(self, target_ned_m: np.ndarray) -> bool:
        """Whether a target to fly to is inside the fence, where GF_ACTION would act on it
        (PX4's Navigator::geofence_allows_position: with GF_ACTION none or warning every
        target is)."""
        p = self.params
        if int(p["GF_ACTION"]) in (fence.GF_NONE, fence.GF_WARNING):
            return True
        return not fence.breached(self.fence_areas, target_ned_m, self.status.home_ned_m,
                                  p["GF_MAX_HOR_DIST"], p["GF_MAX_VER_DIST"])

    def _within_margin(self, p_ned_m: np.ndarray) -> bool:
        """Whether the position is closer than GF_CONT_H_MARGIN (0: off) to the emergency
        geofence's horizontal boundaries, or beyond them (``fence.clearance_m``)."""
        margin_m = self.params["GF_CONT_H_MARGIN"]
        return margin_m > 0 and fence.clearance_m(
            self.fence_areas, p_ned_m, self.status.home_ned_m,
            self.params["GF_MAX_HOR_DIST"]) < margin_m

    def check_contingency(self, x: np.ndarray) -> bool:
        """Whether the vehicle has just come within GF_CONT_H_MARGIN: once on the way in, so
        that the action it gets (GF_CONT_ACTION) may fly on within the margin, as a Return
        that starts there must, until the vehicle has been out of it again."""
        within = self._within_margin(x[STATE.p_ned])
        entered = within and not self.within_margin
        self.within_margin = within
        return entered

    def check_fence(self, x: np.ndarray) -> str:
        """The breach the vehicle has just entered ('' when inside, or still in the same
        breach); the status keeps the present one (a fence enabled: ``fence_enabled``)."""
        p = self.params
        breach = fence.breached(self.fence_areas, x[STATE.p_ned], self.status.home_ned_m,
                                p["GF_MAX_HOR_DIST"], p["GF_MAX_VER_DIST"])
        was_inside = not self.status.fence_breach
        if breach != self.status.fence_breach:
            self._publish(fence_breach=breach)
        return breach if was_inside else ""
