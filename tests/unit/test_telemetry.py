"""Stream schedules: PX4-like rates in simulated time, changed by SET_MESSAGE_INTERVAL."""

import math

from flightstack.core.wire import ONBOARD_ALLOWED
from flightstack.mavlink.streams import API_ONBOARD_STREAMS_HZ, GCS_STREAMS_HZ, StreamSchedule


def count_over(schedule, seconds, dt=0.05):
    """How often each stream is due over ``seconds`` of 0.05 s steps."""
    counts = {}
    for k in range(round(seconds / dt)):
        for name in schedule.due(round(k * dt, 9)):
            counts[name] = counts.get(name, 0) + 1
    return counts


def test_default_rates_are_kept_in_simulated_time():
    counts = count_over(StreamSchedule(GCS_STREAMS_HZ), 20.0)
    assert counts["HEARTBEAT"] == 20
    assert counts["ATTITUDE"] == 200
    assert counts["GLOBAL_POSITION_INT"] == 100
    assert counts["HOME_POSITION"] == 10


def test_set_interval_changes_disables_and_restores():
    schedule = StreamSchedule({"HEARTBEAT": 1.0, "ATTITUDE": 10.0})
    count_over(schedule, 1.0)
    schedule.set_interval("ODOMETRY", 0.1)
    schedule.set_interval("ATTITUDE", math.inf)
    later = {}
    for k in range(20, 60):
        for name in schedule.due(round(k * 0.05, 9)):
            later[name] = later.get(name, 0) + 1
    assert "ATTITUDE" not in later and later["ODOMETRY"] == 20 and later["HEARTBEAT"] == 2
    schedule.set_interval("ATTITUDE", None)
    assert "ATTITUDE" in schedule.due(3.0)


def test_onboard_streams_carry_no_position():
    assert set(API_ONBOARD_STREAMS_HZ) <= ONBOARD_ALLOWED
    assert not {"LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "ODOMETRY",
                "HOME_POSITION", "GPS_RAW_INT"} & ONBOARD_ALLOWED
