"""Rollout workers on real vehicles (training/workers.py): a vehicle killed mid-flight, a worker
whose vehicle cannot start, a pool with no worker left.

The worker notices a lost vehicle, starts a fresh one on the same PX4 instance and flies the
episode again; a worker that cannot fly is retired and the healthy ones fly its tasks; when
none is left the run fails saying why.
"""

from __future__ import annotations

import os
import pickle
import signal
import threading
import time

import pytest

from flightstack.core.params import iris_plus
from flightstack.core.registry import WORLDS
from flightstack.core.worldfile import save_world
from flightstack.core.worlds import make_world
from groundstation.conditions import condition
from groundstation.cost import TaskCost, TaskTargets
from groundstation.episode import StartState
from groundstation.ilqg import ILQG
from groundstation.model import Model
from groundstation.warmstart import stabilized_hover_controls
from tests.process.training_harness import fresh_instances, vehicle_pids
from training.config import config_from_toml, training_scenario
from training.controllers import ConditionPlan
from training.workers import NoWorkerLeft, RolloutTask, WorkerPool

STEPS = 150


def plan_file(tmp_path, index):
    """An offline plan of a cylinder condition, pickled as the trainer does."""
    params = iris_plus()
    model, world = Model(params), make_world("cylinder")
    targets = TaskTargets.from_world(world)
    x0 = condition(WORLDS["cylinder"], index).initial_state()
    us0 = stabilized_hover_controls(model, x0, targets.velocity_ned_m_s, targets.altitude_m,
                                    STEPS)
    solution = ILQG(model).solve(TaskCost.for_world(world, params), x0, us0, final_pass=True)
    path = tmp_path / f"c{index}.pkl"
    path.write_bytes(pickle.dumps(ConditionPlan(index, solution, None, targets)))
    return path


def test_a_vehicle_killed_mid_rollout_is_replaced_and_the_episode_flown_again(tmp_path):
    instance = fresh_instances(1)
    config = config_from_toml(f"steps = {STEPS}\nfirst_instance = {instance}\n")
    plan = plan_file(tmp_path, 4)
    c = condition(WORLDS["cylinder"], 4)
    tasks = [RolloutTask(1, 4, j, StartState(c.p_ned_m, c.yaw_rad, c.v_ned_m_s), j, 100 + j,
                         str(plan), str(tmp_path / f"c4_s{j}.npz")) for j in range(3)]
    killed = []

    def kill_during_the_second_flight(result):
        if result.task.sample == 0:
            def kill():
                # the second flight's tlog appears when it starts (a fast machine flies the
                # 150 steps in well under 0.1 s, so a fixed delay can miss the flight)
                deadline = time.monotonic() + 30
                while not (tmp_path / "c4_s1.tlog").exists() and time.monotonic() < deadline:
                    time.sleep(0.001)
                for pid in vehicle_pids(instance):
                    os.kill(pid, signal.SIGKILL)
                    killed.append(pid)
            threading.Thread(target=kill, daemon=True).start()

    world_path = save_world(make_world("cylinder"), tmp_path / "world.json")
    with WorkerPool(config, training_scenario(config), tmp_path / "logs", 1, world_path) as pool:
        results = pool.run(tasks, kill_during_the_second_flight)
    assert killed, "no vehicle process was found to kill"
    assert [r.ok for r in results] == [True, True, True]
    assert [r.steps for r in results] == [STEPS] * 3
    assert results[0].attempts == 1 and sum(r.attempts for r in results) == 4
    assert all((tmp_path / f"c4_s{j}.tlog").stat().st_size > 0 for j in range(3))
    assert not vehicle_pids(instance)


def pool_setup(tmp_path, workers: int, count: int):
    """Unused instance numbers, a config flying them, ``count`` tasks of condition 4, the
    world file: (first instance, config, tasks, world path)."""
    first = fresh_instances(workers)
    config = config_from_toml(f"steps = {STEPS}\nfirst_instance = {first}\n")
    plan = plan_file(tmp_path, 4)
    c = condition(WORLDS["cylinder"], 4)
    tasks = [RolloutTask(1, 4, j, StartState(c.p_ned_m, c.yaw_rad, c.v_ned_m_s), j, 100 + j,
                         str(plan), str(tmp_path / f"c4_s{j}.npz")) for j in range(count)]
    return first, config, tasks, save_world(make_world("cylinder"), tmp_path / "world.json")


def unwritable_log(tmp_path, instance: int) -> None:
    """A directory where the vehicle of ``instance`` would write its log: that vehicle can
    never start, as on a full disk or an unwritable path."""
    (tmp_path / "logs" / f"vehicle_{instance}.log").mkdir(parents=True)


def test_a_worker_whose_vehicle_cannot_start_is_retired_and_the_others_fly_its_tasks(tmp_path):
    first, config, tasks, world_path = pool_setup(tmp_path, 2, 4)
    seen = []
    unwritable_log(tmp_path, first + 1)
    with WorkerPool(config, training_scenario(config), tmp_path / "logs", 2, world_path) as pool:
        results = pool.run(tasks, seen.append)
        retired = dict(pool.retired)
    assert [r.ok for r in results] == [True] * 4, [r.error for r in results]
    assert list(retired) == [first + 1], retired
    assert "failed in a row" in retired[first + 1]
    assert len(seen) == 4  # every task reported once, however often it was tried
    assert not vehicle_pids(first) and not vehicle_pids(first + 1)


def test_the_run_fails_saying_why_when_no_worker_can_fly(tmp_path):
    first, config, tasks, world_path = pool_setup(tmp_path, 1, 3)
    unwritable_log(tmp_path, first)
    with WorkerPool(config, training_scenario(config), tmp_path / "logs", 1, world_path) as pool:
        with pytest.raises(NoWorkerLeft, match=f"instance {first}: 2 tasks failed"):
            pool.run(tasks)
