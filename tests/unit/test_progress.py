"""Progress along a task's course and the stall rule (flightstack/core/progress.py)."""

import numpy as np
import pytest

from flightstack.core import progress
from flightstack.core.worlds import make_world, winding_centreline_ne_m


def test_progress_in_the_forest_is_the_distance_made_good_north():
    forest = make_world("forest", 100_000)
    p = np.array([[0.0, 0.0], [10.0, 3.0], [-4.0, -2.0]])
    np.testing.assert_allclose(progress.progress_m(forest, p), [0.0, 10.0, -4.0], atol=1e-9)


def test_progress_in_the_winding_hallway_is_the_distance_down_its_centreline():
    seed = 100_003
    hallway = make_world("winding-hallway", seed)
    centre = winding_centreline_ne_m(seed)
    # points on the centreline, 5 m apart: progress grows by the arc length, not by north
    along = progress.progress_m(hallway, centre[1:12])
    arc = np.cumsum(np.hypot(*np.diff(centre[:12], axis=0).T))
    np.testing.assert_allclose(along, arc - 1.5, atol=1e-6)  # the start: 1.5 m in
    assert along[-1] > centre[11, 0] - 1.0  # at least the northing, more where it turns


def test_a_flight_that_keeps_going_never_stalls():
    t = np.arange(0.0, 120.0, 0.1)
    assert progress.stall_time_s(t, 0.8 * t, 1.5) is None  # 0.8 m/s: above half of 1.5


def test_a_flight_that_stops_stalls_ten_seconds_after_it_stopped():
    t = np.arange(0.0, 60.0, 0.1)
    x = np.minimum(1.5 * t, 30.0)  # stops after 20 s, 30 m
    stall = progress.stall_time_s(t, x, 1.5)
    # over [t - 10, t] it made less than 7.5 m once t - 10 > 20 - 7.5 / 1.5 = 15
    assert stall == pytest.approx(25.0, abs=0.11)


def test_no_stall_can_be_judged_before_the_window_has_passed():
    t = np.arange(0.0, 9.9, 0.1)
    assert progress.stall_time_s(t, 0.0 * t, 1.5) is None
