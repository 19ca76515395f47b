"""The ground station's solver: MPC step latency in the loop, and offline iLQG per condition.

``mpc_latency`` flies the paper's cylinder conditions in process — the true airframe
(flightstack.sim.airframe, motor lag, contact checks) under the receding-horizon MPC on the nominal
model — and times every receding-horizon solve (H = 20, warm-started, 2 iterations) as it is
flown, for the task cost and for the tracking cost (offline iLQG first). ``offline`` times
offline iLQG on the task cost for T = 150 from the stabilized-hover warm start.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from benchmarks.stats import Row, percentile
from flightstack.core.layout import STATE
from flightstack.core.params import iris_plus
from flightstack.core.registry import MODEL_ERRORS, WORLDS
from flightstack.core.worlds import make_world
from flightstack.sim.airframe import Vehicle
from groundstation.conditions import conditions
from groundstation.cost import TaskCost, TaskTargets
from groundstation.episode import StartState, fly_episode
from groundstation.flight import spawned_vehicle
from groundstation.ilqg import ILQG
from groundstation.model import Model
from groundstation.mpc import MpcController, RecedingHorizon, TrackingWindows
from groundstation.trackingcost import TrackingCost
from groundstation.warmstart import stabilized_hover_controls

SECTION = "ground station (in process)"
EPISODE_STEPS = 150
"""T of the paper."""


@dataclass(frozen=True)
class MpcConfig:
    """Sizes of the solver benchmarks."""

    conditions: tuple[int, ...] = (2, 7, 10, 15)
    """Cylinder conditions flown (each a repetition)."""
    steps: int = EPISODE_STEPS
    """Control steps flown per condition."""


def _offline(model, cost, x0, targets):
    """Offline iLQG from the warm start; (solution, seconds)."""
    us0 = stabilized_hover_controls(model, x0, targets.velocity_ned_m_s, targets.altitude_m,
                                    EPISODE_STEPS)
    t0 = time.perf_counter()
    solution = ILQG(model).solve(cost, x0, us0)
    return solution, time.perf_counter() - t0


def _fly(model, mpc, world, x0, steps):
    """Fly the true airframe under the MPC; per-solve latencies (s) and whether it crashed."""
    params = model.params
    vehicle = Vehicle(params, world)
    vehicle.reset(x0[STATE.p_ned], 0.0, x0[STATE.v_ned])
    vehicle.release()
    mpc.start()
    latencies = []
    for t in range(steps):
        x = vehicle.x
        t0 = time.perf_counter()
        solution = mpc.solve(t, x)
        latencies.append(time.perf_counter() - t0)
        result = vehicle.step(vehicle.targets(solution.us[0], params.min_speed_rad_s), False)
        if result.crashed:
            return latencies, True
    return latencies, False


def episode_over_mavlink(model, world, cost_name, condition_index, steps, out_dir):
    """Wall seconds per simulated second of one lockstep episode over MAVLink.

    Timed around fly_episode: reset, arming and the landing afterwards are included.
    """
    params = model.params
    start_c = conditions(WORLDS["cylinder"])[condition_index]
    start = StartState(tuple(start_c.p_ned_m), start_c.yaw_rad, tuple(start_c.v_ned_m_s))
    controller = MpcController(model, TaskCost.for_world(world, params),
                               TaskTargets.from_world(world), cost_name, steps,
                               tracking_cost=TrackingCost)
    with spawned_vehicle(world, MODEL_ERRORS["none"], out_dir / "vehicle.log",
                         tlog_dir=out_dir / "tlogs") as link:
        controller.start(start)  # plan (and load kernels) outside the timing
        t0 = time.perf_counter()
        rollout = fly_episode(link, controller, start, steps, np.random.default_rng(0),
                              1.0, params=params)
        wall_s = time.perf_counter() - t0
    return wall_s / (rollout.steps * model.dt)


@dataclass(frozen=True)
class InTheLoop:
    """The in-the-loop measurement over MpcConfig.conditions, one repetition per condition."""

    offline_s: list[float]
    """Offline iLQG seconds per condition."""
    median_ms: dict[str, list[float]]
    """Per cost ('task', 'tracking'): each condition's median solve, ms."""
    p99_ms: dict[str, list[float]]
    """Per cost: each condition's p99 solve, ms."""
    crashes: dict[str, int]
    """Per cost: conditions whose flight crashed."""


def in_the_loop(config: MpcConfig) -> InTheLoop:
    """Fly every condition under both costs (the tracking cost on that condition's offline
    solution) and time each solve; also used by the deploy benchmark's ratio."""
    params = iris_plus()
    model = Model(params)
    world = make_world("cylinder")
    task = TaskCost.for_world(world, params)
    targets = TaskTargets.from_world(world)
    starts = [conditions(WORLDS["cylinder"])[i].initial_state() for i in config.conditions]
    result = InTheLoop([], {"task": [], "tracking": []}, {"task": [], "tracking": []},
                       {"task": 0, "tracking": 0})
    _offline(model, task, starts[0], targets)  # load the numba caches
    for x0 in starts:
        offline, seconds = _offline(model, task, x0, targets)
        result.offline_s.append(seconds)
        windows = {
            "task": lambda t, steps, x: task,
            "tracking": TrackingWindows(model, offline, TrackingCost),
        }
        for name, window in windows.items():
            mpc = RecedingHorizon(model, window, config.steps)
            latencies, crashed = _fly(model, mpc, world, x0, config.steps)
            result.median_ms[name].append(float(np.median(latencies)) * 1e3)
            result.p99_ms[name].append(percentile(latencies, 99) * 1e3)
            result.crashes[name] += int(crashed)
    return result


def run(config: MpcConfig) -> list[Row]:
    """Rows: offline iLQG time; MPC solve median and p99 per cost; crashes seen; an episode
    over MAVLink per cost from each of the first two conditions."""
    measured = in_the_loop(config)
    model = Model(iris_plus())
    world = make_world("cylinder")
    per_sim_s = {"task": [], "tracking": []}
    with tempfile.TemporaryDirectory() as tmp:
        for name in per_sim_s:
            for index in config.conditions[:2]:
                per_sim_s[name].append(episode_over_mavlink(model, world, name, index,
                                                            config.steps, Path(tmp)))
    note = (f"cylinder conditions {list(config.conditions)}, true airframe in process, no "
            "model error, one repetition per condition")
    rows = [Row("offline iLQG, T = 150 (task cost)", "s", measured.offline_s, target=1.0,
                higher_is_better=False, section=SECTION, note=note)]
    for name in ("task", "tracking"):
        rows += [
            Row(f"MPC solve, {name} cost, H = 20: median", "ms", measured.median_ms[name],
                target=1.0, higher_is_better=False, section=SECTION,
                note=f"{note}; crashes: {measured.crashes[name]} of {len(config.conditions)}"),
            Row(f"MPC solve, {name} cost, H = 20: p99", "ms", measured.p99_ms[name],
                target=3.0, higher_is_better=False, section=SECTION, note=note),
        ]
    for name, values in per_sim_s.items():
        rows.append(Row(f"episode over MAVLink in lockstep, {name} cost", "s/sim s", values,
                        section=SECTION, note="wall time of fly_episode (reset, arming, the "
                        "flight and the landing) per simulated second of flight; vehicle "
                        "process + ground station"))
    return rows
