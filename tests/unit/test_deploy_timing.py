"""The deploy loop's timing machinery: monotonic ns clock, µs summaries, nearest-rank p99."""

from __future__ import annotations

import random
import time

import pytest

from deploy.timing import CLOCK, CLOCK_NAME, LatencyRecorder, summarize_us


def test_the_clock_is_perf_counter_ns_and_monotonic():
    assert CLOCK is time.perf_counter_ns and CLOCK_NAME == "time.perf_counter_ns"
    assert time.get_clock_info("perf_counter").monotonic
    readings = [CLOCK() for _ in range(20_000)]
    assert all(isinstance(r, int) for r in readings[:10])
    assert all(b >= a for a, b in zip(readings, readings[1:], strict=False))


def test_known_samples_give_median_p99_max_in_microseconds():
    ns = [1000 * k for k in range(1, 101)]  # 1 .. 100 µs
    random.Random(3).shuffle(ns)
    assert summarize_us(ns) == {"count": 100, "median_us": 50.5, "p99_us": 99.0,
                                "max_us": 100.0}


def test_p99_is_the_nearest_rank():
    ns = list(range(1, 1001))  # 1000 samples of 1 .. 1000 ns
    assert summarize_us(ns)["p99_us"] == 0.990  # the 990th smallest
    ns = [5_000] * 98 + [7_000, 9_000]  # 100 samples: rank 99 is the 7 µs one
    summary = summarize_us(ns)
    assert summary["p99_us"] == 7.0 and summary["max_us"] == 9.0
    assert summary["median_us"] == 5.0
    assert summarize_us([2_000, 4_000, 9_000])["p99_us"] == 9.0  # rank ceil(2.97) = 3


def test_odd_count_median_and_sub_microsecond_units():
    assert summarize_us([1_500]) == {"count": 1, "median_us": 1.5, "p99_us": 1.5,
                                     "max_us": 1.5}
    assert summarize_us([300, 100, 200])["median_us"] == 0.2


def test_no_samples():
    assert summarize_us([]) == {"count": 0, "median_us": None, "p99_us": None,
                                "max_us": None}
    assert LatencyRecorder("x").summary_us()["count"] == 0


def test_recorder_counts_and_refuses_a_clock_running_backwards():
    recorder = LatencyRecorder("latency")
    recorder.add(100, 2_100)
    recorder.add(5_000, 5_000)
    assert recorder.count == 2
    with pytest.raises(ValueError, match="latency: end 10 ns before start 20 ns"):
        recorder.add(20, 10)
    assert recorder.count == 2
    assert recorder.summary_us() == {"count": 2, "median_us": 1.0, "p99_us": 2.0,
                                     "max_us": 2.0}


def test_a_measured_sleep_comes_out_in_microseconds():
    recorder = LatencyRecorder("sleep")
    for _ in range(3):
        start = CLOCK()
        time.sleep(0.002)
        recorder.add(start, CLOCK())
    summary = recorder.summary_us()
    assert summary["count"] == 3
    assert 2_000 <= summary["median_us"] <= summary["max_us"] < 1_000_000
