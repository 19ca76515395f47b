"""The vehicle's own controller's integrators (flightstack/autopilot/cascade.py, VEHICLE_GAINS):
what they win back in the vehicle's own physics, where they stop winding, when they forget."""

from __future__ import annotations

import math

import numpy as np

from flightstack.autopilot.cascade import AttitudeSetpoint, CascadedController, Gains, Setpoint
from flightstack.autopilot.flightcontrol import CONTROL_SLICES, SLICE_S, VEHICLE_GAINS
from flightstack.core.layout import STATE
from flightstack.core.params import iris_plus
from flightstack.core.quaternion import quat_from_euler
from flightstack.core.worlds import make_world
from flightstack.sim.airframe import Vehicle

HOLD = Setpoint(np.array([0.0, 0.0, -10.0]), 0.0)
WEAK_ROTOR = 0.95
"""Rotor 1's speed share in the disturbance: a steady roll, pitch and yaw torque and a lack of
thrust the nominal model does not know of."""


def hover_state(v_down_m_s: float = 0.0) -> np.ndarray:
    x = np.zeros(13)
    x[STATE.p_ned] = HOLD.p_ned_m
    x[STATE.v_ned] = (0.0, 0.0, v_down_m_s)
    x[STATE.q_wxyz] = quat_from_euler(0.0, 0.0, 0.0)
    return x


def hold_with_weak_rotor(gains: Gains, seconds: float) -> tuple[np.ndarray, CascadedController]:
    """Hover at HOLD for a while with rotor 1 short of what it is told; the final state."""
    params = iris_plus()
    vehicle = Vehicle(params, make_world("empty"))
    vehicle.reset(HOLD.p_ned_m, 0.0)
    vehicle.release()
    controller = CascadedController(params, gains)
    controller.airborne = True
    for _ in range(int(round(seconds / SLICE_S))):
        speeds = controller.rotor_speeds(vehicle.x, HOLD)
        speeds[0] *= WEAK_ROTOR
        vehicle.step(vehicle.targets(speeds, params.min_speed_rad_s), True, SLICE_S, checks=1)
    assert not vehicle.crashed, vehicle.crash_reason
    return vehicle.x, controller


def airborne_controller() -> CascadedController:
    """The vehicle's own controller (VEHICLE_GAINS), its integrators running."""
    controller = CascadedController(iris_plus(), VEHICLE_GAINS)
    controller.airborne = True
    return controller


def test_a_steady_torque_and_lack_of_thrust_are_won_back():
    x, controller = hold_with_weak_rotor(VEHICLE_GAINS, 30.0)
    bare, _ = hold_with_weak_rotor(Gains(update_s=SLICE_S), 30.0)
    held = controller.integrals
    assert abs(bare[2] - HOLD.p_ned_m[2]) > 0.05, "without integrators the altitude sags"
    assert np.linalg.norm(bare[:2]) > 0.05, "without integrators the position is off"
    assert np.linalg.norm(x[:2]) < 0.02, x[:2]
    assert abs(x[2] - HOLD.p_ned_m[2]) < 0.02, x[2]
    assert held.climb_m_s2 < 0.0, "the climb integrator makes up for the lost thrust"
    assert np.linalg.norm(held.rate_rad_s[:2]) > 0.01, "the rate integrator holds the torque"
    assert np.linalg.norm(x[STATE.w_frd]) < 0.01


def test_the_climb_integrator_holds_while_the_thrust_is_at_a_limit():
    controller = airborne_controller()
    falling = hover_state(v_down_m_s=3.0)
    for _ in range(CONTROL_SLICES * 20):
        controller.rotor_speeds(falling, HOLD)
    assert controller.attitude_target.thrust >= 1.0, "full thrust asked"
    assert controller.integrals.climb_m_s2 == 0.0, "no winding up at full thrust"
    rising = hover_state(v_down_m_s=-4.0)
    for _ in range(CONTROL_SLICES * 20):
        controller.rotor_speeds(rising, HOLD)
    assert controller.integrals.climb_m_s2 == 0.0, "no winding down at the lowest thrust"
    sinking = hover_state(v_down_m_s=0.5)
    for _ in range(CONTROL_SLICES):
        controller.rotor_speeds(sinking, HOLD)
    assert controller.integrals.climb_m_s2 < 0.0, "within the limits it winds up"


def test_the_climb_integrator_stays_within_one_g():
    controller = airborne_controller()
    sinking = hover_state(v_down_m_s=0.3)
    for _ in range(CONTROL_SLICES * 400):
        controller.rotor_speeds(sinking, HOLD)
    assert controller.integrals.climb_m_s2 >= -iris_plus().gravity_m_s2


def test_the_rate_integrator_does_not_wind_into_torque_the_rotors_cannot_give():
    controller = airborne_controller()
    level = hover_state()
    roll = _rates(np.array([3.0, 0.0, 0.0]))
    for _ in range(CONTROL_SLICES * 20):
        controller.rotor_speeds_for_attitude(level, roll)
        if controller.allocator.unallocated[0] > 0.0:
            break
    assert controller.allocator.unallocated[0] > 0.0, "the roll asked is beyond the rotors"
    wound = controller.integrals.rate_rad_s[0]
    assert wound < VEHICLE_GAINS.rate_integral_limit_rad_s[0], "not held by its limit"
    for _ in range(CONTROL_SLICES * 20):
        controller.rotor_speeds_for_attitude(level, roll)
    assert controller.integrals.rate_rad_s[0] <= wound, "no winding beyond the rotors"
    controller.rotor_speeds_for_attitude(level, _rates(np.array([-3.0, 0.0, 0.0])))
    controller.rotor_speeds_for_attitude(level, _rates(np.array([-3.0, 0.0, 0.0])))
    assert controller.integrals.rate_rad_s[0] < wound, "it unwinds the other way"


def test_the_integrators_run_only_airborne_and_forget_on_reset():
    controller = CascadedController(iris_plus(), VEHICLE_GAINS)
    sinking = hover_state(v_down_m_s=0.5)
    for _ in range(CONTROL_SLICES * 4):
        controller.rotor_speeds(sinking, HOLD)
        controller.rotor_speeds_for_attitude(sinking, _rates(np.array([0.2, -0.2, 0.1])))
    assert controller.integrals.climb_m_s2 == 0.0 and not controller.integrals.rate_rad_s.any()
    controller.airborne = True
    for _ in range(CONTROL_SLICES * 4):
        controller.rotor_speeds(sinking, HOLD)
        controller.rotor_speeds_for_attitude(sinking, _rates(np.array([0.2, -0.2, 0.1])))
    assert controller.integrals.climb_m_s2 < 0.0 and controller.integrals.rate_rad_s.all()
    controller.airborne = False
    controller.rotor_speeds(sinking, HOLD)
    assert controller.integrals.climb_m_s2 == 0.0, "the ground resets the climb integrator"
    controller.reset_integrators()
    assert not controller.integrals.rate_rad_s.any()


def _rates(w_frd_rad_s: np.ndarray) -> AttitudeSetpoint:
    """An attitude setpoint of body rates alone at about hover thrust."""
    return AttitudeSetpoint(np.full(4, math.nan), w_frd_rad_s, 0.5)
