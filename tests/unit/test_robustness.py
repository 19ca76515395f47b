"""The robustness sweep's bookkeeping: the grid, the start states, the survival shares."""

import math

import pytest

from flightstack.core.worlds import make_world
from groundstation.robustness import GridStart, describe, grid, summarize, table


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


def flight(duration_s: float, progress_m: float, early_m: float) -> dict:
    return {"duration_s": duration_s, "progress_m": progress_m, "progress_10s_m": early_m}


def test_survival_shares_per_axis_value_and_over_all_starts():
    starts = grid([0.0, 2.0], [1.5], [-20.0, 20.0], [0.0])
    # speed 0: 5 s, 70 s; speed 2: 12 s, 120 s
    flights = [flight(5.0, 4.0, 4.0), flight(70.0, 90.0, 12.0), flight(12.0, 18.0, 15.0),
               flight(120.0, 170.0, 15.0)]
    summary = summarize(starts, flights, 120.0, 1.5)
    assert summary["all"] == {"survive_10s": 0.75, "survive_60s": 0.5,
                              "progress_10s_m": pytest.approx(11.5),
                              "progress_10s_share": pytest.approx(11.5 / 15.0),
                              "duration_mean_s": pytest.approx(51.75),
                              "progress_mean_m": pytest.approx(70.5), "flights": 4}
    by_speed = summary["axes"]["speed_m_s"]
    assert by_speed["0"]["survive_10s"] == 0.5 and by_speed["2"]["survive_10s"] == 1.0
    assert by_speed["0"]["duration_mean_s"] == 37.5
    assert summary["axes"]["heading_deg"]["20"]["survive_60s"] == 1.0
    assert "altitude_m" not in summary["axes"]  # one value: not an axis of this sweep
    text = table(summary)
    assert "speed_m_s = 2" in text and "all starts" in text and "75%" in text
    assert "flying 60 s" in text


def test_a_sweep_shorter_than_a_survival_time_does_not_report_it():
    starts = grid([0.0, 2.0], [1.5], [0.0], [0.0])
    summary = summarize(starts, [flight(10.0, 14.0, 14.0)] * 2, 10.0, 1.5)
    assert "survive_60s" not in summary["all"] and summary["all"]["survive_10s"] == 1.0
    assert "60 s" not in table(summary)


def test_a_start_is_described_in_words_and_units():
    assert describe(GridStart(1.5, 2.0, 20.0, 0.0)) == \
        "1.5 m/s, 2 m up, heading +20°, vertical 0 m/s"
