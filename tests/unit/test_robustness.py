"""The robustness sweep's bookkeeping: the grid, the start states, the survival shares."""

import math

import pytest

from flightstack.core.worlds import make_world
from groundstation.robustness import GridStart, grid, summarize, table


def test_the_grid_holds_every_combination_once():
    starts = grid([0.0, 1.5], [1.0, 2.0], [-20.0, 0.0, 20.0], [0.0])
    assert len(starts) == 12 and len(set(starts)) == 12
    assert starts[0] == GridStart(0.0, 1.0, -20.0, 0.0)


def test_a_grid_start_is_turned_from_the_task_direction_at_its_speed_and_height():
    start = GridStart(2.0, 1.0, 20.0, 0.3).start_state(make_world("forest"))
    assert start.p_ned_m == (0.0, 0.0, -1.0)
    assert start.yaw_rad == pytest.approx(math.radians(20.0))  # the forest's task: north
    assert start.v_ned_m_s == pytest.approx((2.0 * math.cos(math.radians(20.0)),
                                             2.0 * math.sin(math.radians(20.0)), 0.3))


def test_survival_shares_per_axis_value_and_over_all_starts():
    starts = grid([0.0, 2.0], [1.5], [-20.0, 20.0], [0.0])
    durations = [5.0, 70.0, 12.0, 120.0]  # speed 0: 5, 70; speed 2: 12, 120
    summary = summarize(starts, durations)
    assert summary["all"] == {"survive_10s": 0.75, "survive_60s": 0.5,
                              "duration_mean_s": pytest.approx(51.75), "flights": 4}
    by_speed = summary["axes"]["speed_m_s"]
    assert by_speed["0"]["survive_10s"] == 0.5 and by_speed["2"]["survive_10s"] == 1.0
    assert by_speed["0"]["duration_mean_s"] == 37.5
    assert summary["axes"]["heading_deg"]["20"]["survive_60s"] == 1.0
    assert "altitude_m" not in summary["axes"]  # one value: not an axis of this sweep
    text = table(summary)
    assert "speed_m_s = 2" in text and "all starts" in text and "75%" in text
