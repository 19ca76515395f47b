"""The deploy watchdog's checks: stale, mismatched and missing sensor stamps, old frames by the
wall clock, outages of the frames, non-finite network outputs."""

from __future__ import annotations

import math

from deploy import watchdog
from deploy.watchdog import STALE_NS, STALE_US, check_frame, check_output, check_wall_age

FRAME_US = 10_000_000


def sources(speed_us, attitude_us):
    return {"VISION_SPEED_ESTIMATE": speed_us, "ATTITUDE_QUATERNION": attitude_us}


def test_three_control_periods():
    assert STALE_US == 150_000 and STALE_NS == 150_000_000 and watchdog.PERIOD_US == 50_000


def test_same_step_and_up_to_three_periods_old_fly():
    assert check_frame(FRAME_US, sources(FRAME_US, FRAME_US)) is None
    assert check_frame(FRAME_US, sources(FRAME_US - STALE_US, FRAME_US - 50_000)) is None
    # ATTITUDE_QUATERNION is stamped in ms: a sub-ms difference is the same stamp
    assert check_frame(FRAME_US, sources(FRAME_US, FRAME_US + 999)) is None


def test_older_than_three_periods_is_stale():
    trip = check_frame(FRAME_US, sources(FRAME_US - STALE_US - 1, FRAME_US))
    assert trip.kind == "stale" and "VISION_SPEED_ESTIMATE 150 ms older" in trip.detail
    trip = check_frame(FRAME_US, sources(FRAME_US, FRAME_US - 200_000))
    assert trip.kind == "stale" and "ATTITUDE_QUATERNION 200 ms older" in trip.detail


def test_missing_is_stale_and_from_the_future_is_mismatched():
    assert check_frame(FRAME_US, sources(None, FRAME_US)).kind == "stale"
    trip = check_frame(FRAME_US, sources(FRAME_US, FRAME_US + 50_000))
    assert trip.kind == "mismatched" and "50 ms after its frame" in trip.detail
    assert check_frame(FRAME_US, sources(0, FRAME_US)).kind == "stale"


def test_wall_clock_age():
    assert check_wall_age(1_000, 1_000 + STALE_NS) is None
    trip = check_wall_age(1_000, 1_000 + STALE_NS + 1_000_000)
    assert trip.kind == "stale" and "151 ms ago" in trip.detail


def test_four_lost_frames_fly_on_and_five_are_an_outage():
    """The frame after four lost ones is due 250 ms after the last: late by up to 25 ms it is
    still no outage; the one after five lost ones (300 ms) always comes too late."""
    period_ns = watchdog.PERIOD_US * 1000
    assert watchdog.LOST_FRAMES_FLOWN == 4
    assert watchdog.check_outage(1_000, 1_000 + 5 * period_ns) is None
    assert watchdog.check_outage(1_000, 1_000 + 5 * period_ns + 25_000_000) is None
    trip = watchdog.check_outage(1_000, 1_000 + 6 * period_ns)
    assert trip.kind == "no-frame" and trip.detail == "no sensor frame for 300 ms (limit 275 ms)"


def test_nonfinite_outputs():
    assert check_output([600.0, 600.0, 600.0, 600.0]) is None
    for bad in (math.nan, math.inf, -math.inf):
        trip = check_output([600.0, bad, 600.0, 600.0])
        assert trip.kind == "nonfinite-output"
