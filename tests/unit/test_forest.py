"""The forest tests avoidance: random tree positions 5 m apart on average, no free lane."""

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from flightstack.core.forest import MIN_SPACING_M, PoissonDiscForest, tiles_touching
from flightstack.core.worlds import make_world

BODY_HALF_WIDTH_M = 0.235
"""Half the 0.47 m body: a trunk whose surface comes this close to the path is hit."""


def trees_in_square(seed: int, centre_ne_m, half_side_m: float) -> np.ndarray:
    world = make_world("forest", seed=seed)
    cylinders, _ = world.obstacles_near(*centre_ne_m, half_side_m * math.sqrt(2.0) + 6.0)
    return cylinders[:, :2]


@pytest.mark.parametrize("seed", [0, 7, 123])
def test_trees_are_five_metres_apart_on_average_with_a_hard_core(seed):
    centre = np.array([250.0, -130.0])
    trees = trees_in_square(seed, centre, 86.0)
    inner = trees[np.all(np.abs(trees - centre) <= 80.0, axis=1)]
    distance, _ = cKDTree(trees).query(inner, 2)
    nearest_m = distance[:, 1]
    assert nearest_m.mean() == pytest.approx(5.0, abs=0.15)  # paper §V-D: "5 m apart"
    assert nearest_m.min() >= MIN_SPACING_M  # across tile edges too: the square spans 256
    assert 0.024 < len(inner) / 160.0 ** 2 < 0.032  # trees per m²


def first_trunk_m(world, heading_deg: float, limit_m: float = 400.0) -> float:
    """Distance along a straight line from the start at which the body meets a trunk."""
    direction = np.array([math.cos(math.radians(heading_deg)), math.sin(math.radians(heading_deg))])
    for s in np.arange(0.0, limit_m, 0.25):
        n, e = s * direction
        cylinders, _ = world.obstacles_near(n, e, 2.0)
        if len(cylinders) and np.min(np.hypot(cylinders[:, 0] - n, cylinders[:, 1] - e)
                                     - cylinders[:, 2]) < BODY_HALF_WIDTH_M:
            return float(s)
    return math.inf


@pytest.mark.parametrize("heading_deg", [0.0, 20.0, 90.0])
def test_a_straight_flight_from_the_start_meets_a_trunk_within_tens_of_metres(heading_deg):
    # The old jittered grid kept a lane along east = 0 free for ever; no heading may have one.
    distances = [first_trunk_m(make_world("forest", seed=seed), heading_deg)
                 for seed in range(30)]
    assert max(distances) < 150.0
    assert np.median(distances) < 35.0


def test_tiles_are_the_same_whatever_order_they_are_computed_in():
    keys = tiles_touching(40.0, -25.0, 25.0)
    forward, backward = PoissonDiscForest(5), PoissonDiscForest(5)
    a = {key: forward.trees(*key) for key in keys}
    b = {key: backward.trees(*key) for key in reversed(keys)}
    for key in keys:
        np.testing.assert_array_equal(a[key], b[key])
    assert sum(len(t) for t in a.values()) > 20
