"""Signed distance, its gradient and ray casting against hand-computed cases (geometry.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.core.geometry import (
    cast_rays,
    laser_directions_body,
    signed_distance,
    signed_distance_gradient,
    signed_distance_many,
)

NO_CYLINDERS = np.empty((0, 4))
NO_WALLS = np.empty((0, 6))
ONE_CYLINDER = np.array([[5.0, 0.0, 0.5, 4.0]])
"""r 0.5 m, h 4 m, at north 5: the paper's cylinder task."""
NORTH_WALL = np.array([[5.0, -10.0, 5.0, 10.0, 3.0, 0.2]])
"""A wall along east at north 5, 0.2 m thick (faces at north 4.9 and 5.1), 3 m high."""
DIAGONAL_WALL = np.array([[0.0, 6.0, 6.0, 0.0, 3.0, 0.2]])
"""A wall on the line north + east = 6, 0.2 m thick."""


def ray(origin, direction, cylinders=NO_CYLINDERS, walls=NO_WALLS, ceiling_m=np.inf,
        include_ground=True, max_range_m=50.0):
    """Range of one ray (direction normalized here)."""
    d = np.asarray(direction, dtype=np.float64)
    out = np.empty(1)
    cast_rays(np.asarray(origin, dtype=np.float64), (d / np.linalg.norm(d))[None, :],
              cylinders, walls, ceiling_m, include_ground, max_range_m, out)
    return out[0]


def sd(point, cylinders=NO_CYLINDERS, walls=NO_WALLS, ceiling_m=np.inf, include_ground=False):
    """Signed distance of one point."""
    return signed_distance(np.asarray(point, dtype=np.float64), cylinders, walls, ceiling_m,
                           include_ground)


def test_ray_north_hits_cylinder_side():
    assert ray([0, 0, -1], [1, 0, 0], ONE_CYLINDER) == pytest.approx(4.5, abs=1e-12)


def test_ray_off_axis_hits_cylinder_at_chord():
    # Ray north at east 0.3: enters where north = 5 - sqrt(0.25 - 0.09) = 4.6.
    assert ray([0, 0.3, -1], [1, 0, 0], ONE_CYLINDER) == pytest.approx(4.6, abs=1e-12)


def test_ray_missing_cylinder_sideways_and_over_top():
    assert ray([0, 0, -1], [0, 1, 0], ONE_CYLINDER) == np.inf
    assert ray([0, 0.6, -1], [1, 0, 0], ONE_CYLINDER) == np.inf
    assert ray([0, 0, -5], [1, 0, 0], ONE_CYLINDER) == np.inf  # altitude 5 > height 4


def test_ray_climbing_passes_over_cylinder():
    # Climbing 1 m per 1 m from altitude 1: at north 4.5 it is at altitude 5.5 > 4.
    assert ray([0, 0, -1], [1, 0, -1], ONE_CYLINDER, include_ground=False) == np.inf


def test_ray_hits_top_cap_from_above():
    assert ray([5, 0.2, -6], [0, 0, 1], ONE_CYLINDER) == pytest.approx(2.0, abs=1e-12)
    # Slanted 45 degrees from (3, 0, alt 6) down to the cap centre (5, 0, alt 4): 2 sqrt 2.
    assert ray([3, 0, -6], [1, 0, 1], ONE_CYLINDER) == pytest.approx(2 * math.sqrt(2), abs=1e-12)


def test_ray_slanted_hits_side_below_top():
    # 20 degrees up from altitude 1: side at horizontal 4.5, altitude 1 + 4.5 tan 20 = 2.64.
    a = math.radians(20.0)
    got = ray([0, 0, -1], [math.cos(a), 0, -math.sin(a)], ONE_CYLINDER)
    assert got == pytest.approx(4.5 / math.cos(a), abs=1e-12)


def test_ray_nearest_of_several_and_max_range():
    two = np.array([[8.0, 0.0, 0.5, 4.0], [5.0, 0.0, 0.5, 4.0]])
    assert ray([0, 0, -1], [1, 0, 0], two) == pytest.approx(4.5, abs=1e-12)
    assert ray([0, 0, -1], [1, 0, 0], ONE_CYLINDER, max_range_m=4.0) == np.inf
    assert ray([0, 0, -1], [1, 0, 0], ONE_CYLINDER, max_range_m=4.5) == pytest.approx(4.5)
    # A long wall whose centre (3, -14) is far beyond range but whose end is near is still hit.
    long_wall = np.array([[3.0, -30.0, 3.0, 2.0, 3.0, 0.2]])
    assert ray([0, 0, -1], [1, 0, 0], walls=long_wall, max_range_m=5.0) == pytest.approx(2.9)


def test_ray_starting_inside_obstacles_is_zero():
    assert ray([5, 0.1, -1], [1, 0, 0], ONE_CYLINDER) == 0.0
    assert ray([5.05, 3, -1], [0, 1, 0], walls=NORTH_WALL) == 0.0
    assert ray([0, 0, 0.5], [0, 0, -1]) == 0.0  # below the ground
    assert ray([0, 0, -5], [0, 0, 1], ceiling_m=4.0) == 0.0  # above the ceiling


def test_ray_wall_oblique_30_degrees():
    # Face at north 4.9; 30 degrees east of north: 4.9 / cos 30 = 5.6580.
    a = math.radians(30.0)
    got = ray([0, 0, -1], [math.cos(a), math.sin(a), 0], walls=NORTH_WALL)
    assert got == pytest.approx(4.9 / math.cos(a), abs=1e-12)


def test_ray_rotated_wall_at_45_degrees():
    # Near face: north + east = 6 - 0.1 sqrt 2; the ray north meets it at north 5.85858.
    got = ray([0, 0, -1], [1, 0, 0], walls=DIAGONAL_WALL)
    assert got == pytest.approx(6.0 - 0.1 * math.sqrt(2.0), abs=1e-12)


def test_ray_wall_end_face_top_and_over():
    short = np.array([[5.0, -1.0, 5.0, 1.0, 3.0, 0.2]])
    assert ray([5, -3, -1], [0, 1, 0], walls=short) == pytest.approx(2.0, abs=1e-12)
    assert ray([5, 0, -7], [0, 0, 1], walls=short) == pytest.approx(4.0, abs=1e-12)
    assert ray([0, 0, -3.5], [1, 0, 0], walls=short) == np.inf
    assert ray([0, 1.2, -1], [1, 0, 0], walls=short) == np.inf  # passes beside its end


def test_ray_ground_and_ceiling():
    assert ray([0, 0, -1], [0, 0, 1]) == pytest.approx(1.0)
    assert ray([0, 0, -1], [0, 0, 1], include_ground=False) == np.inf
    assert ray([0, 0, -1], [1, 0, 1]) == pytest.approx(math.sqrt(2.0))
    assert ray([0, 0, -1], [0, 0, -1], ceiling_m=4.0) == pytest.approx(3.0)
    assert ray([0, 0, -1], [1, 0, 0], ceiling_m=4.0) == np.inf


def test_cast_rays_fills_every_beam_of_a_fan():
    directions = laser_directions_body()
    out = np.full(30, -1.0)
    cast_rays(np.array([0.0, 0.0, -1.0]), directions, ONE_CYLINDER, NORTH_WALL, np.inf, True,
              5.0, out)
    # Beams 14 and 15 (-3.10 and +3.10 degrees) hit the cylinder:
    # 5 cos a - sqrt(0.25 - (5 sin a)^2) = 4.57228.
    a = math.radians(180.0 / 29.0 / 2.0)
    expected = 5.0 * math.cos(a) - math.sqrt(0.25 - (5.0 * math.sin(a)) ** 2)
    assert out[14] == pytest.approx(expected, abs=1e-9)
    assert out[15] == pytest.approx(expected, abs=1e-9)
    # Beam 13 (-9.31 deg) misses the cylinder and meets the wall at 4.9 / cos a = 4.9652.
    b = math.radians(-90.0 + 13 * 180.0 / 29.0)
    assert out[13] == pytest.approx(4.9 / math.cos(b), abs=1e-9)
    # Beams beyond 5 m report no hit; the side beams see nothing at all.
    assert out[0] == np.inf and out[29] == np.inf and out[10] == np.inf


def test_signed_distance_cylinder_cases():
    assert sd([0, 0, -1], ONE_CYLINDER) == pytest.approx(4.5)
    assert sd([5, 0.2, -1], ONE_CYLINDER) == pytest.approx(-0.3)  # 0.3 inside the side
    assert sd([5, 0, -3.9], ONE_CYLINDER) == pytest.approx(-0.1)  # 0.1 below the top
    assert sd([5, 0, -5], ONE_CYLINDER) == pytest.approx(1.0)  # 1 m above the top
    assert sd([5.8, 0, -4.4], ONE_CYLINDER) == pytest.approx(0.5)  # past the edge: (0.3, 0.4)


def test_signed_distance_wall_cases():
    assert sd([0, 0, -1], walls=NORTH_WALL) == pytest.approx(4.9)
    assert sd([5.05, 0, -1], walls=NORTH_WALL) == pytest.approx(-0.05)
    assert sd([5.4, 0, -3.3], walls=NORTH_WALL) == pytest.approx(math.hypot(0.3, 0.3))
    assert sd([5.0, 12.0, -1], walls=NORTH_WALL) == pytest.approx(2.0)  # beyond the east end
    assert sd([6.1, 13.0, -4.0], walls=NORTH_WALL) == pytest.approx(math.sqrt(1 + 9 + 1))
    assert sd([0, 0, -1], walls=DIAGONAL_WALL) == pytest.approx(6 / math.sqrt(2) - 0.1)


def test_signed_distance_ground_ceiling_and_empty():
    assert sd([100, 100, -1], include_ground=True) == pytest.approx(1.0)
    assert sd([100, 100, -3.5], ceiling_m=4.0, include_ground=True) == pytest.approx(0.5)
    assert sd([100, 100, -1], ONE_CYLINDER) == pytest.approx(math.hypot(95, 100) - 0.5)
    assert sd([0, 0, -1]) == np.inf


def test_signed_distance_many_takes_the_minimum():
    points = np.array([[0.0, 0.0, -1.0], [4.0, 0.0, -1.0], [2.0, 0.0, -1.0]])
    got = signed_distance_many(points, ONE_CYLINDER, NO_WALLS, np.inf, False)
    assert got == pytest.approx(0.5)


GRADIENT_CYLINDERS = ONE_CYLINDER
GRADIENT_WALLS = np.array([[5.0, 3.0, 5.0, 13.0, 3.0, 0.2], [0.0, 26.0, 6.0, 20.0, 3.0, 0.2]])
"""North 4.9..5.1 by east 3..13, and a diagonal wall on north + east = 26, both 3 m high."""
GRADIENT_POINTS = [
    ([0.0, 0.3, -1.0], False),  # outside the cylinder side
    ([5.1, 0.2, -1.0], False),  # inside, side nearest
    ([5.0, 0.05, -3.8], False),  # inside, top nearest
    ([5.0, 0.2, -5.0], False),  # above the top
    ([5.8, -0.3, -4.4], False),  # past the top edge
    ([3.0, 6.0, -2.0], False),  # outside the wall face
    ([5.04, 6.0, -1.0], False),  # inside the wall, face nearest
    ([5.03, 7.0, -2.95], False),  # inside the wall, top nearest
    ([5.4, 6.0, -3.3], False),  # past the wall's top edge
    ([6.1, 16.0, -4.0], False),  # past the wall's corner
    ([2.0, 22.0, -1.0], False),  # outside the diagonal wall
    ([30.0, 30.0, -0.5], True),  # ground nearest
    ([30.0, 30.0, -3.7], True),  # ceiling nearest
]


@pytest.mark.parametrize(("point", "planes"), GRADIENT_POINTS)
def test_gradient_matches_central_differences(point, planes):
    ceiling_m = 4.0 if planes else np.inf
    p = np.array(point)

    def f(q):
        return signed_distance(q, GRADIENT_CYLINDERS, GRADIENT_WALLS, ceiling_m, planes)

    grad = np.empty(3)
    d = signed_distance_gradient(p, GRADIENT_CYLINDERS, GRADIENT_WALLS, ceiling_m, planes, grad)
    assert d == f(p)
    h = 1e-6
    fd = np.array([(f(p + h * e) - f(p - h * e)) / (2 * h) for e in np.eye(3)])
    np.testing.assert_allclose(grad, fd, atol=1e-6)
    assert np.linalg.norm(grad) == pytest.approx(1.0)


def test_gradient_values_by_hand():
    grad = np.empty(3)
    signed_distance_gradient(np.array([5.8, 0.0, -4.4]), ONE_CYLINDER, NO_WALLS, np.inf, False,
                             grad)
    np.testing.assert_allclose(grad, [0.6, 0.0, -0.8], atol=1e-12)  # (0.3, 0.4) / 0.5
    d = signed_distance_gradient(np.array([0.0, 0.0, -1.0]), NO_CYLINDERS, DIAGONAL_WALL,
                                 np.inf, False, grad)
    assert d == pytest.approx(6 / math.sqrt(2) - 0.1)
    np.testing.assert_allclose(grad, [-math.sqrt(0.5), -math.sqrt(0.5), 0.0], atol=1e-12)


def test_laser_fan_directions():
    d = laser_directions_body()
    assert d.shape == (30, 3)
    np.testing.assert_allclose(d[0], [0.0, -1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(d[29], [0.0, 1.0, 0.0], atol=1e-15)
    a14 = math.radians(-90.0 + 14 * 180.0 / 29.0)  # -3.103 degrees: just left of the nose
    np.testing.assert_allclose(d[14], [math.cos(a14), math.sin(a14), 0.0], atol=1e-15)
    steps_deg = np.degrees(np.diff(np.arctan2(d[:, 1], d[:, 0])))
    np.testing.assert_allclose(steps_deg, 180.0 / 29.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-15)
