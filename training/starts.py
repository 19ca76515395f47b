"""The training world and conditions of a run: the paper's starts, optionally varied.

Paper §V-C fixes N and says the cylinder starts vary in (x, y) and the hallway starts in y;
the start states' speed, altitude, vertical velocity and heading are ours to design
(Algorithm 2's p_i(x_1)). With every ``[start]`` list at its default the conditions are
exactly ``groundstation.conditions.conditions(task)`` in the task's own world (its registered
spec's, flightstack/core/registry.py). Otherwise each
condition i keeps its paper start's lateral offset and gets, from each list, one value
(``assigned``: every value equally often, decorrelated from i and from the other lists):

- ``speeds_m_s``: start speed along its heading (the task speed stays the world's, 1.5 m/s:
  the plan accelerates or brakes to it);
- ``along_offsets_m``: the start moved this far along the task direction (negative: back), so
  the obstacle first shows at other distances, up to beyond the 5 m laser range (paper §V-C:
  the cylinder starts vary in x as well as y);
- ``altitudes_m``: start altitude, which is also the condition's altitude target, because the
  paper's observation holds no altitude: a target the policy cannot see would teach it to
  climb or sink from identical observations;
- ``vertical_speeds_m_s``: start vertical velocity (down positive, NED), braked to 0;
- ``yaw_offsets_deg``: the start's heading (and the direction of its velocity) this far from
  the task direction, which stays as it was: the plan turns back onto the task, so the data
  hold obstacles and walls seen at an angle ahead (a turn of the winding hallway, a takeover
  off the course);
- ``lateral_spread_m`` (one number, not a list): the paper starts' lateral offsets stretched
  to span ± this, e.g. 1.9 m in the 5 m hallway puts the outer starts inside the obstacle
  hinge's band (walls nearer than d_safe), where the paper's ±1.25 m keeps every rollout out
  of it, so the data hold the MPC's answer to a near wall;
- ``headings_deg``: the whole task turned by this angle about the vertical — start, velocity,
  attitude target and obstacles. Each distinct heading gets its own copy of the task world,
  turned about its origin and set SITE_SPACING_M further east, so the training world is the
  union of the copies. Absolute yaw then says nothing about where the obstacle or the
  corridor is; only the lasers do, as in the forest and the winding hallway.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from flightstack.core.registry import WorldSpec
from flightstack.core.world import World
from groundstation.conditions import Condition, check_clearance, conditions

SITE_SPACING_M = 500.0
"""East offset between the turned copies of the task world: farther than any laser (5 m),
any rollout (T = 150 at up to 3 m/s) and any hallway (HALLWAY_LENGTH_M)."""
_ASSIGN_STREAM = 0x537461  # "Sta": the fixed permutations of the value lists


def assigned(values: Sequence[float], count: int, which: int) -> np.ndarray:
    """count entries of values, each value equally often (±1), in an order fixed by which.

    The order is a fixed permutation (the same in every run and seed) so that one list's
    values do not line up with the lateral offsets or with the other lists'.
    """
    resized = np.resize(np.asarray(values, dtype=np.float64), count)
    return resized[np.random.default_rng([_ASSIGN_STREAM, which]).permutation(count)]


def _turn_ne(ne_m: np.ndarray, heading_rad: float) -> np.ndarray:
    """North/east points (n, 2) turned clockwise by heading_rad, seen from above."""
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    return ne_m @ np.array([[c, s], [-s, c]])


def turned_world(world: World, heading_rad: float, east_offset_m: float) -> World:
    """The world's listed obstacles turned about its origin, then moved east_offset_m east."""
    shift = np.array([0.0, east_offset_m])
    cylinders = world.cylinders.copy()
    cylinders[:, :2] = _turn_ne(cylinders[:, :2], heading_rad) + shift
    walls = world.walls.copy()
    walls[:, 0:2] = _turn_ne(walls[:, 0:2], heading_rad) + shift
    walls[:, 2:4] = _turn_ne(walls[:, 2:4], heading_rad) + shift
    return World(world.name, cylinders, walls, world.ceiling_m, world.start, world.task,
                 world.seed, world.forest_seed)


def _union(name: str, parts: Sequence[World]) -> World:
    """One world holding every part's obstacles; the first part's start, task and ceiling."""
    first = parts[0]
    return World(name, np.concatenate([p.cylinders for p in parts]),
                 np.concatenate([p.walls for p in parts]), first.ceiling_m, first.start,
                 first.task)


def _turned_condition(c: Condition, heading_rad: float, east_offset_m: float, speed_m_s: float,
                      altitude_m: float, vertical_m_s: float, along_m: float,
                      yaw_offset_rad: float, task_speed_m_s: float) -> Condition:
    """Condition c moved along_m along its task direction, turned by heading_rad about the
    origin and moved east, at the given start speed, altitude and vertical velocity, facing
    yaw_offset_rad off its task direction (which turns with the heading only)."""
    forward = np.array([math.cos(c.yaw_rad), math.sin(c.yaw_rad)])
    ne = _turn_ne(np.array([np.asarray(c.p_ned_m[:2]) + along_m * forward]),
                  heading_rad)[0] + [0.0, east_offset_m]
    task_yaw = c.yaw_rad + heading_rad
    yaw_rad = task_yaw + yaw_offset_rad
    facing = (math.cos(yaw_rad), math.sin(yaw_rad))
    return replace(c, p_ned_m=(float(ne[0]), float(ne[1]), -altitude_m), yaw_rad=yaw_rad,
                   v_ned_m_s=(speed_m_s * facing[0], speed_m_s * facing[1], vertical_m_s),
                   task_velocity_ned_m_s=(task_speed_m_s * math.cos(task_yaw),
                                          task_speed_m_s * math.sin(task_yaw), 0.0),
                   task_altitude_m=altitude_m)


def _stretched(paper: Sequence[Condition], everyone: Sequence[Condition], world: World,
               spread_m: float) -> list[Condition]:
    """The conditions' lateral offsets (across the task direction, about the world's start)
    scaled so that the task's whole set of starts (everyone) spans ±spread_m; ConfigError
    naming a start with too little clearance."""
    across = np.array([-math.sin(everyone[0].yaw_rad), math.cos(everyone[0].yaw_rad)])
    centre = np.array([world.start.north_m, world.start.east_m])
    widest = max(abs(float(np.dot(np.asarray(c.p_ned_m[:2]) - centre, across))) for c in everyone)
    result = []
    for c in paper:
        ne = np.asarray(c.p_ned_m[:2])
        offset = float(np.dot(ne - centre, across))
        ne = ne + (offset * spread_m / widest - offset) * across
        moved = replace(c, p_ned_m=(float(ne[0]), float(ne[1]), c.p_ned_m[2]))
        check_clearance(moved, world)
        result.append(moved)
    return result


def training_set(task: WorldSpec, indices: Sequence[int], speeds_m_s: Sequence[float] = (),
                 altitudes_m: Sequence[float] = (), vertical_speeds_m_s: Sequence[float] = (),
                 headings_deg: Sequence[float] = (), along_offsets_m: Sequence[float] = (),
                 yaw_offsets_deg: Sequence[float] = (),
                 lateral_spread_m: float = 0.0) -> tuple[World, list[Condition]]:
    """The training world and the conditions indices of task (module docstring).

    Empty lists keep the paper's value. ConfigError naming a condition whose varied start
    has too little clearance.
    """
    everyone = conditions(task)
    paper = [everyone[i] for i in indices]
    world = task.build(0)
    if lateral_spread_m > 0.0:
        paper = _stretched(paper, everyone, world, lateral_spread_m)
    if not (speeds_m_s or altitudes_m or vertical_speeds_m_s or headings_deg or along_offsets_m
            or yaw_offsets_deg):
        return world, paper
    count = len(paper)
    task_speed = float(np.hypot(*world.task.velocity_ned_m_s[:2]))
    speeds = assigned(speeds_m_s or [math.hypot(*paper[0].v_ned_m_s[:2])], count, 0)
    altitudes = assigned(altitudes_m or [-paper[0].p_ned_m[2]], count, 1)
    verticals = assigned(vertical_speeds_m_s or [0.0], count, 2)
    headings = assigned(headings_deg or [0.0], count, 3)
    alongs = assigned(along_offsets_m or [0.0], count, 4)
    yaw_offsets = assigned(yaw_offsets_deg or [0.0], count, 5)
    sites = sorted(set(headings.tolist()))
    site_of = {h: k for k, h in enumerate(sites)}
    union = _union(world.name, [turned_world(world, math.radians(heading_deg), SITE_SPACING_M * k)
                                for k, heading_deg in enumerate(sites)])
    varied = []
    for c, speed, altitude, vertical, heading_deg, along, yaw_offset_deg in zip(
            paper, speeds, altitudes, verticals, headings, alongs, yaw_offsets, strict=True):
        turned = _turned_condition(c, math.radians(heading_deg),
                                   SITE_SPACING_M * site_of[heading_deg], float(speed),
                                   float(altitude), float(vertical), float(along),
                                   math.radians(yaw_offset_deg), task_speed)
        check_clearance(turned, union)
        varied.append(turned)
    return union, varied
