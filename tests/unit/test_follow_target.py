"""AUTO.FOLLOW_TARGET's estimate and placement (flightstack/autopilot/followtarget.py), as PX4's
follow-me flight task places the vehicle (issue M)."""

from __future__ import annotations

import math

import numpy as np

from flightstack.autopilot import followtarget
from flightstack.autopilot.followtarget import TargetEstimator, TargetFix
from flightstack.autopilot.manual import CENTRED, Sticks
from flightstack.autopilot.paramtable import ParameterTable, param_specs

LIMITS = {"max_xy_m_s": 12.0, "max_up_m_s": 3.0, "max_down_m_s": 1.5}
NO_VELOCITY = np.full(3, math.nan)


def state_at(p_ned_m) -> np.ndarray:
    x = np.zeros(13)
    x[0:3] = p_ned_m
    x[6] = 1.0  # level, facing north
    return x


def fix(t_s: float, p_ned_m, v_ned_m_s=NO_VELOCITY) -> tuple[TargetFix, np.ndarray]:
    return TargetFix(t_s, (0.0, 0.0, 0.0), np.asarray(v_ned_m_s, dtype=float)), np.asarray(
        p_ned_m, dtype=float)


def test_velocities_alone_never_start_an_estimate_and_a_silent_target_is_lost():
    estimator = TargetEstimator()
    estimator.fuse(*fix(0.0, np.full(3, math.nan), (2.0, 1.0, 0.5)), 0.1)
    assert estimator.predict(0.0) is None
    estimator.fuse(*fix(1.0, (10.0, 0.0, 0.0), (2.0, 0.0, 0.0)), 0.1)
    p, v = estimator.predict(2.0)
    assert np.allclose(p, (12.0, 0.0, 0.0)) and np.allclose(v, (2.0, 0.0, 0.0))
    assert estimator.predict(1.0 + followtarget.STALE_S + 0.1) is None
    assert estimator.predict(0.5) is None  # a clock turned back by a reset


def test_the_velocity_is_estimated_from_positions_alone():
    estimator = TargetEstimator()
    for k in range(30):
        estimator.fuse(*fix(float(k), (2.0 * k, 0.0, 0.0)), 0.1)
    p, v = estimator.predict(29.0)
    assert abs(p[0] - 58.0) < 0.1 and abs(v[0] - 2.0) < 0.05, (p, v)


def placed(angle_deg: float, target_v=(2.0, 0.0, 0.0), steps: int = 400):
    """Where the flight puts the vehicle about a target at the origin moving as target_v
    (the vehicle put on each setpoint at once, 0.05 s apart)."""
    params = ParameterTable(param_specs(1, 0))
    params.set("FLW_TGT_FA", angle_deg)
    params.set("FLW_TGT_HT", 10.0)
    x = state_at((0.0, 0.0, -10.0))
    flight = followtarget.start(x)
    target = (np.zeros(3), np.asarray(target_v, dtype=float))
    for k in range(steps):
        setpoint = flight.setpoint(x, target, params, 0.0, None, 0.05 * k, LIMITS)
        x = state_at(setpoint.p_ned_m)
    return setpoint


def test_the_vehicle_is_placed_at_the_angle_from_the_targets_course_facing_it():
    for angle, (north, east) in ((180.0, (-8.0, 0.0)), (0.0, (8.0, 0.0)),
                                 (90.0, (0.0, 8.0)), (-45.0, (5.657, -5.657))):
        sp = placed(angle)
        assert np.allclose(sp.p_ned_m, (north, east, -10.0), atol=0.01), (angle, sp.p_ned_m)
        facing = math.remainder(sp.yaw_rad - math.atan2(-east, -north), 2 * math.pi)
        assert abs(facing) < 1e-3, (angle, sp.yaw_rad)
        assert np.allclose(sp.v_ned_m_s[:2], (2.0, 0.0))  # the target's velocity, fed forward
    east_course = placed(180.0, target_v=(0.0, 3.0, 0.0))
    assert np.allclose(east_course.p_ned_m, (0.0, -8.0, -10.0), atol=0.01)


def test_it_moves_round_the_target_no_faster_than_flw_tgt_max_vel():
    params = ParameterTable(param_specs(1, 0))
    params.set("FLW_TGT_FA", 0.0)
    params.set("FLW_TGT_MAX_VEL", 4.0)
    params.set("FLW_TGT_HT", 10.0)
    x = state_at((8.0, 0.0, -10.0))
    flight = followtarget.start(x)
    target = (np.zeros(3), np.array([1.0, 0.0, 0.0]))
    flight.setpoint(x, target, params, 0.0, None, 0.0, LIMITS)
    params.set("FLW_TGT_FA", 180.0)
    sp = flight.setpoint(x, target, params, 0.0, None, 1.0, LIMITS)
    bearing = math.atan2(sp.p_ned_m[1], sp.p_ned_m[0])
    assert math.isclose(abs(bearing), 4.0 / 8.0, rel_tol=1e-6), bearing  # 0.5 rad in 1 s


def test_it_climbs_to_the_follow_height_before_it_moves_and_holds_without_a_target():
    params = ParameterTable(param_specs(1, 0))
    params.set("FLW_TGT_HT", 20.0)
    x = state_at((0.0, 0.0, -10.0))
    flight = followtarget.start(x)
    sp = flight.setpoint(x, (np.array([30.0, 0.0, 0.0]), np.zeros(3)), params, 0.0, None, 0.0,
                         LIMITS)
    assert np.allclose(sp.p_ned_m, (0.0, 0.0, -20.0))
    assert np.allclose(flight.setpoint(x, None, params, 0.0, None, 0.1, LIMITS).p_ned_m,
                       (0.0, 0.0, -20.0))


def test_held_sticks_change_height_distance_and_angle():
    params = ParameterTable(param_specs(1, 0))
    params.set("FLW_TGT_HT", 10.0)
    params.set("FLW_TGT_DST", 10.0)
    params.set("FLW_TGT_FA", 0.0)
    params.set("FLW_TGT_MAX_VEL", 8.0)
    x = state_at((10.0, 0.0, -10.0))
    flight = followtarget.start(x)
    target = (np.zeros(3), np.zeros(3))
    t = 0.0

    def hold(sticks: Sticks, seconds: float):
        nonlocal t, x
        for _ in range(int(seconds / 0.05)):
            sp = flight.setpoint(x, target, params, 0.0, sticks, t, LIMITS)
            x = state_at(sp.p_ned_m)
            t += 0.05
        return sp

    sp = hold(Sticks(0.0, 0.0, 1.0, 0.0), 2.0)
    assert math.isclose(-sp.p_ned_m[2], 10.0 + 2.0 * followtarget.HEIGHT_ADJUST_M_S, abs_tol=0.1)
    sp = hold(Sticks(1.0, 0.0, 0.5, 0.0), 1.0)
    assert math.isclose(sp.p_ned_m[0], 10.0 + followtarget.DISTANCE_ADJUST_M_S, abs_tol=0.1)
    sp = hold(Sticks(0.0, 1.0, 0.5, 0.0), 1.0)
    bearing = math.atan2(sp.p_ned_m[1], sp.p_ned_m[0])
    assert math.isclose(bearing, 8.0 / 12.0, abs_tol=0.01)  # clockwise, FLW_TGT_MAX_VEL / 12 m
    before = sp.p_ned_m.copy()
    assert np.allclose(hold(CENTRED, 1.0).p_ned_m, before, atol=1e-6)


def test_below_the_safety_height_it_stops_moving_sideways_and_climbs():
    """FLW_TGT_ALT_M 2 with the target 8 m below home and FLW_TGT_HT 8 puts the place on the
    ground (MAVSDK's follow_me example does this): above 1 m the vehicle still flies there,
    below it it only climbs at 0.2 m/s, as PX4's emergency ascent."""
    params = ParameterTable(param_specs(1, 0))
    params.set("FLW_TGT_ALT_M", followtarget.ALTITUDE_MODE_TARGET)
    params.set("FLW_TGT_HT", 8.0)
    target = (np.array([30.0, 0.0, 8.0]), np.zeros(3))
    high = state_at((0.0, 0.0, -2.0))
    sp = followtarget.start(high).setpoint(high, target, params, 0.0, None, 0.0, LIMITS)
    assert np.all(np.isfinite(sp.p_ned_m)) and sp.p_ned_m[2] == 0.0  # the place, on the ground
    low = state_at((0.0, 0.0, -0.5))
    sp = followtarget.start(low).setpoint(low, target, params, 0.0, None, 0.0, LIMITS)
    assert np.all(np.isnan(sp.p_ned_m[:2])) and sp.p_ned_m[2] == -0.5, sp.p_ned_m
    assert np.allclose(sp.v_ned_m_s, (0.0, 0.0, -followtarget.EMERGENCY_ASCENT_M_S))
