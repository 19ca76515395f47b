"""The navigator's targets as PX4's: RTL's return altitude, PX4's multicopter return cone
(RTL::computeReturnAltitude; navigator.return_altitude), RTL requested on the ground, and a
hold at its stopping point (Navigator::calculate_breaking_stop; navigator.stopping_point)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.autopilot.events import Events
from flightstack.autopilot.navigator import LAND, Navigator, Return, braking_distance_m
from flightstack.autopilot.paramtable import ParameterTable, param_specs
from flightstack.core import modes

ORIGIN = (47.397742, 8.545594, 488.0)


def navigator(**params: float) -> Navigator:
    table = ParameterTable(param_specs(1, 0))
    for name, value in params.items():
        table.set(name, value)
    return Navigator(table, ORIGIN, 1000.0, Events())


def test_the_cone_lowers_the_return_near_home_and_never_descends():
    nav = navigator()  # PX4's defaults: RTL_RETURN_ALT 60, RTL_CONE_ANG 45, RTL_MIN_DIST 10,
    p = nav.params     # NAV_ACC_RAD 10
    assert (p["RTL_RETURN_ALT"], p["RTL_CONE_ANG"], p["RTL_MIN_DIST"], p["NAV_ACC_RAD"]) == (
        60.0, 45, 10.0, 10.0)
    assert nav.return_altitude(0.0, 2.5) == 2.5  # over home at 2.5 m: no climb
    assert nav.return_altitude(4.0, 2.5) == 8.0  # within NAV_ACC_RAD: twice the distance
    assert nav.return_altitude(50.0, 5.0) == 60.0  # beyond RTL_MIN_DIST: RTL_RETURN_ALT
    assert nav.return_altitude(50.0, 80.0) == 80.0  # above it already: no descent
    wide = navigator(RTL_MIN_DIST=100.0, NAV_ACC_RAD=2.0, RTL_CONE_ANG=30)
    assert math.isclose(wide.return_altitude(20.0, 1.0), 20.0 / math.tan(math.radians(30.0)))
    assert wide.return_altitude(1.5, 1.0) == 3.0
    steep = navigator(RTL_MIN_DIST=100.0, NAV_ACC_RAD=2.0, RTL_CONE_ANG=80)
    assert steep.return_altitude(3.0, 1.0) == 4.0  # at least twice NAV_ACC_RAD outside it
    flat = navigator(RTL_CONE_ANG=0)
    assert flat.return_altitude(0.0, 2.5) == 60.0  # no cone: RTL_RETURN_ALT everywhere


def test_the_return_altitude_asked_caps_the_cone_and_the_acceptance_floor():
    """RTL_RETURN_ALT caps what the cone and NAV_ACC_RAD ask for (PX4's
    RTL::computeReturnAltitude): a return asked 2.5 m above home, from 2.5 m and 3.6 m away,
    stays at 2.5 m where twice the distance would climb to 7.2 m."""
    low = navigator(RTL_RETURN_ALT=2.5)
    assert low.return_altitude(3.6, 2.5) == 2.5
    assert low.return_altitude(50.0, 2.5) == 2.5  # not twice NAV_ACC_RAD, 20 m
    assert low.return_altitude(3.6, 10.0) == 10.0  # above what the cone asks: no descent
    assert low.return_altitude(3.6, 4.0) == 2.5  # below it: PX4's constrain gives the cap
    assert navigator().return_altitude(3.6, 2.5) == 7.2  # RTL_RETURN_ALT 60: the cone's


def test_a_return_on_the_ground_stays_landed_where_it_is():
    nav = navigator()
    x = np.zeros(13)
    x[0:3] = (3.0, 4.0, 0.0)
    x[6] = 1.0
    nav.start_return(x, landed=True)
    assert isinstance(nav.flight, Return) and nav.flight.phase == LAND
    assert np.allclose(nav.flight.home_ned_m, (3.0, 4.0, 0.0))
    assert nav.landing(modes.RTL, True)


def moving(p_ned_m, v_ned_m_s) -> np.ndarray:
    x = np.zeros(13)
    x[0:3], x[3:6], x[6] = p_ned_m, v_ned_m_s, 1.0
    return x


def test_the_braking_distance_is_px4s_jerk_delayed_constant_deceleration():
    # v (v / (2 a) + d / j): 5 m/s at 3 m/s^2 after a 0.6 s delay.
    assert math.isclose(braking_distance_m(5.0, 4.0, 3.0, 2.4), 25.0 / 6.0 + 3.0)
    assert braking_distance_m(0.0, 4.0, 3.0, 2.4) == 0.0


def test_a_hold_entered_at_speed_is_ahead_along_the_course_at_the_same_altitude():
    nav = navigator()  # PX4's defaults: MPC_ACC_HOR 3, MPC_JERK_AUTO 4
    assert (nav.params["MPC_ACC_HOR"], nav.params["MPC_JERK_AUTO"]) == (3.0, 4.0)
    ahead_m = 25.0 / 6.0 + 0.6 * 5.0
    nav.hold(moving((10.0, -2.0, -5.0), (3.0, -4.0, 1.5)))
    assert np.allclose(nav.setpoint.p_ned_m, (10.0 + 0.6 * ahead_m, -2.0 - 0.8 * ahead_m, -5.0))
    gentle = navigator(MPC_ACC_HOR=6.0)
    gentle.hold(moving((0.0, 0.0, -5.0), (5.0, 0.0, 0.0)))
    assert gentle.setpoint.p_ned_m[0] == pytest.approx(25.0 / 12.0 + 3.0)


def test_a_hold_at_rest_is_where_the_vehicle_is():
    nav = navigator()
    nav.hold(moving((10.0, -2.0, -5.0), (0.0, 0.0, 0.8)))
    assert np.array_equal(nav.setpoint.p_ned_m, (10.0, -2.0, -5.0))


def test_a_paused_reposition_brakes_and_a_partial_one_keeps_the_present_position():
    nav = navigator()
    x = moving((0.0, 0.0, -5.0), (0.0, 4.0, 0.0))
    assert nav.goto(np.full(3, math.nan), math.nan, math.nan, x) == ""
    assert np.allclose(nav.setpoint.p_ned_m, (0.0, 4.0 * (4.0 / 6.0 + 0.6), -5.0))
    assert nav.goto(np.array([math.nan, math.nan, -8.0]), math.nan, math.nan, x) == ""
    assert np.allclose(nav.setpoint.p_ned_m, (0.0, 0.0, -8.0))
