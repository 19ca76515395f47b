"""Offboard setpoints, stick modes and the mode encodings: what each turns into, and the
built-in controller flying them in the vehicle's own physics (no MAVLink)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.autopilot.cascade import CascadedController, Setpoint
from flightstack.autopilot.flightcontrol import CONTROL_SLICES
from flightstack.autopilot.manual import StickFlight, Sticks
from flightstack.autopilot.offboard import SetpointError, attitude_setpoint, trajectory_setpoint
from flightstack.core import codec, modes
from flightstack.core.codec import PositionTarget, mavlink
from flightstack.core.layout import CONTROL_PERIOD_S
from flightstack.core.params import iris_plus
from flightstack.core.quaternion import quat_from_euler
from flightstack.core.worlds import make_world
from flightstack.sim.airframe import Vehicle

ORIGIN = (47.397742, 8.545594, 488.0)
LIMITS = {"max_xy_m_s": 12.0, "max_up_m_s": 3.0, "max_down_m_s": 1.5, "land_m_s": 0.7,
          "manual_m_s": 10.0, "tilt_rad": math.radians(35.0), "yaw_rate_rad_s": math.radians(150)}
NAN3 = np.full(3, math.nan)


def state(p=(0.0, 0.0, -5.0), yaw_deg=0.0, v=(0.0, 0.0, 0.0)):
    x = np.zeros(13)
    x[0:3], x[3:6] = p, v
    x[6:10] = quat_from_euler(0.0, 0.0, math.radians(yaw_deg))
    return x


def target(frame, p=NAN3, v=NAN3, a=NAN3, yaw=math.nan, yaw_rate=math.nan):
    return PositionTarget(frame, np.asarray(p, float), np.asarray(v, float),
                          np.asarray(a, float), yaw, yaw_rate)


def test_local_frames_place_the_position():
    x = state((2.0, 3.0, -5.0), yaw_deg=90.0)
    absolute = trajectory_setpoint(target(mavlink.MAV_FRAME_LOCAL_NED, (1, 1, -2)), x, ORIGIN,
                                   ORIGIN[2], LIMITS)
    np.testing.assert_allclose(absolute.p_ned_m, (1, 1, -2))
    offset = trajectory_setpoint(target(mavlink.MAV_FRAME_LOCAL_OFFSET_NED, (1, 0, 0)), x, ORIGIN,
                                 ORIGIN[2], LIMITS)
    np.testing.assert_allclose(offset.p_ned_m, (3, 3, -5))
    body = trajectory_setpoint(target(mavlink.MAV_FRAME_BODY_NED, v=(1.5, 0, 0)), x, ORIGIN,
                               ORIGIN[2], LIMITS)  # facing east: forward is east
    np.testing.assert_allclose(body.v_ned_m_s, (0, 1.5, 0), atol=1e-12)
    assert np.all(np.isnan(body.p_ned_m))


def test_global_frames_by_latitude_longitude_and_altitude_reference():
    lat, lon, _ = codec.geodetic_from_ned((20.0, -10.0, 0.0), *ORIGIN)
    relative = trajectory_setpoint(target(mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                          (lat, lon, 7.0)), state(), ORIGIN, ORIGIN[2], LIMITS)
    np.testing.assert_allclose(relative.p_ned_m, (20.0, -10.0, -7.0), atol=1e-6)
    amsl = trajectory_setpoint(target(mavlink.MAV_FRAME_GLOBAL_INT, (lat, lon, 495.0)), state(),
                               ORIGIN, ORIGIN[2], LIMITS)
    assert amsl.p_ned_m[2] == pytest.approx(-7.0)


def test_unflyable_setpoints_are_refused():
    with pytest.raises(SetpointError, match="ignores position, velocity and acceleration"):
        trajectory_setpoint(target(mavlink.MAV_FRAME_LOCAL_NED, yaw=1.0), state(), ORIGIN,
                            ORIGIN[2], LIMITS)
    with pytest.raises(SetpointError, match="frame"):
        trajectory_setpoint(target(mavlink.MAV_FRAME_MISSION, (0, 0, 0)), state(), ORIGIN,
                            ORIGIN[2], LIMITS)
    with pytest.raises(SetpointError, match="finite"):
        trajectory_setpoint(target(mavlink.MAV_FRAME_LOCAL_NED, (math.inf, 0, 0)), state(),
                            ORIGIN, ORIGIN[2], LIMITS)
    with pytest.raises(SetpointError, match="thrust"):
        attitude_setpoint(np.array([1.0, 0, 0, 0]), NAN3, 1.5)
    with pytest.raises(SetpointError, match="unit length"):
        attitude_setpoint(np.array([3.0, 0, 0, 0]), NAN3, 0.5)


def test_type_mask_ignores_per_component():
    msg = mavlink.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0b0000_1111_1100_0111, 9.0, 9.0, 9.0,
        1.0, 2.0, 3.0, 7.0, 7.0, 7.0, 0.5, 0.1)
    decoded = codec.decode_position_target_local(msg)
    assert np.all(np.isnan(decoded.position)) and np.all(np.isnan(decoded.a_m_s2))
    np.testing.assert_allclose(decoded.v_m_s, (1.0, 2.0, 3.0))
    assert math.isnan(decoded.yaw_rad) and math.isnan(decoded.yaw_rate_rad_s)


def fly(setpoint_of, seconds: float, x0) -> np.ndarray:
    """The vehicle's own physics under the built-in controller for a while; its final state."""
    params = iris_plus()
    vehicle = Vehicle(params, make_world("empty"))
    vehicle.reset(x0[0:3], 0.0, x0[3:6])
    vehicle.release()
    controller = CascadedController(params)
    for _ in range(int(round(seconds / CONTROL_PERIOD_S))):
        for _ in range(CONTROL_SLICES):
            x = vehicle.x
            speeds = setpoint_of(controller, x)
            vehicle.step(vehicle.targets(speeds, params.min_speed_rad_s), True,
                         CONTROL_PERIOD_S / CONTROL_SLICES, checks=1)
    assert not vehicle.crashed, vehicle.crash_reason
    return vehicle.x


def test_velocity_setpoint_is_flown_at_its_speed():
    sp = Setpoint(NAN3, 0.0, v_ned_m_s=np.array([2.0, -1.0, 0.0]))
    x = fly(lambda c, x: c.rotor_speeds(x, sp), 8.0, state())
    np.testing.assert_allclose(x[3:6], (2.0, -1.0, 0.0), atol=0.1)


def test_position_with_velocity_feed_forward_arrives_and_stops():
    sp = Setpoint(np.array([6.0, 4.0, -8.0]), math.radians(45.0))
    x = fly(lambda c, x: c.rotor_speeds(x, sp), 15.0, state())
    np.testing.assert_allclose(x[0:3], (6.0, 4.0, -8.0), atol=0.1)
    assert np.linalg.norm(x[3:6]) < 0.05


def test_attitude_setpoint_at_hover_thrust_tilts_and_accelerates():
    sp = attitude_setpoint(quat_from_euler(math.radians(10.0), 0.0, 0.0), NAN3, 0.53)
    x = fly(lambda c, x: c.rotor_speeds_for_attitude(x, sp), 2.0, state())
    assert x[4] > 1.0, "a right roll should accelerate east"
    assert abs(x[5]) < 1.0, "about hover thrust should keep the altitude roughly"


def test_position_mode_sticks_fly_in_the_heading_frame_and_hold_centred():
    sticks_forward = Sticks.clamped(0.5, 0.0, 0.5, 0.0)
    flight = StickFlight()
    sp = flight.position_mode(state(yaw_deg=90.0), sticks_forward, LIMITS)
    np.testing.assert_allclose(sp.v_ned_m_s[:2], (0.0, 5.0), atol=1e-12)  # forward = east
    assert math.isnan(sp.v_ned_m_s[2]) and sp.p_ned_m[2] == -5.0  # throttle centred: hold
    centred = flight.position_mode(state((3.0, 4.0, -5.0)), Sticks.clamped(0.0, 0.0, 0.5, 0.0),
                                   LIMITS)
    np.testing.assert_allclose(centred.p_ned_m, (3.0, 4.0, -5.0))
    braking = StickFlight().position_mode(state(v=(4.0, 0.0, 0.0)),
                                          Sticks.clamped(0.0, 0.0, 0.5, 0.0), LIMITS)
    assert np.all(np.isnan(braking.p_ned_m[:2])) and np.all(braking.v_ned_m_s[:2] == 0.0)
    climb = flight.position_mode(state(), Sticks.clamped(0.0, 0.0, 1.0, 0.0), LIMITS)
    assert climb.v_ned_m_s[2] == pytest.approx(-3.0)


def test_mode_encodings_are_px4s():
    assert modes.custom_mode(modes.MISSION) == (4 << 16) | (4 << 24)
    assert modes.mode_from_custom(modes.custom_mode(modes.ORBIT)) == modes.ORBIT
    assert modes.mode_from_request(4, 0) == modes.LOITER
    assert modes.mode_from_base(mavlink.MAV_MODE_FLAG_AUTO_ENABLED) == modes.MISSION
    assert modes.mode_from_base(mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
                                | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED) == modes.STABILIZED
    assert modes.mode_from_base(0) is None


def test_the_controller_keeps_what_its_loops_flew_last():
    """position_target: the target, the velocity setpoint the position error makes (gain x
    error, limited; NaN where acceleration alone is flown), the acceleration setpoint;
    attitude_target: the attitude, the rates and the thrust as a fraction of full thrust
    (hover: mg over four rotors' full thrust), NaN attitude when body rates alone are flown."""
    params = iris_plus()
    controller = CascadedController(params)
    assert controller.position_target is None and controller.attitude_target is None
    x = state((0.0, 0.0, -5.0))
    sp = Setpoint(np.array([0.5, 0.0, -5.0]), 0.0, a_ned_m_s2=np.array([0.0, 0.0, math.nan]))
    controller.rotor_speeds(x, sp)
    flown = controller.position_target
    np.testing.assert_array_equal(flown.p_ned_m, sp.p_ned_m)
    np.testing.assert_allclose(flown.v_ned_m_s, (0.5 * controller.gains.position_xy, 0, 0))
    assert flown.a_ned_m_s2[0] > 0 and math.isnan(flown.yaw_rate_rad_s)
    hover = Setpoint(np.array([math.nan, math.nan, math.nan]), 0.0,
                     a_ned_m_s2=np.zeros(3))
    controller.rotor_speeds(x, hover)
    assert np.all(np.isnan(controller.position_target.v_ned_m_s))  # acceleration alone
    attitude = controller.attitude_target
    full_n = 4 * params.thrust_coefficient * params.max_speed_rad_s ** 2
    assert attitude.thrust == pytest.approx(params.mass_kg * params.gravity_m_s2 / full_n)
    np.testing.assert_allclose(attitude.q_wxyz, (1, 0, 0, 0), atol=1e-12)
    rates = attitude_setpoint(np.full(4, math.nan), np.array([0.5, 0.0, 0.0]), 0.4)
    controller.rotor_speeds_for_attitude(x, rates)
    attitude = controller.attitude_target
    assert np.all(np.isnan(attitude.q_wxyz)) and attitude.thrust == pytest.approx(0.4)
    np.testing.assert_allclose(attitude.w_frd_rad_s, (0.5, 0.0, 0.0))
