"""Quaternion helpers against known rotations and their own inverses (quaternion.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.core.quaternion import (
    quat_canonical,
    quat_conjugate,
    quat_error,
    quat_from_euler,
    quat_from_matrix,
    quat_from_rotvec,
    quat_multiply,
    quat_retract,
    quat_rotate,
    quat_to_euler,
    quat_to_matrix,
    quat_to_rotvec,
    rotvec_right_jacobian_inverse_into,
    tilt_angle,
)

EX, EY, EZ = np.eye(3)
S = math.sqrt(0.5)


def random_unit_quaternions(n, seed=0):
    """n random unit quaternions, either sign of w."""
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_identity():
    np.testing.assert_array_equal(quat_to_matrix(np.array([1.0, 0, 0, 0])), np.eye(3))


def test_90_deg_yaw_maps_body_x_to_east():
    q = np.array([S, 0.0, 0.0, S])  # +90 deg about NED down: nose from north to east
    np.testing.assert_allclose(quat_rotate(q, EX), EY, atol=1e-15)
    np.testing.assert_allclose(quat_rotate(q, EY), -EX, atol=1e-15)  # right wing points south
    np.testing.assert_allclose(quat_rotate(q, EZ), EZ, atol=1e-15)
    np.testing.assert_allclose(quat_from_euler(0.0, 0.0, math.pi / 2), q, atol=1e-15)


def test_pitch_up_points_nose_up():
    # +30 deg pitch (nose up): body x = (cos 30, 0, -sin 30) in NED (negative down = up).
    q = quat_from_euler(0.0, math.radians(30.0), 0.0)
    np.testing.assert_allclose(quat_rotate(q, EX), [math.sqrt(3) / 2, 0.0, -0.5], atol=1e-15)


def test_roll_right_drops_right_wing():
    # +30 deg roll (right wing down): body y = (0, cos 30, sin 30) in NED.
    q = quat_from_euler(math.radians(30.0), 0.0, 0.0)
    np.testing.assert_allclose(quat_rotate(q, EY), [0.0, math.sqrt(3) / 2, 0.5], atol=1e-15)


def test_matrix_is_orthonormal_and_multiplication_composes():
    for a, b in zip(random_unit_quaternions(5, 1), random_unit_quaternions(5, 2), strict=True):
        ra, rb = quat_to_matrix(a), quat_to_matrix(b)
        np.testing.assert_allclose(ra @ ra.T, np.eye(3), atol=1e-14)
        assert np.linalg.det(ra) == pytest.approx(1.0, abs=1e-14)
        np.testing.assert_allclose(quat_to_matrix(quat_multiply(a, b)), ra @ rb, atol=1e-14)
        np.testing.assert_allclose(quat_to_matrix(quat_conjugate(a)), ra.T, atol=1e-14)


def test_euler_is_yaw_then_pitch_then_roll():
    roll, pitch, yaw = 0.3, -0.4, 2.0
    rz = quat_from_rotvec(np.array([0.0, 0.0, yaw]))
    ry = quat_from_rotvec(np.array([0.0, pitch, 0.0]))
    rx = quat_from_rotvec(np.array([roll, 0.0, 0.0]))
    composed = quat_multiply(quat_multiply(rz, ry), rx)
    np.testing.assert_allclose(quat_from_euler(roll, pitch, yaw), composed, atol=1e-15)


@pytest.mark.parametrize("euler", [(0.0, 0.0, 0.0), (0.3, -0.4, 2.0), (-1.2, 1.3, -3.0),
                                   (3.0, 0.1, -0.1), (0.1, -1.5, 1.0)])
def test_euler_round_trip(euler):
    np.testing.assert_allclose(quat_to_euler(quat_from_euler(*euler)), euler, atol=1e-12)


def test_euler_of_negated_quaternion_is_the_same():
    q = quat_from_euler(0.3, -0.4, 2.0)
    np.testing.assert_allclose(quat_to_euler(-q), [0.3, -0.4, 2.0], atol=1e-12)


@pytest.mark.parametrize("rotvec", [(0.0, 0.0, 0.0), (1e-14, -2e-14, 0.0), (0.1, 0.2, -0.3),
                                    (0.0, 0.0, 3.0), (-2.0, 1.0, 0.5)])
def test_rotvec_exp_log_round_trip(rotvec):
    r = np.asarray(rotvec)
    q = quat_from_rotvec(r)
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_allclose(quat_to_rotvec(q), r, atol=1e-13)


def test_rotvec_by_hand():
    q = quat_from_rotvec(np.array([0.0, 0.0, math.pi / 2]))
    np.testing.assert_allclose(q, [S, 0.0, 0.0, S], atol=1e-15)
    # The log map picks the short way: a 270 deg yaw is -90 deg.
    q270 = np.array([math.cos(0.75 * math.pi), 0.0, 0.0, math.sin(0.75 * math.pi)])
    np.testing.assert_allclose(quat_to_rotvec(q270), [0.0, 0.0, -math.pi / 2], atol=1e-14)
    np.testing.assert_allclose(quat_to_rotvec(-q), [0.0, 0.0, math.pi / 2], atol=1e-15)


def test_quat_error_and_retract_are_inverse():
    refs = random_unit_quaternions(5, 3)
    rng = np.random.default_rng(4)
    for q_ref in refs:
        delta = rng.uniform(-1.0, 1.0, 3)
        q = quat_retract(q_ref, delta)
        np.testing.assert_allclose(quat_error(q, q_ref), delta, atol=1e-13)
    for q, q_ref in zip(random_unit_quaternions(5, 5), refs, strict=True):
        back = quat_retract(q_ref, quat_error(q, q_ref))
        np.testing.assert_allclose(quat_canonical(back), quat_canonical(q), atol=1e-13)


def test_quat_error_is_body_frame():
    # q = q_ref then a body yaw of 0.2: the error is (0, 0, 0.2) whatever q_ref is.
    q_ref = quat_from_euler(0.5, 0.2, 1.0)
    q = quat_multiply(q_ref, quat_from_euler(0.0, 0.0, 0.2))
    np.testing.assert_allclose(quat_error(q, q_ref), [0.0, 0.0, 0.2], atol=1e-14)
    np.testing.assert_allclose(quat_error(-q, q_ref), [0.0, 0.0, 0.2], atol=1e-14)


def test_quat_canonical():
    q = np.array([-0.5, 0.5, -0.5, 0.5])
    np.testing.assert_array_equal(quat_canonical(q), [0.5, -0.5, 0.5, -0.5])
    p = np.array([0.5, 0.5, -0.5, 0.5])
    out = quat_canonical(p)
    np.testing.assert_array_equal(out, p)
    out[0] = 9.0
    assert p[0] == 0.5  # a new array, not a view


def test_tilt_angle():
    assert tilt_angle(np.array([1.0, 0, 0, 0])) == 0.0
    assert tilt_angle(quat_from_euler(0.0, 0.0, 2.5)) == pytest.approx(0.0, abs=1e-7)
    assert tilt_angle(quat_from_euler(0.3, 0.0, 1.0)) == pytest.approx(0.3, abs=1e-12)
    assert tilt_angle(quat_from_euler(0.0, -0.4, -2.0)) == pytest.approx(0.4, abs=1e-12)
    # Roll a then pitch b: cos(tilt) = cos a cos b.
    assert tilt_angle(quat_from_euler(0.3, 0.4, 0.0)) == pytest.approx(
        math.acos(math.cos(0.3) * math.cos(0.4)), abs=1e-12)
    assert tilt_angle(quat_from_euler(math.pi, 0.0, 0.0)) == pytest.approx(math.pi, abs=1e-7)


def test_quat_from_matrix_round_trip_every_branch():
    # Identity-like (trace > 0) and the three 180-degree branches (largest diagonal x, y, z).
    cases = [np.array([1.0, 0, 0, 0]), np.array([0.0, 1, 0, 0]), np.array([0.0, 0, 1, 0]),
             np.array([0.0, 0, 0, 1]), np.array([0.1, 0.9, 0.3, -0.2]),
             np.array([0.1, -0.2, 0.9, 0.3]), np.array([0.1, 0.3, -0.2, 0.9])]
    cases += list(random_unit_quaternions(20, 6))
    for q in cases:
        q = q / np.linalg.norm(q)
        out = quat_from_matrix(quat_to_matrix(q))
        assert out[0] >= 0
        np.testing.assert_allclose(out, quat_canonical(q), atol=1e-12)


@pytest.mark.parametrize("angle", [0.0, 3e-5, 0.3, 2.0, 3.1])
def test_right_jacobian_inverse_is_the_log_maps_derivative(angle):
    """log(exp(φ) exp(ε)) − φ ≈ J_r⁻¹(φ) ε, by central differences, on both sides of the
    series switch at θ = 1e-4 and close to π."""
    axis = np.array([0.3, -0.8, 0.52])
    phi = angle * axis / np.linalg.norm(axis)
    jac = np.empty((3, 3))
    rotvec_right_jacobian_inverse_into(phi[0], phi[1], phi[2], jac)
    h = 1e-6
    numeric = np.empty((3, 3))
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        plus = quat_to_rotvec(quat_multiply(quat_from_rotvec(phi), quat_from_rotvec(e)))
        minus = quat_to_rotvec(quat_multiply(quat_from_rotvec(phi),
                                                 quat_from_rotvec(-e)))
        numeric[:, k] = (plus - minus) / (2 * h)
    assert np.allclose(jac, numeric, atol=1e-6)
    if angle == 0.0:
        assert np.array_equal(jac, np.eye(3))


def test_right_jacobian_inverse_uses_the_series_below_its_switch():
    """Below θ = 1e-4 the [φ]×² term (about 1e-10 there, under any finite-difference
    tolerance) must carry c₂ ≈ 1/12: J_r⁻¹ − I − ½[φ]× = c₂ [φ]×²."""
    phi = 3e-5 * np.array([0.3, -0.8, 0.52]) / np.linalg.norm([0.3, -0.8, 0.52])
    jac = np.empty((3, 3))
    rotvec_right_jacobian_inverse_into(phi[0], phi[1], phi[2], jac)
    skew = np.array([[0.0, -phi[2], phi[1]], [phi[2], 0.0, -phi[0]], [-phi[1], phi[0], 0.0]])
    second = jac - np.eye(3) - 0.5 * skew
    assert np.allclose(second, skew @ skew / 12.0, rtol=1e-5, atol=1e-22)
