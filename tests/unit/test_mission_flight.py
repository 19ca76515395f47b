"""A mission as the navigator flies it (flightstack/autopilot/navigator.py MissionFlight):
DO_JUMP's repeats and COMPONENT_ARM_DISARM's items, as PX4 flies them (issue M)."""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from flightstack.autopilot.mission import MISSION, Item, check_item
from flightstack.autopilot.navigator import MissionFlight, legs_from_items
from flightstack.core import codec

ORIGIN = (47.397742, 8.545594, 488.0)
REL = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
INT32_MAX = 2**31 - 1


def waypoint(north_m: float) -> Item:
    lat = ORIGIN[0] + math.degrees(north_m / 6_378_137.0)
    return Item(REL, mavlink.MAV_CMD_NAV_WAYPOINT, (0.0, 1.0, 0.0, math.nan),
                codec.degrees_e7(lat), codec.degrees_e7(ORIGIN[1]), 10.0)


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
