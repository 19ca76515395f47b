"""A multicopter's hold at its stopping point (PX4's Navigator::calculate_breaking_stop;
navigator.stopping_point): the braking distance ahead along its course over ground."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.autopilot.events import Events
from flightstack.autopilot.navigator import Navigator, braking_distance_m
from flightstack.autopilot.paramtable import ParameterTable, param_specs

ORIGIN = (47.397742, 8.545594, 488.0)


def navigator(**params: float) -> Navigator:
    table = ParameterTable(param_specs(1, 0))
    for name, value in params.items():
        table.set(name, value)
    return Navigator(table, ORIGIN, 1000.0, Events())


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
