"""In-process policy flights: hover holds, a straight flight hits the cylinder, NaN is handled,
batches equal single flights, the policy sees observations only; the plots write PNGs."""

from __future__ import annotations

import json

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper

from flightstack.core.layout import LASER_MAX_RANGE_M, OBSERVATION
from flightstack.core.params import iris_plus
from flightstack.core.registry import WORLDS
from flightstack.core.scenario import resolve_scenario
from flightstack.core.worlds import make_world
from flightstack.plots import plot_progress, plot_top_down, progress_figure
from flightstack.sim.sensors import NoiseStd
from groundstation.conditions import conditions
from groundstation.episode import StartState
from training.inprocess import (
    evaluate_conditions,
    fly_batch,
    fly_policy,
    onnx_policy,
    sent_rotor_speeds,
)

PARAMS = iris_plus()
HOVER_RAD_S = PARAMS.hover_speed_rad_s
TOWARD_CYLINDER = StartState((3.5, 0.0, -1.5), 0.0, (1.5, 0.0, 0.0))
"""1.5 m/s north, 0.77 m of gap between the body's nose and the cylinder at north 5 m.

Open-loop hover does not keep the speed: rotor drag and the rolling moment pitch the
vehicle up and stop it within about 1 m, so the start must be this close to hit."""
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def hover(observations: np.ndarray) -> np.ndarray:
    """The hover speed sqrt(m g / 4 k_f) on every rotor, whatever is observed."""
    return np.full((len(observations), 4), HOVER_RAD_S)


def reacting(observations: np.ndarray) -> np.ndarray:
    """Hover plus terms in the sensed climb rate and the middle beam, computed column by
    column, so each row's output depends on that row alone (bit for bit, at any batch size)."""
    o = np.asarray(observations, dtype=np.float64)
    thrust = HOVER_RAD_S + 40.0 * o[:, 32] + 4.0 * (LASER_MAX_RANGE_M - o[:, 15])
    return np.repeat(thrust[:, None], 4, axis=1)


class Recorder:
    """A policy that keeps every call's positional and keyword arguments, then hovers."""

    def __init__(self):
        self.calls = []

    def __call__(self, *args, **kwargs):
        self.calls.append((args, kwargs))
        return hover(args[0])


def test_hover_holds_altitude_for_two_seconds():
    flight = fly_policy(hover, make_world("cylinder"), StartState((0.0, 0.0, -1.5)), 40, PARAMS)
    assert not flight.crashed and flight.crash_reason == ""
    assert flight.steps == 40 and flight.duration_s == pytest.approx(2.0)
    assert flight.positions.shape == (41, 3)
    assert flight.observations.shape == (40, 40) and flight.observations.dtype == np.float32
    assert flight.actions.shape == (40, 4)
    np.testing.assert_allclose(flight.actions, HOVER_RAD_S, rtol=1e-12)
    assert np.max(np.abs(flight.positions[:, 2] + 1.5)) < 0.02
    assert np.max(np.abs(flight.positions[:, :2])) < 0.02
    assert flight.nonfinite_actions == 0


def test_flying_north_hits_the_cylinder():
    flight = fly_policy(hover, make_world("cylinder"), TOWARD_CYLINDER, 150, PARAMS)
    assert flight.crashed
    assert flight.crash_reason.startswith("hit an obstacle")
    assert flight.steps < 30
    # Stopped at the cylinder's face (north 4.5 m) less the body's half length (0.235 m).
    assert 4.1 < flight.positions[-1, 0] < 4.5
    assert abs(flight.positions[-1, 2] + 1.5) < 0.1
    assert np.min(flight.observations[-1, OBSERVATION.ranges]) < 0.5


def test_nan_output_sends_hover_and_is_counted():
    def broken(observations):
        return np.full((len(observations), 4), np.nan)

    flight = fly_policy(broken, make_world("cylinder"), StartState((0.0, 0.0, -1.5)), 40, PARAMS)
    assert flight.nonfinite_actions == 40
    assert not flight.crashed
    np.testing.assert_allclose(flight.actions, HOVER_RAD_S)
    assert np.max(np.abs(flight.positions[:, 2] + 1.5)) < 0.02


def test_sent_rotor_speeds_replace_bad_rows_and_clamp():
    raw = np.array([[900.0, np.inf, 800.0, 800.0], [50.0, 2000.0, 700.0, 600.0]])
    speeds, nonfinite = sent_rotor_speeds(raw, 2, HOVER_RAD_S)
    assert list(nonfinite) == [True, False]
    np.testing.assert_array_equal(speeds[0], HOVER_RAD_S)
    np.testing.assert_array_equal(speeds[1], [100.0, 1100.0, 700.0, 600.0])
    with pytest.raises(ValueError, match="shape"):
        sent_rotor_speeds(np.zeros((2, 3)), 2, HOVER_RAD_S)
    with pytest.raises(ValueError, match="shape"):
        sent_rotor_speeds(np.zeros((1, 4)), 2, HOVER_RAD_S)


def test_batch_equals_flights_one_by_one():
    world = make_world("cylinder")
    starts = [TOWARD_CYLINDER, *conditions(WORLDS["cylinder"])[::6]]
    seeds = [11, 12, 13, 14]
    batch = fly_batch(reacting, world, starts, 40, PARAMS, seeds=seeds)
    single = [fly_policy(reacting, world, s, 40, PARAMS, seed=seed)
              for s, seed in zip(starts, seeds, strict=True)]
    assert batch[0].crashed and not any(f.crashed for f in batch[1:])
    for b, s in zip(batch, single, strict=True):
        assert (b.steps, b.crashed, b.crash_reason) == (s.steps, s.crashed, s.crash_reason)
        np.testing.assert_array_equal(b.states, s.states)
        np.testing.assert_array_equal(b.observations, s.observations)
        np.testing.assert_array_equal(b.actions, s.actions)
    # The seeds matter: the same start with another seed sees other noise.
    other = fly_policy(reacting, world, starts[1], 40, PARAMS, seed=99)
    assert not np.array_equal(other.observations, single[1].observations)


def test_policy_gets_only_observation_batches():
    recorder = Recorder()
    starts = [TOWARD_CYLINDER, *conditions(WORLDS["cylinder"])[:2]]
    flights = fly_batch(recorder, make_world("cylinder"), starts, 30, PARAMS)
    assert len(recorder.calls) == 30
    sizes = []
    for args, kwargs in recorder.calls:
        assert len(args) == 1 and kwargs == {}
        o = args[0]
        assert isinstance(o, np.ndarray) and o.dtype == np.float32
        assert o.ndim == 2 and o.shape[1] == OBSERVATION.size
        ranges = o[:, OBSERVATION.ranges]
        assert np.all((ranges >= 0.0) & (ranges <= LASER_MAX_RANGE_M))
        sizes.append(len(o))
    # The crashed flight drops out of the batch after its last step.
    assert sizes[0] == 3 and sizes[-1] == 2 and sizes.index(2) == flights[0].steps
    seen = np.concatenate([args[0][:1] for args, _ in recorder.calls[:flights[0].steps]])
    np.testing.assert_array_equal(seen, flights[0].observations)


def test_position_never_reaches_the_policy():
    """Without noise, far from obstacles, two places give the same observations."""
    exact = NoiseStd().scaled(0.0)
    world = make_world("cylinder")
    a = fly_policy(hover, world, StartState((0.0, 20.0, -1.5)), 20, PARAMS, exact)
    b = fly_policy(hover, world, StartState((-12.0, 31.0, -2.5)), 20, PARAMS, exact)
    np.testing.assert_array_equal(a.observations, b.observations)
    assert not np.array_equal(a.positions, b.positions)


def test_starts_the_vehicle_would_refuse_raise():
    world = make_world("cylinder")
    with pytest.raises(ValueError, match="inside or touching an obstacle"):
        fly_policy(hover, world, StartState((5.0, 0.3, -1.5)), 5, PARAMS)
    with pytest.raises(ValueError, match="below the ground"):
        fly_policy(hover, world, StartState((0.0, 0.0, 0.5)), 5, PARAMS)
    with pytest.raises(ValueError, match="velocity"):
        fly_policy(hover, world, StartState((0.0, 0.0, -1.5), 0.0, (30.0, 0.0, 0.0)), 5,
                   PARAMS)


def test_evaluate_conditions_flies_every_condition():
    flights = evaluate_conditions(hover, resolve_scenario(world="hallway", task="hallway"), steps=5)
    assert len(flights) == len(conditions(WORLDS["hallway"])) == 6
    for flight, c in zip(flights, conditions(WORLDS["hallway"]), strict=True):
        np.testing.assert_allclose(flight.positions[0], c.p_ned_m)
        assert flight.steps == 5 and not flight.crashed


def test_onnx_policy_runs_an_exported_graph(tmp_path):
    weights = helper.make_tensor("w", TensorProto.FLOAT, [40, 4], np.zeros(160))
    bias = helper.make_tensor("b", TensorProto.FLOAT, [4], np.full(4, HOVER_RAD_S))
    graph = helper.make_graph(
        [helper.make_node("MatMul", ["observation", "w"], ["wx"]),
         helper.make_node("Add", ["wx", "b"], ["rotor_speed_rad_s"])],
        "hover", [helper.make_tensor_value_info("observation", TensorProto.FLOAT, ["N", 40])],
        [helper.make_tensor_value_info("rotor_speed_rad_s", TensorProto.FLOAT, ["N", 4])],
        [weights, bias])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    onnx.save(model, tmp_path / "policy.onnx")
    policy = onnx_policy(tmp_path / "policy.onnx")
    flights = fly_batch(policy, make_world("cylinder"), conditions(WORLDS["cylinder"])[:3], 10,
                        PARAMS)
    for flight in flights:
        np.testing.assert_allclose(flight.actions, HOVER_RAD_S, rtol=1e-6)


def _assert_png(path):
    data = path.read_bytes()
    assert len(data) > 1000 and data.startswith(PNG_MAGIC)


def test_plots_write_png_files(tmp_path):
    metrics = [{"iteration": 0, "task_cost_mean": 120.0, "crashes": 5},
               {"iteration": 1, "task_cost_mean": None},
               {"crashes": 2},
               json.loads('{"iteration": 3, "task_cost_mean": 80.5, "crashes": 0}')]
    _assert_png(plot_progress(metrics, tmp_path / "progress.png"))
    _assert_png(plot_progress([], tmp_path / "empty.png"))
    world = make_world("cylinder")
    starts = [TOWARD_CYLINDER, *conditions(WORLDS["cylinder"])[:2]]
    flights = fly_batch(hover, world, starts, 20, PARAMS)
    _assert_png(plot_top_down(world, [f.positions for f in flights], tmp_path / "cyl.png",
                              "cylinder", [f.crashed for f in flights]))
    hallway = fly_batch(hover, make_world("hallway"), conditions(WORLDS["hallway"]), 10, PARAMS)
    _assert_png(plot_top_down(make_world("hallway"), [f.positions for f in hallway],
                              tmp_path / "runs" / "hallway.png", "hallway"))
    _assert_png(plot_top_down(world, [], tmp_path / "nothing.png"))
    with pytest.raises(ValueError, match="crash flags"):
        plot_top_down(world, [flights[0].positions], tmp_path / "bad.png", "", [True, False])
    assert not list(tmp_path.glob(".*.tmp"))


def test_the_progress_figure_says_what_is_better_and_counts_crashes():
    metrics = [{"iteration": 1, "task_cost_mean": 2748.0, "kl_mean": 4.7, "crashes": 0},
               {"iteration": 2, "task_cost_mean": 2556.0, "kl_mean": 5.8, "crashes": 0},
               {"iteration": 3, "task_cost_mean": 2761.0, "kl_mean": 3.1, "crashes": 0}]
    cost_ax, kl_ax, crash_ax = progress_figure(metrics).axes
    assert "lower is better" in cost_ax.get_ylabel() and "KL" in kl_ax.get_ylabel()
    assert "lower is better" in kl_ax.get_ylabel()
    assert [float(v) for v in kl_ax.lines[0].get_ydata()] == [4.7, 5.8, 3.1]
    assert crash_ax.get_ylim()[0] == 0.0 and crash_ax.get_ylim()[1] >= 1.0  # not -0.04..0.04
    assert all(float(t).is_integer() for t in crash_ax.get_yticks())
    assert all(float(t).is_integer() for t in crash_ax.get_xticks())  # no iteration 1.5
    assert any(t.get_text() == "no crashes" for t in crash_ax.texts)
    for ax in (cost_ax, kl_ax, crash_ax):
        assert ax.get_legend() is not None and ax.get_legend().get_texts()
    crashed = progress_figure([{"iteration": 0, "crashes": 3}]).axes[2]
    assert not any(t.get_text() == "no crashes" for t in crashed.texts)
    assert [p.get_height() for p in crashed.patches] == [3]
