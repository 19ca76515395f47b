"""Progress along a task, and the stall rule that ends a flight that makes none.

How long a flight lasts says little on its own: a flight ends only at a crash or the time cap,
and a policy that hovers, circles or drifts backwards in the forest's tree-free disc would last
to the cap. So every flight figure carries its progress: the distance made good along the
task's course, measured from the start.

- **The course** is the task's ``course_ne_m`` (a hallway's centreline) or, where the task has
  none, the straight line through the start along the task velocity (the forest, the cylinder).
  A position's *along-task coordinate* is the arc length, from the start's projection, of its
  nearest point on the course: in the winding hallway that is the distance down the hallway,
  not the distance north.
- **Stalled.** A flight whose along-task speed, averaged over the last ``STALL_WINDOW_S``, is
  below ``STALL_SHARE`` of the task speed ends at that moment as ``stalled``: an ending, not
  survival (docs/design.md §8). Averaging over the window catches circling and weaving as
  well as hovering, which an instantaneous speed would not.
"""

from __future__ import annotations

import math

import numpy as np

from flightstack.core.world import World

STALL_WINDOW_S = 10.0
"""Length of the window over which the along-task speed is averaged for the stall rule."""
STALL_SHARE = 0.5
"""A flight stalls when its along-task speed over the window is below this share of the task
speed."""
STRAIGHT_COURSE_M = 100_000.0
"""Half-length of the straight course of a task without one (longer than any flight)."""


def course_of(world: World) -> np.ndarray:
    """The task's course as vertices (K + 1, 2) north, east, m (module docstring)."""
    if world.task.course_ne_m:
        return np.asarray(world.task.course_ne_m, dtype=np.float64)
    v_n, v_e, _ = world.task.velocity_ned_m_s
    speed = math.hypot(v_n, v_e)
    if speed > 0.0:
        direction = np.array([v_n, v_e]) / speed
    else:  # a hovering task: along the start's heading
        yaw = math.radians(world.start.yaw_deg)
        direction = np.array([math.cos(yaw), math.sin(yaw)])
    start = np.array([world.start.north_m, world.start.east_m])
    return np.vstack([start - STRAIGHT_COURSE_M * direction, start + STRAIGHT_COURSE_M * direction])


def task_speed_m_s(world: World) -> float:
    """The task's horizontal speed, m/s."""
    v_n, v_e, _ = world.task.velocity_ned_m_s
    return math.hypot(v_n, v_e)


def along_course_m(course_ne_m: np.ndarray, p_ne_m: np.ndarray) -> np.ndarray:
    """Arc length (n,) along the course of each position's nearest course point; p (n, 2)."""
    p = np.asarray(p_ne_m, dtype=np.float64).reshape(-1, 2)
    a, b = course_ne_m[:-1], course_ne_m[1:]
    seg = b - a
    length = np.hypot(seg[:, 0], seg[:, 1])
    arc_start = np.concatenate([[0.0], np.cumsum(length)[:-1]])
    rel = p[:, None, :] - a[None, :, :]  # (n, K, 2)
    s = np.clip(np.einsum("nkd,kd->nk", rel, seg) / np.maximum(length, 1e-12) ** 2, 0.0, 1.0)
    nearest = a[None] + s[..., None] * seg[None]
    gap = np.hypot(p[:, None, 0] - nearest[..., 0], p[:, None, 1] - nearest[..., 1])
    k = np.argmin(gap, axis=1)
    rows = np.arange(len(p))
    return arc_start[k] + s[rows, k] * length[k]


def progress_m(world: World, p_ne_m: np.ndarray) -> np.ndarray:
    """Along-task coordinate (n,) of each position, measured from the world's start."""
    course = course_of(world)
    start = along_course_m(course, np.array([[world.start.north_m, world.start.east_m]]))[0]
    return along_course_m(course, p_ne_m) - start


def stall_time_s(t_s: np.ndarray, progress: np.ndarray, task_speed: float) -> float | None:
    """The first time at which the along-task speed over the preceding STALL_WINDOW_S fell
    below STALL_SHARE of task_speed (module docstring), None if it never did; t_s (n,)
    ascending from the takeover, progress (n,) at those times."""
    t = np.asarray(t_s, dtype=np.float64)
    x = np.asarray(progress, dtype=np.float64)
    if len(t) < 2 or task_speed <= 0.0:
        return None
    due = t >= t[0] + STALL_WINDOW_S
    if not due.any():
        return None
    earlier = np.interp(t[due] - STALL_WINDOW_S, t, x)
    slow = x[due] - earlier < STALL_SHARE * task_speed * STALL_WINDOW_S
    return float(t[due][np.argmax(slow)]) if slow.any() else None
