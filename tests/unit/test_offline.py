"""Offline iLQG on the paper's task cost: around the cylinder and down the hallway."""

import numpy as np
import pytest

from flightstack.core.geometry import signed_distance
from flightstack.core.params import iris_plus
from flightstack.core.quaternion import quat_to_euler
from flightstack.core.registry import WORLDS
from flightstack.core.worlds import make_world
from groundstation.conditions import condition
from groundstation.cost import TaskCost, TaskTargets
from groundstation.ilqg import ILQG
from groundstation.model import Model
from groundstation.warmstart import stabilized_hover_controls


@pytest.mark.parametrize("world_name,index,d_safe_m,max_cost", [
    ("cylinder", 7, None, 2e4), ("cylinder", 10, None, 2e4), ("hallway", 0, None, 2e4),
    ("cylinder", 9, 1.0, 2.5e4)])
def test_offline_ilqg_finds_a_collision_free_trajectory(world_name, index, d_safe_m, max_cost):
    """None: the world's d_safe; cylinder 9 at 1.0 m is the cylinder config's (its plan at
    0.7 m grazed the band's edge, docs/decisions.md §21), a wider swerve that costs more."""
    params = iris_plus()
    model = Model(params)
    world = make_world(world_name)
    targets = TaskTargets.from_world(world)
    if d_safe_m is not None:
        targets = TaskTargets.along(targets.velocity_ned_m_s, targets.altitude_m, d_safe_m)
    start = condition(WORLDS[world_name], index)
    x0 = start.initial_state()
    us0 = stabilized_hover_controls(model, x0, targets.velocity_ned_m_s, targets.altitude_m, 150)
    cost = TaskCost(targets, world, params.hover_speed_rad_s)
    solution = ILQG(model).solve(cost, x0, us0)
    assert solution.converged
    cylinders, walls = world.obstacles_near(5.0, 0.0, 40.0)
    clearance = min(signed_distance(x[0:3], cylinders, walls, world.ceiling_m, False)
                    for x in solution.xs)
    assert clearance >= targets.d_safe_m - 0.05
    assert solution.xs[-1][0] > 9.0, "flies on along the task velocity"
    assert max(abs(quat_to_euler(x[6:10])[2]) for x in solution.xs) < 0.3, "no yaw spin"
    assert np.all(np.isfinite(solution.gains)) and solution.cost < max_cost


def test_warm_start_holds_velocity_and_altitude():
    model = Model(iris_plus())
    x0 = condition(WORLDS["cylinder"], 0).initial_state()
    us = stabilized_hover_controls(model, x0, (1.5, 0.0, 0.0), 1.5, 150)
    xs = model.rollout(x0, us)
    assert np.all(np.abs(xs[:, 2] + 1.5) < 0.1) and np.all(np.abs(xs[-20:, 3] - 1.5) < 0.1)


@pytest.mark.parametrize("index", [4, 5, 6])
def test_offline_controller_is_not_left_regularized(index):
    """The final pass uses the least regularization that works, not the line search's last μ.

    Cylinder[5] and [6] used to end with μ ≈ 6e4: Q_uu that large made K_t ten times weaker, the
    propagated covariances twice as wide, and the tracking MPC lost the vehicle under rotor-bias.
    Q_uu of the task cost is about the control weight (≈ 1 per rad/s²) plus the feedback terms.
    """
    params = iris_plus()
    model = Model(params)
    world = make_world("cylinder")
    targets = TaskTargets.from_world(world)
    x0 = condition(WORLDS["cylinder"], index).initial_state()
    us0 = stabilized_hover_controls(model, x0, targets.velocity_ned_m_s, targets.altitude_m, 150)
    solution = ILQG(model).solve(TaskCost.for_world(world, params), x0, us0, final_pass=True)
    assert np.max(np.linalg.eigvalsh(solution.quu)) < 10.0
    assert np.max(np.abs(solution.gains[:20])) > 50.0
