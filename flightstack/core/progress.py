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
from numba import njit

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
    return _Segments(course_ne_m).along_m(p_ne_m)


class _Segments:
    """A course's segments, their lengths and the arc length at each one's start."""

    def __init__(self, course_ne_m: np.ndarray):
        self.course = np.ascontiguousarray(course_ne_m, dtype=np.float64)
        self.seg = self.course[1:] - self.course[:-1]
        self.length = np.hypot(self.seg[:, 0], self.seg[:, 1])
        self.arc_start = np.concatenate([[0.0], np.cumsum(self.length)[:-1]])

    def along_m(self, p_ne_m: np.ndarray) -> np.ndarray:
        """along_course_m of positions (n, 2)."""
        p = np.ascontiguousarray(np.asarray(p_ne_m, dtype=np.float64).reshape(-1, 2))
        out = np.empty(len(p))
        _along(self.course, self.seg, self.length, self.arc_start, p, out)
        return out


@njit(cache=True)
def _along(course, seg, length, arc_start, p, out):
    """along_course_m's arc lengths into out: per position, the nearest point of each segment
    (its projection clamped to the segment), the first nearest segment's arc length there."""
    for i in range(p.shape[0]):
        best_gap, best = np.inf, 0.0
        for k in range(seg.shape[0]):
            rel_n, rel_e = p[i, 0] - course[k, 0], p[i, 1] - course[k, 1]
            s = (rel_n * seg[k, 0] + rel_e * seg[k, 1]) / max(length[k], 1e-12) ** 2
            s = min(max(s, 0.0), 1.0)
            gap = math.hypot(rel_n - s * seg[k, 0], rel_e - s * seg[k, 1])
            if gap < best_gap:
                best_gap, best = gap, arc_start[k] + s * length[k]
        out[i] = best


class Course:
    """A world's course, laid out once: the along-task coordinate of positions in it."""

    def __init__(self, world: World):
        self._segments = _Segments(course_of(world))
        self._start_m = self._segments.along_m(
            np.array([[world.start.north_m, world.start.east_m]]))[0]

    def progress_m(self, p_ne_m: np.ndarray) -> np.ndarray:
        """Along-task coordinate (n,) of each position (n, 2), from the world's start."""
        return self._segments.along_m(p_ne_m) - self._start_m


def progress_m(world: World, p_ne_m: np.ndarray) -> np.ndarray:
    """Along-task coordinate (n,) of each position, measured from the world's start."""
    return Course(world).progress_m(p_ne_m)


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
