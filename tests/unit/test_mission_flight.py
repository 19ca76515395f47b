"""A mission as the navigator flies it (flightstack/autopilot/navigator.py MissionFlight):
DO_JUMP's repeats, COMPONENT_ARM_DISARM's items and the speed a waypoint is flown through at,
as PX4 flies them (issue M)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from flightstack.autopilot.mission import MISSION, Item, check_item
from flightstack.autopilot.navigator import MissionFlight, legs_from_items
from flightstack.core import codec

ORIGIN = (47.397742, 8.545594, 488.0)
REL = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
INT32_MAX = 2**31 - 1


def waypoint(north_m: float, east_m: float = 0.0, hold_s: float = 0.0) -> Item:
    lat = ORIGIN[0] + math.degrees(north_m / 6_378_137.0)
    lon = ORIGIN[1] + math.degrees(east_m / (6_378_137.0 * math.cos(math.radians(ORIGIN[0]))))
    return Item(REL, mavlink.MAV_CMD_NAV_WAYPOINT, (hold_s, 1.0, 0.0, math.nan),
                codec.degrees_e7(lat), codec.degrees_e7(lon), 10.0)


def command_item(command: int, *params: float) -> Item:
    return Item(REL, command, (*params, 0.0, 0.0, 0.0, 0.0)[:4], INT32_MAX, INT32_MAX, math.nan)


def fly(items: tuple[Item, ...], on_ground: bool = False, steps: int = 40) -> list:
    """Every event of the flight, the vehicle put on each leg's target in turn."""
    flight = MissionFlight(legs_from_items(items, ORIGIN, ORIGIN[2], 2.0), 0, 5.0, 2.5)
    events, x = [], np.zeros(13)
    x[6] = 1.0
    for t in range(steps):
        if flight.leg is not None and flight.leg.command == mavlink.MAV_CMD_NAV_WAYPOINT:
            x[0:3] = flight.target(x)
        events += flight.update(float(t), x, on_ground)
        if events and events[-1][0] == "done":
            break
    return events


def test_do_jump_flies_its_repeats_then_goes_on():
    items = (waypoint(0), waypoint(20), command_item(mavlink.MAV_CMD_DO_JUMP, 1, 2),
             waypoint(40))
    assert all(check_item(item, MISSION) == mavlink.MAV_MISSION_ACCEPTED for item in items)
    reached = [seq for event, seq in fly(items) if event == "reached"]
    assert reached == [0, 1, 2, 1, 2, 1, 2, 3], reached  # two jumps back to item 1, then on
    jumps = [seq for event, seq in fly(items) if event == "jump"]
    assert jumps == [1, 1]


def test_do_jump_params_are_checked_as_px4_checks_them():
    for params, result in (((1, -1), mavlink.MAV_MISSION_ACCEPTED),
                           ((math.nan, 1), mavlink.MAV_MISSION_INVALID_PARAM1),
                           ((1.5, 1), mavlink.MAV_MISSION_INVALID_PARAM1),
                           ((1, -2), mavlink.MAV_MISSION_INVALID_PARAM2)):
        assert check_item(command_item(mavlink.MAV_CMD_DO_JUMP, *params), MISSION) == result


def test_arm_disarm_items_take_any_frame_and_disarm_on_the_ground():
    arm = command_item(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    disarm = command_item(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    assert check_item(arm, MISSION) == mavlink.MAV_MISSION_ACCEPTED  # x, y INT32_MAX, z NaN
    assert ("disarm", 1) not in fly((waypoint(0), arm, waypoint(10)))
    assert ("disarm", 1) in fly((waypoint(0), disarm), on_ground=True)
    assert ("disarm", 1) not in fly((waypoint(0), disarm), on_ground=False)


def test_nav_delay_holds_where_the_vehicle_is_for_its_seconds():
    delay = Item(mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_NAV_DELAY,
                 (5.0, -1.0, -1.0, -1.0), 0, 0, 0.0)
    assert check_item(delay, MISSION) == mavlink.MAV_MISSION_ACCEPTED  # no position: any frame
    leg = legs_from_items((waypoint(0), delay, waypoint(20)), ORIGIN, ORIGIN[2], 2.0)[1]
    assert leg.hold_s == 5.0 and np.all(np.isnan(leg.target_ned_m))
    events = fly((waypoint(0), delay, waypoint(20)))
    assert [seq for event, seq in events if event == "reached"] == [0, 1, 2]
    flight = MissionFlight(legs_from_items((delay,), ORIGIN, ORIGIN[2], 2.0), 0, 5.0, 2.5)
    x = np.zeros(13)
    x[6] = 1.0
    x[0:3] = (3.0, 4.0, -10.0)
    assert flight.update(0.0, x, False) == []
    assert np.allclose(flight.setpoint(x, {"max_xy_m_s": 5.0, "max_up_m_s": 3.0,
                                           "max_down_m_s": 1.0, "land_m_s": 0.7}).p_ned_m,
                       (3.0, 4.0, -10.0))  # held where it was
    assert flight.update(4.9, x, False) == []
    assert flight.update(5.0, x, False) == [("reached", 0), ("done", 0)]


LIMITS = {"max_xy_m_s": 12.0, "max_up_m_s": 3.0, "max_down_m_s": 1.0, "land_m_s": 0.7,
          "accel_m_s2": 3.0, "jerk_m_s3": 4.0}
"""PX4's defaults: MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP/DN, MPC_LAND_SPEED, MPC_ACC_HOR,
MPC_JERK_AUTO."""


def at(north_m: float, east_m: float = 0.0) -> np.ndarray:
    x = np.zeros(13)
    x[6] = 1.0
    x[0:3] = (north_m, east_m, -10.0)
    return x


def second_leg(*items: Item) -> MissionFlight:
    """The flight on its second leg, begun 1 m past the first item."""
    flight = MissionFlight(legs_from_items(items, ORIGIN, ORIGIN[2], 2.0), 1, 5.0, 2.5)
    flight.setpoint(at(1.0), LIMITS)
    return flight


def test_a_waypoint_flown_through_keeps_the_cruise_speed_on_a_straight_line():
    """0 -> 20 -> 40 m north: 1.5 m before the middle one the vehicle still flies at the cruise
    speed (the position loop alone would ask for 1.5 m/s there)."""
    sp = second_leg(waypoint(0), waypoint(20), waypoint(40)).setpoint(at(18.5), LIMITS)
    assert np.all(np.isnan(sp.p_ned_m[:2])) and sp.p_ned_m[2] == pytest.approx(-10.0, abs=0.01)
    np.testing.assert_allclose(sp.v_ned_m_s[:2], (5.0, 0.0), atol=1e-6)


def test_a_corner_is_passed_at_the_speed_px4_allows_in_it():
    """A right angle within a 1 m acceptance radius: sqrt(3 m/s^2 * 1 m * tan 45 deg) in it,
    the cruise speed while the vehicle can still slow to that."""
    flight = second_leg(waypoint(0), waypoint(20), waypoint(20, 20))
    near = flight.setpoint(at(19.5), LIMITS).v_ned_m_s
    assert math.hypot(*near[:2]) == pytest.approx(math.sqrt(3.0), rel=1e-3)
    assert math.hypot(*flight.setpoint(at(5.0), LIMITS).v_ned_m_s[:2]) == pytest.approx(5.0)


def test_a_last_waypoint_or_a_hold_ends_in_the_position_loops_stop():
    last = MissionFlight(legs_from_items((waypoint(0), waypoint(20)), ORIGIN, ORIGIN[2], 2.0),
                         1, 5.0, 2.5)
    held = second_leg(waypoint(0), waypoint(20, hold_s=2.0), waypoint(40))
    for flight in (last, held):
        sp = flight.setpoint(at(18.5), LIMITS)
        assert np.all(np.isfinite(sp.p_ned_m)) and np.all(np.isnan(sp.v_ned_m_s))
