"""The control allocation (flightstack/autopilot/allocation.py): PX4's pseudo-inverse over the
airframe's rotors, its desaturation with and without airmode, and CA_FAILURE_MODE's removal of
a failed motor and its opposite.

Reference values by hand: the hover thrust m g over N rotors is sqrt(m g / (N k_f)) each; a
torque the allocation gives is the torque asked for (M @ w^2); PX4's hexarotor X numbering
puts rotor i + 3 opposite rotor i; the quad-X pairs front-right with back-left.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.autopilot.allocation import (
    AIRMODE_DISABLED,
    CLIP,
    ControlAllocator,
    allocation_matrix,
    effectiveness,
    opposite_rotor,
)
from flightstack.autopilot.cascade import CascadedController, Setpoint
from flightstack.core.params import airframe_params, iris_plus

IRIS = iris_plus()
HEX = airframe_params("hex")
WEIGHT_HEX_N = HEX.mass_kg * HEX.gravity_m_s2


def test_the_quads_allocation_is_the_exact_inverse():
    m = effectiveness(IRIS)
    assert m.shape == (4, 4)
    assert allocation_matrix(m)[1] is False
    np.testing.assert_array_equal(allocation_matrix(m)[0], np.linalg.inv(m))
    weight = IRIS.mass_kg * IRIS.gravity_m_s2
    np.testing.assert_allclose(ControlAllocator(IRIS).mix(weight, np.zeros(3)),
                               IRIS.hover_speed_rad_s, rtol=1e-12)


def test_the_hexarotors_allocation_is_the_pseudo_inverse():
    m = effectiveness(HEX)
    assert m.shape == (4, 6)
    mix, yaw_lost = allocation_matrix(m)
    assert not yaw_lost
    np.testing.assert_allclose(mix, np.linalg.pinv(m), rtol=1e-9, atol=1e-3)
    np.testing.assert_allclose(m @ mix, np.eye(4), atol=1e-9)
    allocator = ControlAllocator(HEX)
    np.testing.assert_allclose(allocator.mix(WEIGHT_HEX_N, np.zeros(3)), HEX.hover_speed_rad_s,
                               rtol=1e-12)
    wrench = np.array([WEIGHT_HEX_N, 0.3, -0.2, 0.05])
    speeds = allocator.mix(wrench[0], wrench[1:])
    np.testing.assert_allclose(m @ speeds ** 2, wrench, rtol=1e-9, atol=1e-12)


def test_opposite_rotors():
    assert [opposite_rotor(HEX, i) for i in range(6)] == [3, 4, 5, 0, 1, 2]
    assert [opposite_rotor(IRIS, i) for i in range(4)] == [1, 0, 3, 2]


def test_a_failed_motor_and_its_opposite_leave_the_allocation():
    allocator = ControlAllocator(HEX)
    failed = (True,) + (False,) * 5
    said = allocator.update(1, failed)
    assert said == "Removing motor 1 from allocation, stopping its opposite motor 4"
    assert allocator.removed == (True, False, False, True, False, False)
    speeds = allocator.mix(WEIGHT_HEX_N, np.zeros(3))
    four = math.sqrt(WEIGHT_HEX_N / (4 * HEX.thrust_coefficient))
    np.testing.assert_allclose(speeds[[1, 2, 4, 5]], four, rtol=1e-9)
    np.testing.assert_allclose(speeds[[0, 3]], HEX.min_speed_rad_s)  # stopped by the step
    # Rotors 2 and 5 turn one way, 3 and 6 the other, in opposite pairs: their yaw is
    # k_m / L (0.1) of their roll less 1.5 k_m / (L cos 30 deg) (0.17) of their pitch, so yaw
    # is given up and the rest flown exactly.
    assert allocator.yaw_lost
    kept = effectiveness(HEX)[:, [1, 2, 4, 5]]
    for yaw in (0.0, -0.03, 2.0):
        speeds = allocator.mix(WEIGHT_HEX_N, np.array([0.2, 0.1, yaw]))
        np.testing.assert_allclose((kept @ speeds[[1, 2, 4, 5]] ** 2)[:3],
                                   [WEIGHT_HEX_N, 0.2, 0.1], rtol=1e-9)
        assert (kept @ speeds[[1, 2, 4, 5]] ** 2)[3] == pytest.approx(
            0.1 * 0.2 - 0.03 / 0.1732 * 0.1, rel=1e-9)
    assert allocator.update(1, failed) == ""  # handled already
    assert allocator.update(1, (True, True) + (False,) * 4) == ""  # only the first one
    assert allocator.update(1, (False,) * 6) == "Restoring all motors"
    assert allocator.removed == (False,) * 6 and not allocator.yaw_lost
    np.testing.assert_allclose(allocator.mix(WEIGHT_HEX_N, np.zeros(3)), HEX.hover_speed_rad_s,
                               rtol=1e-12)


def test_ignore_mode_and_several_failures_change_nothing():
    allocator = ControlAllocator(HEX)
    assert allocator.update(0, (True,) + (False,) * 5) == ""
    assert allocator.update(1, (True, False, True, False, False, False)) == ""
    assert allocator.removed == (False,) * 6


@pytest.mark.parametrize("airframe", [IRIS, HEX])
def test_the_cascade_hovers_any_airframe(airframe):
    x = np.zeros(13)
    x[2], x[6] = -2.0, 1.0
    controller = CascadedController(airframe)
    speeds = controller.rotor_speeds(x, Setpoint(np.array([0.0, 0.0, -2.0]), 0.0))
    assert speeds.shape == (airframe.rotor_count,)
    np.testing.assert_allclose(speeds, airframe.hover_speed_rad_s, rtol=1e-9)


def test_airmode_moves_the_thrust_to_keep_roll_and_pitch():
    """At low thrust a large roll torque drives rotors below their limit: clipped, the torque
    is lost; with MC_AIRMODE 1 the thrust rises until every rotor is within its limits and
    the torque is flown as asked."""
    allocator = ControlAllocator(HEX)
    kept = effectiveness(HEX)
    low_thrust, roll = 3.0, np.array([0.9, 0.0, 0.0])
    clipped = kept @ allocator.mix(low_thrust, roll) ** 2
    assert clipped[1] < 0.8 * roll[0]
    allocator.airmode = 1
    speeds = allocator.mix(low_thrust, roll)
    assert np.all(speeds >= HEX.min_speed_rad_s - 1e-9)
    flown = kept @ speeds ** 2
    assert flown[1] == pytest.approx(roll[0], rel=1e-6)
    assert flown[0] > low_thrust  # the thrust paid for it
    high = allocator.mix(40.0, roll)  # near full thrust: lowered instead
    assert np.all(high <= HEX.max_speed_rad_s + 1e-9)
    assert (kept @ high ** 2)[1] == pytest.approx(roll[0], rel=1e-6)


def test_without_airmode_yaw_gives_way_to_roll_and_the_thrust_is_only_lowered():
    """MC_AIRMODE 0, PX4's default: a yaw torque beyond what the rotors have around hover is
    reduced, not the roll (clipped, the roll even comes out with the wrong sign: a full yaw
    stick that tips the vehicle over); near full thrust the thrust is lowered to keep the
    torque; at low thrust, where airmode would raise the thrust, the roll is reduced and the
    thrust stays as asked."""
    kept = effectiveness(IRIS)
    weight_n = IRIS.mass_kg * IRIS.gravity_m_s2
    allocator = ControlAllocator(IRIS)
    assert allocator.airmode == CLIP  # the ground station's cascade, until the vehicle sets it
    roll_and_much_yaw = np.array([0.3, 0.0, 2.0])
    clipped = kept @ allocator.mix(weight_n, roll_and_much_yaw) ** 2
    assert clipped[1] < 0.0
    allocator.airmode = AIRMODE_DISABLED
    flown = kept @ allocator.mix(weight_n, roll_and_much_yaw) ** 2
    assert 0.8 * 0.3 < flown[1] <= 0.3 + 1e-9 and abs(flown[2]) < 1e-9
    assert 0.0 < flown[3] < 1.0  # yaw: what the rotors had left
    near_full = 0.95 * 4 * IRIS.thrust_coefficient * IRIS.max_speed_rad_s ** 2
    torque = np.array([0.5, 0.3, 0.2])
    flown = kept @ allocator.mix(near_full, torque) ** 2
    np.testing.assert_allclose(flown[1:], torque, rtol=1e-6)
    assert flown[0] < 0.9 * near_full
    low_thrust, roll = 0.3 * weight_n, np.array([1.0, 0.0, 0.0])
    speeds = allocator.mix(low_thrust, roll)
    assert np.all(speeds >= IRIS.min_speed_rad_s - 1e-9)
    flown = kept @ speeds ** 2
    assert flown[0] == pytest.approx(low_thrust, rel=1e-9) and 0.5 < flown[1] < 1.0
