"""The deploy benchmark's timing machinery: sample counts, ns -> µs, a monotonic clock, median
and p99 of known samples, the rows and the ratio row. Nothing here asserts a speed."""

import math
import time

import numpy as np
import pytest

from benchmarks import deploy
from benchmarks.stats import Row, percentile
from flightstack.core.errors import ConfigError


class ScriptedClock:
    """A fake clock returning the given nanosecond readings in turn; counts its reads."""

    def __init__(self, readings):
        self.readings = list(readings)
        self.reads = 0

    def __call__(self) -> int:
        self.reads += 1
        return self.readings.pop(0)


def test_sampler_times_each_call_once_after_the_warmup():
    calls = []
    clock = ScriptedClock([100, 250, 1000, 1001, 5000, 7500])
    samples = deploy.sample_latency_ns(lambda: calls.append(1), 3, warmup=4, clock=clock)
    assert samples.dtype == np.int64 and samples.shape == (3,)
    assert samples.tolist() == [150, 1, 2500]
    assert len(calls) == 7  # 4 untimed + 3 timed
    assert clock.reads == 6  # two reads per timed call, none during the warm-up


def test_sampler_refuses_a_clock_that_goes_backwards():
    with pytest.raises(ValueError, match="not monotonic"):
        deploy.sample_latency_ns(lambda: None, 2, clock=ScriptedClock([10, 20, 30, 25]))


def test_sampler_refuses_empty_counts():
    with pytest.raises(ValueError):
        deploy.sample_latency_ns(lambda: None, 0)
    with pytest.raises(ValueError):
        deploy.sample_latency_ns(lambda: None, 1, warmup=-1)


def test_default_clock_is_the_monotonic_nanosecond_perf_counter():
    info = time.get_clock_info("perf_counter")
    assert info.monotonic and not info.adjustable
    defaults = deploy.sample_latency_ns.__defaults__
    assert defaults[-1] is time.perf_counter_ns
    samples = deploy.sample_latency_ns(lambda: None, 500, warmup=10)
    assert samples.shape == (500,) and samples.dtype == np.int64 and (samples >= 0).all()


def test_real_sleep_is_measured_in_nanoseconds():
    # 2 ms of sleep must read as >= 2e6 ns: a seconds or µs clock would read 0.002 or 2000.
    samples = deploy.sample_latency_ns(lambda: time.sleep(0.002), 3)
    assert (samples >= 2_000_000).all()
    assert deploy.summarize_ns(samples).median_us >= 2000.0


def test_ns_to_us():
    assert deploy.ns_to_us(1500) == 1.5
    assert deploy.ns_to_us(np.array([0, 1, 999_000], dtype=np.int64)).tolist() == [0.0, 0.001,
                                                                                  999.0]


def test_summary_of_known_samples():
    ns = np.arange(1, 101, dtype=np.int64) * 1000  # 1 .. 100 µs
    summary = deploy.summarize_ns(np.random.default_rng(0).permutation(ns))
    assert summary.calls == 100
    assert summary.median_us == pytest.approx(50.5)
    assert summary.p99_us == pytest.approx(99.01)  # (100 - 1) * 0.99 = 98.01 -> 99 + 0.01
    assert summary.p99_us == pytest.approx(percentile(list(ns / 1000), 99))
    with pytest.raises(ValueError):
        deploy.summarize_ns([])


def test_one_outlier_moves_p99_not_the_median():
    ns = np.full(1000, 10_000, dtype=np.int64)
    ns[:20] = 5_000_000
    summary = deploy.summarize_ns(ns)
    assert summary.median_us == 10.0
    assert summary.p99_us == 5000.0


def test_interleaved_summaries_counts():
    counts = {"a": 0, "b": 0}

    def bump(name):
        def call():
            counts[name] += 1
        return call

    out = deploy.interleaved_summaries({"a": bump("a"), "b": bump("b")}, reps=3,
                                       calls_per_rep=50, warmup=7, rep_warmup=2)
    assert list(out) == ["a", "b"]
    assert [len(v) for v in out.values()] == [3, 3]
    assert all(s.calls == 50 for v in out.values() for s in v)
    assert counts == {"a": 7 + 3 * (2 + 50), "b": 7 + 3 * (2 + 50)}


def test_latency_rows_one_sample_per_repetition_in_us():
    summaries = [deploy.LatencySummary(8.0, 20.0, 100), deploy.LatencySummary(12.0, 30.0, 100),
                 deploy.LatencySummary(9.0, 25.0, 100)]
    median, p99 = deploy.latency_rows("m", summaries, "s", "n", target_us=10.0)
    assert (median.name, p99.name) == ("m: median", "m: p99")
    assert median.unit == p99.unit == "µs"
    assert median.samples == [8.0, 12.0, 9.0] and median.median == 9.0
    assert p99.samples == [20.0, 30.0, 25.0] and p99.median == 25.0
    assert median.ok is True and p99.ok is None


def test_ratio_row_is_median_over_median_in_one_unit():
    mpc_ms = Row("MPC", "ms", [1.2, 1.5, 2.0])
    policy_us = Row("policy", "µs", [14.0, 15.0, 16.0])  # three samples: no pairing with MPC's
    ratio = deploy.median_ratio_row("r", deploy.ms_row_as_us(mpc_ms), policy_us, target=100.0)
    assert ratio.unit == "x" and ratio.section == "ratio"
    assert ratio.samples == [pytest.approx(1500.0 / 15.0)]
    assert ratio.target == 100.0 and ratio.ok is True
    assert deploy.median_ratio_row("r", deploy.ms_row_as_us(mpc_ms), policy_us).ok is None
    with pytest.raises(ValueError):
        deploy.ms_row_as_us(policy_us)


def test_not_measured_row_has_no_figure_and_no_verdict():
    row = deploy.not_measured_row("deploy loop", "deploy/ missing", "s")
    assert row.name == "deploy loop: not measured: deploy/ missing"
    assert math.isnan(row.median) and row.ok is None and row.samples == []


def test_the_deploy_loop_figure_is_read_from_the_deploy_summary():
    summary = {"timing": {"clock": "time.perf_counter_ns", "message_in_to_command_out_us": {
        "count": 121, "median_us": 150.0, "p99_us": 400.0, "max_us": 900.0}}}
    assert deploy.loop_latency_from_timing(summary) == (150.0, 400.0, 121)


@pytest.mark.parametrize("summary", [
    {"other": 1},
    {"timing": {"inference_us": {"count": 1, "median_us": 1.0, "p99_us": 1.0}}},
    {"timing": {"message_in_to_command_out_us": {"count": 3, "median_us": 1.0}}},  # no p99
])
def test_a_deploy_summary_without_the_figure_is_refused(summary):
    with pytest.raises(ValueError, match="message_in_to_command_out_us"):
        deploy.loop_latency_from_timing(summary)


def test_config_counts_are_validated():
    with pytest.raises(ConfigError, match="reps"):
        deploy.DeployBenchConfig(reps=0)
    with pytest.raises(ConfigError, match="calls_per_rep"):
        deploy.DeployBenchConfig(calls_per_rep=0)
    with pytest.raises(ConfigError, match="warmup_calls"):
        deploy.DeployBenchConfig(warmup_calls=-1)
