"""A test flight's ending, duration and progress from deploy's report and the GCS track
(groundstation/outcome.py): hovering, circling and flying backwards score little of either,
a flight along the task does not, and nothing after the flight's own end is credited."""

import math

import numpy as np
import pytest

from flightstack.core.worlds import make_world
from groundstation.flighttrack import Track
from groundstation.outcome import outcome, survived

TAKEOVER_USEC = 3_150_000
CAP_S = 120.0
FOREST = make_world("forest", 100_000)


def report(end: str, duration_s: float, crash_text: str | None = None,
           crash_usec: int = 0) -> dict:
    """A deploy summary's fields the evaluator reads: the first flight and the crash."""
    crash = None if crash_text is None else {"text": crash_text, "time_usec": crash_usec}
    return {"end_reason": end, "crash": crash, "takeover": {"time_usec": TAKEOVER_USEC},
            "flights": [{"takeover_time_usec": TAKEOVER_USEC, "end": end,
                         "duration_s": duration_s}]}


def track(p_ne, t=None) -> Track:
    """A 10 Hz track at 1.5 m altitude through the given horizontal positions."""
    p_ne = np.asarray(p_ne, dtype=float)
    t = np.arange(len(p_ne)) * 0.1 if t is None else t
    p = np.column_stack([p_ne, np.full(len(p_ne), -1.5)])
    v = np.gradient(p, t, axis=0) if len(t) > 1 else np.zeros_like(p)
    return Track(t, p, v)


T = np.arange(0.0, CAP_S + 0.05, 0.1)


def test_a_flight_along_the_task_to_the_cap_scores_its_duration_and_progress():
    o = outcome(report("max-duration", CAP_S), track(np.column_stack([1.4 * T, 0 * T])),
                FOREST, CAP_S)
    assert o.ending == "reached the cap" and o.duration_s == pytest.approx(CAP_S)
    assert o.progress_m == pytest.approx(1.4 * CAP_S, rel=1e-3)
    assert o.along_task_share == pytest.approx(1.4 / 1.5, rel=1e-3)
    assert survived(o, 60.0)


@pytest.mark.parametrize("name, path", [
    ("hovers", np.zeros((len(T), 2))),
    ("circles", np.column_stack([3 * np.sin(0.5 * T), 3 - 3 * np.cos(0.5 * T)])),
    ("flies backwards", np.column_stack([-1.5 * T, 0 * T])),
])
def test_hovering_circling_and_flying_backwards_stall_with_little_duration_or_progress(
        name, path):
    o = outcome(report("max-duration", CAP_S), track(path), FOREST, CAP_S)
    assert o.ending == "stalled", name
    assert o.duration_s < 5.0 and o.progress_m < 5.0, name
    assert not survived(o, 10.0), name


def test_a_flight_that_stops_ends_where_its_last_ten_slow_seconds_began():
    path = np.column_stack([np.minimum(1.5 * T, 45.0), 0 * T])  # stops after 30 s
    o = outcome(report("max-duration", CAP_S), track(path), FOREST, CAP_S)
    assert o.ending == "stalled"
    assert o.duration_s == pytest.approx(25.0, abs=0.11)  # (45 - 7.5) / 1.5
    assert o.progress_m == pytest.approx(37.5, abs=0.2)


def test_a_crash_is_timed_by_the_vehicles_report_and_named_by_what_was_hit():
    text = "CRASH: hit an obstacle at n=20.85 e=0.29 alt=0.64 t=17.10 s"
    tree_world = make_world("cylinder")
    o = outcome(report("crash", 14.0, text, 17_150_000),
                track(np.column_stack([1.5 * T, 0 * T])), tree_world, CAP_S)
    assert o.crashed and o.ending == "tree" and o.crash_text == text
    assert o.duration_s == pytest.approx(17.10 - 3.15)  # the text's t, not the frame's stamp
    assert o.progress_m == pytest.approx(1.5 * (17.10 - 3.15), abs=0.2)


def test_the_watchdogs_land_ends_the_flight_and_nothing_after_it_is_credited():
    path = np.column_stack([1.5 * T, 0 * T])
    o = outcome(report("watchdog-land", 20.0), track(path), FOREST, CAP_S)
    assert o.ending == "watchdog LAND" and o.duration_s == pytest.approx(20.0)
    assert o.progress_m == pytest.approx(30.0, abs=0.2)
    assert o.path_length_m == pytest.approx(30.0, abs=0.2)
    left = outcome(report("left-offboard", 12.5), track(path), FOREST, CAP_S)
    assert left.ending == "left OFFBOARD" and left.duration_s == pytest.approx(12.5)


def test_a_run_without_a_takeover_scores_nothing():
    none = {"end_reason": "takeover-refused", "crash": None, "takeover": None, "flights": []}
    o = outcome(none, track(np.zeros((0, 2)), np.zeros(0)), FOREST, CAP_S)
    assert o.ending == "no takeover" and o.duration_s == 0.0 and o.progress_m == 0.0
    assert math.isnan(o.altitude_min_m)
