"""The N-rotor dynamics (core/multirotor.py) against the quad's kernels and closed forms, and
the hexarotor's parameters (core/data/hexarotor.toml: PX4's SIH hex).

Reference values: with the IRIS+'s four rotors the N-rotor kernels must give dynamics.py's
numbers; the hexarotor hovers at sqrt(m g / (6 k_f)), its rotor i sits at 30 + 60 i degrees
clockwise from the nose (PX4's SIH hex), a rotor's yaw reaction is spin k_m k_f w^2, and its
body drag is SIH's (sih.cpp: _Fa_E = -KDV v, _Ma_B = -KDW w_B; sih_params.yaml SIH_KDV 1.0,
SIH_KDW 0.025): with the rotors stopped a velocity decays as exp(-KDV t / m), a body rate about
one axis as exp(-KDW t / I).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from flightstack.core import dynamics, multirotor
from flightstack.core.errors import ConfigError
from flightstack.core.params import (
    P_KDV,
    P_KDW,
    P_ROTOR_SIZE,
    P_ROTORS,
    P_SIZE,
    airframe_params,
    iris_plus,
    model_error_pair,
    right_hand_rotors,
)
from flightstack.core.quaternion import quat_from_euler

IRIS = iris_plus()
HEX = airframe_params("hex")


def state(n, rotors, euler=(0.0, 0.0, 0.0), v_ned=(0.0, 0.0, 0.0), w_frd=(0.0, 0.0, 0.0),
          down_m=-50.0):
    """A (13 + n)-D vehicle state 50 m up."""
    s = np.zeros(13 + n)
    s[2] = down_m
    s[3:6] = v_ned
    s[6:10] = quat_from_euler(*euler)
    s[10:13] = w_frd
    s[13:] = rotors
    return s


def test_hexarotor_layout_is_px4s_sih_hex():
    assert HEX.rotor_count == 6
    for i, (x, y, z) in enumerate(HEX.rotor_positions_frd_m):
        bearing = math.degrees(math.atan2(y, x)) % 360.0
        assert bearing == pytest.approx(30.0 + 60.0 * i, abs=0.01)
        assert math.hypot(x, y) == pytest.approx(0.2, abs=1e-4)  # SIH_L_ROLL, SIH_L_PITCH
        assert z == pytest.approx(-0.023)
    assert HEX.rotor_spin == (1.0, -1.0, 1.0, -1.0, 1.0, -1.0)  # PX4's KM +, -, +, ...
    assert HEX.rotor_speed_scale == (1.0,) * 6
    assert right_hand_rotors(HEX) == [0, 1, 2]


def test_hexarotor_is_the_sih_hex_and_hovers_on_four_rotors():
    full_thrust_n = HEX.thrust_coefficient * HEX.max_speed_rad_s ** 2
    assert full_thrust_n == pytest.approx(5.0, rel=1e-4)  # SIH_T_MAX
    assert HEX.moment_constant_m * full_thrust_n == pytest.approx(0.1, rel=1e-4)  # SIH_Q_MAX
    assert (HEX.mass_kg, HEX.inertia_kg_m2) == (1.0, (0.025, 0.025, 0.03))  # SIH_MASS, SIH_I*
    assert HEX.time_constant_up_s == HEX.time_constant_down_s == 0.05  # SIH_T_TAU
    assert HEX.hover_speed_rad_s == pytest.approx(
        math.sqrt(1.0 * 9.80665 / (6 * 4.1322e-6)), rel=1e-12)
    four_rotor_share = HEX.mass_kg * HEX.gravity_m_s2 / (4 * full_thrust_n)
    assert four_rotor_share == pytest.approx(0.49, abs=0.01)


def test_unknown_airframe_names_the_choices():
    with pytest.raises(ConfigError, match="quad, hex"):
        airframe_params("octo")


def test_quad_kernels_refuse_other_rotor_counts():
    with pytest.raises(ConfigError, match="4 rotors, not 6"):
        HEX.packed()


def test_packed_rotors_layout():
    vec = HEX.packed_rotors()
    assert vec.shape == (P_ROTORS + 1 + 6 * P_ROTOR_SIZE,)
    assert (vec[P_KDV], vec[P_KDW]) == (1.0, 0.025)
    assert vec[P_ROTORS] == 6
    rotors = vec[P_ROTORS + 1:].reshape(6, P_ROTOR_SIZE)
    np.testing.assert_array_equal(rotors[:, 0:3], HEX.rotor_positions_frd_m)
    np.testing.assert_array_equal(rotors[:, 3], HEX.rotor_spin)
    np.testing.assert_array_equal(rotors[:, 4], 1.0)
    np.testing.assert_array_equal(IRIS.packed_rotors()[:P_SIZE - 3], np.where(
        np.arange(P_SIZE - 3) >= 13, 0.0, IRIS.packed()[:P_SIZE - 3]))


def test_hexarotor_has_sihs_body_drag_and_the_quad_none():
    assert HEX.body_drag_coefficient == 1.0  # SIH_KDV, N/(m/s)
    assert HEX.body_angular_drag_coefficient == 0.025  # SIH_KDW, N m/(rad/s)
    assert IRIS.body_drag_coefficient == IRIS.body_angular_drag_coefficient == 0.0
    assert IRIS.packed().shape == (P_SIZE,)  # the quad's kernels see no drag slots
    with pytest.raises(ConfigError, match="no body drag"):
        dataclasses.replace(IRIS, body_drag_coefficient=1.0).packed()


def test_body_drag_is_sihs_first_order_force_and_damper():
    v, w = np.array([2.0, -1.0, 0.5]), np.array([1.0, -2.0, 3.0])
    out = np.empty(19)
    multirotor.derivative(state(6, np.zeros(6), euler=(0.2, -0.1, 0.4), v_ned=v, w_frd=w),
                          np.zeros(6), HEX.packed_rotors(), False, False, out)
    drag = -1.0 * v / 1.0  # -KDV v / m
    np.testing.assert_allclose(out[3:6], drag + [0.0, 0.0, HEX.gravity_m_s2], rtol=1e-14)
    j = np.array(HEX.inertia_kg_m2)
    expected = (-0.025 * w - np.cross(w, j * w)) / j  # J^-1 (-KDW w - w x J w)
    np.testing.assert_allclose(out[10:13], expected, rtol=1e-14)


def test_coasting_hexarotor_decays_by_kdv_over_m_and_kdw_over_i():
    s = state(6, np.zeros(6), v_ned=(3.0, -2.0, 0.0))
    s = multirotor.integrate(s, np.zeros(6), HEX.packed_rotors(), 0.0025, 400, False, False)
    np.testing.assert_allclose(s[3:5], np.array([3.0, -2.0]) * math.exp(-1.0 / 1.0), rtol=1e-9)
    for axis, inertia in enumerate(HEX.inertia_kg_m2):
        w = np.zeros(3)
        w[axis] = 2.0
        s = multirotor.integrate(state(6, np.zeros(6), w_frd=w), np.zeros(6),
                                 HEX.packed_rotors(), 0.0025, 400, False, False)
        assert s[10 + axis] == pytest.approx(2.0 * math.exp(-0.025 * 1.0 / inertia), rel=1e-9)


@pytest.mark.parametrize("contact", [False, True])
def test_four_rotors_give_the_quads_derivative(contact):
    s = state(4, (700.0, 820.0, 760.0, 790.0), euler=(0.2, -0.1, 0.4), v_ned=(1.0, -0.5, 0.3),
              w_frd=(0.3, -0.2, 0.5), down_m=0.04 if contact else -50.0)
    target = np.array([900.0, 600.0, 750.0, 810.0])
    quad, rotors = np.empty(17), np.empty(17)
    dynamics.derivative(s, target, IRIS.packed(), True, contact, quad)
    multirotor.derivative(s, target, IRIS.packed_rotors(), True, contact, rotors)
    np.testing.assert_allclose(rotors, quad, rtol=1e-13, atol=1e-12)


def test_four_rotors_integrate_as_the_quad():
    s = state(4, (700.0, 820.0, 760.0, 790.0), euler=(0.1, 0.05, 0.3), v_ned=(2.0, 0.0, -0.5))
    target = np.array([900.0, 600.0, 750.0, 810.0])
    quad = dynamics.integrate(s, target, IRIS.packed(), 0.0025, 20, True, False)
    rotors = multirotor.integrate(s, target, IRIS.packed_rotors(), 0.0025, 20, True, False)
    np.testing.assert_allclose(rotors, quad, rtol=1e-12, atol=1e-12)


def test_hexarotor_hover_is_an_equilibrium():
    hover = HEX.hover_speed_rad_s
    out = np.empty(19)
    multirotor.derivative(state(6, (hover,) * 6), np.full(6, hover), HEX.packed_rotors(), True,
                          False, out)
    np.testing.assert_allclose(out, 0.0, atol=1e-12)


def test_one_rotor_yaws_by_its_reaction_torque():
    w = np.zeros(6)
    w[1] = 800.0  # clockwise seen from above: the body yaws counter-clockwise (negative FRD)
    out = np.empty(19)
    multirotor.derivative(state(6, w), w, HEX.packed_rotors(), False, False, out)
    assert out[12] == pytest.approx(-0.02 * 4.1322e-6 * 800.0 ** 2 / 0.03, rel=1e-12)
    # Rotor 2 (right, 90 deg) lifts the right side: a negative roll acceleration.
    assert out[10] == pytest.approx(-0.2 * 4.1322e-6 * 800.0 ** 2 / 0.025, rel=1e-9)


def test_motor_lag_and_targets():
    hover = HEX.hover_speed_rad_s
    target = np.empty(6)
    multirotor.rotor_targets_into(np.array([50.0, 2000.0, 700.0, 700.0, 700.0, 700.0]),
                                  HEX.packed_rotors(), 100.0, target)
    np.testing.assert_array_equal(target, [100.0, 1100.0, 700.0, 700.0, 700.0, 700.0])
    s = multirotor.integrate(state(6, (hover,) * 6), np.full(6, hover + 100.0),
                             HEX.packed_rotors(), 0.0005, 100, True, False)
    expected = hover + 100.0 * (1.0 - math.exp(-0.05 / 0.05))
    np.testing.assert_allclose(s[13:], expected, rtol=1e-6)


def test_model_errors_apply_to_the_hexarotor():
    true, nominal = model_error_pair("rotor-bias", HEX)
    assert true.rotor_speed_scale == (1.08, 1.08, 1.08, 1.0, 1.0, 1.0)
    assert nominal == HEX
    target = np.empty(6)
    multirotor.rotor_targets_into(np.full(6, 500.0), true.packed_rotors(), 100.0, target)
    np.testing.assert_allclose(target, [540.0] * 3 + [500.0] * 3)


# ---- the hexarotor in the simulation ------------------------------------------------------

def hex_simulation(noise=0.0):
    """A Simulation of the hexarotor in the empty world with exact (or noisy) sensors."""
    from flightstack.core.worlds import make_world
    from flightstack.sim.sensors import NoiseStd, Sensors
    from flightstack.sim.simulation import Simulation

    sensors = Sensors(np.random.default_rng(0), NoiseStd(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
                      488.0)
    return Simulation(HEX, make_world("empty"), sensors)


def test_hexarotor_simulation_hovers_and_senses_gravity():
    sim = hex_simulation()
    assert sim.place([0.0, 0.0, -3.0], 0.0) == ""
    sim.vehicle.release()
    hover = np.full(6, HEX.hover_speed_rad_s)
    for _ in range(40):
        result = sim.motor_step(hover, HEX.min_speed_rad_s, True)
        assert not result.crashed
    sim.sample()
    np.testing.assert_allclose(sim.vehicle.s[:3], [0.0, 0.0, -3.0], atol=1e-9)
    np.testing.assert_allclose(sim.frame.specific_force_frd_m_s2, [0.0, 0.0, -HEX.gravity_m_s2],
                               atol=1e-9)
    assert sim.vehicle.s.shape == (19,) and sim.targets.shape == (6,)


def test_hexarotor_with_a_rotor_off_rolls_and_falls():
    sim = hex_simulation()
    sim.place([0.0, 0.0, -20.0], 0.0)
    sim.vehicle.release()
    failed = (True, False, False, False, False, False)
    for _ in range(10):
        sim.motor_step(np.full(6, HEX.hover_speed_rad_s), HEX.min_speed_rad_s, True, failed)
    s = sim.vehicle.s
    assert s[13] < 1.0  # motor 1 spun down
    assert s[5] > 0.5 and s[10] > 1.0 and s[11] < -0.5  # sinks, rolls right, pitches down
