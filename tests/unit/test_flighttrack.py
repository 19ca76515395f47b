"""A test flight's figures from its track: sink rate, altitude range, path length, cause."""

import numpy as np
import pytest

from flightstack.core.worlds import make_world
from groundstation.flighttrack import Track, crash_cause, height_trend_text


def test_a_steadily_sinking_flight_has_its_sink_rate_range_and_length():
    t = np.linspace(0.0, 10.0, 101)
    p = np.column_stack([1.5 * t, 0.0 * t, -1.5 + 0.1 * t])  # 1.5 m/s north, 0.1 m/s down
    v = np.tile([1.5, 0.0, 0.1], (len(t), 1))
    track = Track(t, p, v)
    assert track.sink_rate_m_s == pytest.approx(0.1)
    assert track.altitude_range_m == pytest.approx((0.5, 1.5))
    assert track.path_length_m == pytest.approx(15.0)
    np.testing.assert_allclose(track.horizontal_speed_m_s, 1.5)
    climbing = Track(t, p * [1, 1, -1] - [0, 0, 3.0], v)
    assert climbing.sink_rate_m_s < 0


@pytest.mark.parametrize(("sink_rate_m_s", "words"), [
    (0.006, "sinks 6 mm/s"), (-0.006, "climbs 6 mm/s"), (0.029477, "sinks 29 mm/s"),
    (0.099, "sinks 99 mm/s"), (0.0996, "sinks 0.10 m/s"), (0.25, "sinks 0.25 m/s"),
    (-0.25, "climbs 0.25 m/s"), (-1.5, "climbs 1.50 m/s"), (0.0, "holds its height"),
    (-0.0004, "holds its height"), (float("nan"), "height trend unknown")])
def test_the_sink_rate_is_said_in_plain_words(sink_rate_m_s, words):
    """Negative sink rates climb (Track.sink_rate_m_s); mm/s below 0.1 m/s, m/s above."""
    assert height_trend_text(sink_rate_m_s) == words


def test_an_empty_track_has_no_figures_to_make_up():
    empty = Track(np.empty(0), np.empty((0, 3)), np.empty((0, 3)))
    assert empty.path_length_m == 0.0 and empty.sink_rate_m_s == 0.0
    assert all(np.isnan(empty.altitude_range_m))


def test_the_crash_cause_names_the_ground_a_tree_or_a_wall():
    forest, hallway = make_world("cylinder"), make_world("hallway")
    assert crash_cause("", forest, (0, 0, -1.5)) == "none"
    assert crash_cause("CRASH: hit the ground at 1.20 m/s at n=3.00 e=0.00 alt=0.05",
                       forest, (3.0, 0.0, -0.05)) == "ground"
    assert crash_cause("CRASH: hit an obstacle at n=4.40 e=0.10 alt=1.50", forest,
                       (4.4, 0.1, -1.5)) == "tree"
    assert crash_cause("CRASH: hit an obstacle at n=8.00 e=2.30 alt=1.50", hallway,
                       (8.0, 2.3, -1.5)) == "wall"
    assert crash_cause("CRASH: climbed above the obstacles (4.10 m)", hallway,
                       (8.0, 0.0, -4.1)) == "above the obstacles"
