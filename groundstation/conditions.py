"""The paper's training conditions (§V-C): the start states of the ground station and training.

Paper: "For the cylinder avoidance task, we used N = 18 initial states with varying initial
(x, y) positions in front of the cylinder; for the hallway task, we used N = 6 initial states
with varying y-coordinate values." The paper gives no numbers; the choices here are:

- ``cylinder`` (``Starts(18, 1.7)``; the world: one cylinder of radius 0.5 m at north 5 m,
  east 0): 18 starts at north 0, altitude 1.5 m (down −1.5 m), east offsets linspace(−1.7, 1.7,
  18) (0.2 m apart). The cylinder's hinge band reaches |east| < radius + d_safe = 1.2 m: 12
  starts lie inside it and must swerve (8 of them, |east| < 0.5 + 0.235 m, the body's half
  width, would hit the cylinder flying straight); the outer 6 pass it flying straight, so the
  data show both going around and not needing to. An even count leaves no start on the axis
  (east 0), where left and right tie and the optimizer's lateral gradient vanishes; the spread
  is symmetric, so the policy sees both ways around. (Varying north as well would mostly shift
  the encounter in time.)
- ``hallway`` (``Starts(6, 1.25)``; the world: inner wall faces at east ±2.5 m, closed 1.5 m
  behind the start): 6 starts at the world's start (north 0, the entrance) with east offsets
  linspace(−1.25, 1.25, 6) (0.5 m apart), i.e. across the middle half of the hallway. Every
  start keeps 2.5 − 1.25 = 1.25 m from the walls, outside the hinge's d_safe = 0.7 m band, so
  none starts with an active obstacle cost, while the outer ones start only 0.55 m outside that
  band, so the data cover the vehicle near either wall as well as in the middle.
- Both: yaw 0 (the nose along the task velocity) and initial velocity = the task velocity
  (1.5 m/s north). The paper does not give the initial velocity; starting at cruise means
  the 7.5 s (T = 150) episode is spent on the obstacle rather than on accelerating from hover
  (the cylinder is reached after about 2.7 s), and the velocity term does not dominate the
  first steps.

Every start is checked to be collision-free with at least MIN_START_CLEARANCE_M of signed
distance (ground included); an infeasible one is a ConfigError naming it.

A task declares its count and spread in its entry of flightstack/core/registry.py
(``WorldSpec.conditions``, a ``Starts``); ``conditions(task)`` builds the task's world once and
spreads them across its start (``lateral_starts``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache

import numpy as np

from flightstack.core.errors import ConfigError
from flightstack.core.geometry import signed_distance
from flightstack.core.layout import STATE
from flightstack.core.quaternion import quat_from_euler
from flightstack.core.registry import WorldSpec
from flightstack.core.world import World

START_ALTITUDE_M = 1.5
"""Altitude of every start (the task altitude)."""
MIN_START_CLEARANCE_M = 0.5
"""Least signed distance from a start position to any obstacle or the ground."""


@dataclass(frozen=True)
class Condition:
    """One initial state: position, heading and velocity; level, no rotation."""

    world_name: str
    """The task (registered world) the condition belongs to."""
    index: int
    """Position in its task's conditions, from 0."""
    p_ned_m: tuple[float, float, float]
    """Start position, local NED."""
    yaw_rad: float
    """Start heading, clockwise from north seen from above."""
    v_ned_m_s: tuple[float, float, float]
    """Start velocity, local NED."""
    task_velocity_ned_m_s: tuple[float, float, float]
    """The task cost's target velocity v* from this start (the world's task velocity)."""
    task_altitude_m: float
    """The task cost's target altitude from this start (the world's task altitude)."""

    @property
    def name(self) -> str:
        """'world[index]', as used in messages and run names."""
        return f"{self.world_name}[{self.index}]"

    def initial_state(self) -> np.ndarray:
        """The 13-D state x0 (p, v, q level at yaw_rad, ω = 0)."""
        x = np.zeros(STATE.size)
        x[STATE.p_ned] = self.p_ned_m
        x[STATE.v_ned] = self.v_ned_m_s
        x[STATE.q_wxyz] = quat_from_euler(0.0, 0.0, self.yaw_rad)
        return x


def check_clearance(condition: Condition, world: World,
                    min_clearance_m: float = MIN_START_CLEARANCE_M) -> float:
    """Signed distance (m) of the condition's start to the world (ground included).

    Raises ConfigError naming the condition if it is below min_clearance_m.
    """
    p = np.array(condition.p_ned_m, dtype=np.float64)
    cylinders, walls = world.obstacles_near(p[0], p[1], min_clearance_m)
    clearance_m = signed_distance(p, cylinders, walls, float(world.ceiling_m), True)
    if not clearance_m >= min_clearance_m:
        raise ConfigError(f"condition {condition.name} at NED {tuple(condition.p_ned_m)} m has "
                          f"clearance {clearance_m:.3f} m < {min_clearance_m} m")
    return clearance_m


def lateral_starts(world: World, count: int, spread_m: float, north_m: float,
                   east_centre_m: float) -> tuple[Condition, ...]:
    """count starts of world at north_m, east spread over ±spread_m about east_centre_m, at
    the task's velocity and heading and the start altitude; each checked for clearance."""
    v_ned = tuple(float(v) for v in world.task.velocity_ned_m_s)
    yaw_rad = math.atan2(v_ned[1], v_ned[0])
    result = []
    for i, east_m in enumerate(np.linspace(-spread_m, spread_m, count)):
        c = Condition(world.name, i,
                      (float(north_m), float(east_centre_m + east_m), -START_ALTITUDE_M),
                      yaw_rad, v_ned, v_ned, float(world.task.altitude_m))
        check_clearance(c, world)
        result.append(c)
    return tuple(result)


@cache
def conditions(task: WorldSpec) -> tuple[Condition, ...]:
    """The training conditions of a task (module docstring): its Starts across the start of
    its world at seed 0 (the paper's: 18 in the cylinder world, 6 in the hallway); ConfigError
    for a world that is no task."""
    if not task.is_task:
        raise ConfigError(f"no training conditions for world {task.name!r}")
    world = task.build(0)
    return lateral_starts(world, task.conditions.count, task.conditions.spread_m,
                          world.start.north_m, world.start.east_m)


def condition(task: WorldSpec, index: int) -> Condition:
    """Condition index of conditions(task); ConfigError if out of range."""
    all_conditions = conditions(task)
    if isinstance(index, bool) or not isinstance(index, int | np.integer) \
            or not 0 <= index < len(all_conditions):
        raise ConfigError(f"condition index for {task.name!r} must be an integer in "
                          f"0..{len(all_conditions) - 1}, got {index!r}")
    return all_conditions[int(index)]
