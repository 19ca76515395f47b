"""The built-in worlds' builders: the paper's cylinder, hallway, forest and winding hallway (§V),
and an empty world for general flight. Each is registered by name, with whether it is seeded
and, for a training task, its conditions and test world, in flightstack/core/registry.py;
``make_world`` builds a registered world by name, ``world_by_name_or_file`` also reads a file.
"""

from __future__ import annotations

import json
import math
from importlib import resources

import numpy as np

from flightstack.core.registry import WORLDS
from flightstack.core.scenario import resolve_world
from flightstack.core.world import Start, Task, World
from flightstack.core.worldfile import world_from_dict

TASK_SPEED_M_S = 1.5
"""Commanded forward speed of the built-in tasks (paper §V)."""
TASK_ALTITUDE_M = 1.5
"""Commanded altitude of the built-in tasks; also the start altitude."""
TASK_D_SAFE_M = 0.7
"""Safety distance of the obstacle cost, max(d_safe - signed_distance, 0)."""
HALLWAY_WIDTH_M = 5.0
"""Clear width between the inner wall faces of both hallways (iris_plus.toml [paper])."""
HALLWAY_HEIGHT_M = 4.0
"""Wall height and ceiling altitude of both hallways (iris_plus.toml [paper])."""
HALLWAY_WALL_THICKNESS_M = 0.2
"""Thickness of the hallway walls."""
HALLWAY_LENGTH_M = 40.0
"""Length of the straight hallway ahead of the start; its far end is open."""
HALLWAY_BACK_M = 1.5
"""Distance from the start back to the inner face of the wall closing a hallway behind it."""
WINDING_SEGMENT_M = 5.0
"""Length of each straight piece of the winding hallway (iris_plus.toml [paper])."""
WINDING_TURN_MAX_DEG = 30.0
"""Largest heading change between pieces of the winding hallway (iris_plus.toml [paper])."""
WINDING_HEADING_MAX_DEG = 60.0
"""Largest heading of the winding hallway from north: a turn that would leave this cone is
mirrored, so the hallway always makes headway north and never folds back onto itself."""
WINDING_LENGTH_M = 650.0
"""Centreline length of the winding hallway: 120 s at 5 m/s (600 m) plus a margin."""


def winding_centreline_ne_m(seed: int, length_m: float = WINDING_LENGTH_M) -> np.ndarray:
    """Vertices (K+1, 2) north/east of the winding hallway's centreline, seeded.

    It starts HALLWAY_BACK_M behind the origin heading north; every WINDING_SEGMENT_M the
    heading changes by a turn drawn uniformly in [-30, 30] degrees, mirrored when it would take
    the heading beyond WINDING_HEADING_MAX_DEG from north.
    """
    rng = np.random.default_rng(seed)
    n_segments = math.ceil(length_m / WINDING_SEGMENT_M)
    turns_deg = rng.uniform(-WINDING_TURN_MAX_DEG, WINDING_TURN_MAX_DEG, size=n_segments - 1)
    headings_deg = [0.0]
    for turn_deg in turns_deg:
        if abs(headings_deg[-1] + turn_deg) > WINDING_HEADING_MAX_DEG:
            turn_deg = -turn_deg
        headings_deg.append(headings_deg[-1] + turn_deg)
    headings_rad = np.deg2rad(headings_deg)
    steps = WINDING_SEGMENT_M * np.column_stack([np.cos(headings_rad), np.sin(headings_rad)])
    entrance_ne_m = np.array([-HALLWAY_BACK_M, 0.0])
    return np.vstack([entrance_ne_m, entrance_ne_m + np.cumsum(steps, axis=0)])


def hallway_walls(centreline_ne_m: np.ndarray, width_m: float, thickness_m: float,
                  height_m: float) -> np.ndarray:
    """Walls (2K+1, 6) of a hallway of clear width width_m along a K-segment polyline.

    Row 0 closes the hallway behind the first vertex; rows 1..K are the left wall pieces and
    rows K+1..2K the right ones. Wall centrelines are the polyline offset by
    (width + thickness)/2 with miter joins, so the inner faces are exactly width_m apart; each
    piece overhangs its ends by thickness/2 * tan(turn/2), which fills the outer wedge of a
    miter joint exactly and stays inside the neighbouring piece on the inner side.
    """
    along = np.diff(centreline_ne_m, axis=0)
    along /= np.linalg.norm(along, axis=1, keepdims=True)
    left = np.column_stack([along[:, 1], -along[:, 0]])  # left of the heading, seen from above
    # Vertex offsets: the miter vector m with m . left_k = 1 for both segments at a joint.
    miter = np.vstack([left[:1], left[:-1] + left[1:], left[-1:]])
    miter[1:-1] /= 1.0 + np.sum(left[:-1] * left[1:], axis=1, keepdims=True)
    cross = along[:-1, 0] * along[1:, 1] - along[:-1, 1] * along[1:, 0]
    half_turn = 0.5 * np.arctan2(np.abs(cross), np.sum(along[:-1] * along[1:], axis=1))
    overhang_m = np.concatenate([[0.0], 0.5 * thickness_m * np.tan(half_turn), [0.0]])
    offset_m = 0.5 * (width_m + thickness_m)
    pieces = []
    for side in (1.0, -1.0):
        vertices = centreline_ne_m + side * offset_m * miter
        from_ne = vertices[:-1] - overhang_m[:-1, None] * along
        to_ne = vertices[1:] + overhang_m[1:, None] * along
        pieces.append(np.column_stack([from_ne, to_ne]))
    back_centre = centreline_ne_m[0] - 0.5 * thickness_m * along[0]
    back_half_m = 0.5 * width_m + thickness_m
    back = np.concatenate([back_centre + back_half_m * left[0],
                           back_centre - back_half_m * left[0]])
    rows = np.vstack([back[None, :], *pieces])
    return np.column_stack([rows, np.full(len(rows), height_m), np.full(len(rows), thickness_m)])


def _straight_task(course_ne_m: np.ndarray | None = None) -> Task:
    """Fly north at TASK_SPEED_M_S, TASK_ALTITUDE_M up, keeping TASK_D_SAFE_M from obstacles;
    progress measured along course_ne_m (a hallway's centreline) or, if None, due north."""
    course = () if course_ne_m is None else tuple(map(tuple, course_ne_m.tolist()))
    return Task((TASK_SPEED_M_S, 0.0, 0.0), TASK_ALTITUDE_M, TASK_D_SAFE_M, course)


def _origin_start() -> Start:
    """Hover at the origin, TASK_ALTITUDE_M up, facing north."""
    return Start(0.0, 0.0, -TASK_ALTITUDE_M, 0.0)


def cylinder_world(seed: int) -> World:
    """The embedded default (paper §V): fly forward around one cylinder; seed is unused."""
    del seed
    source = resources.files("flightstack.core") / "data" / "cylinder.json"
    return world_from_dict(json.loads(source.read_text(encoding="utf-8")),
                           source="flightstack/core/data/cylinder.json", default_name="cylinder")


def hallway_world(seed: int) -> World:
    """A straight hallway north, closed HALLWAY_BACK_M behind the start; seed is unused."""
    del seed
    centreline_ne_m = np.array([[-HALLWAY_BACK_M, 0.0], [HALLWAY_LENGTH_M, 0.0]])
    walls = hallway_walls(centreline_ne_m, HALLWAY_WIDTH_M, HALLWAY_WALL_THICKNESS_M,
                          HALLWAY_HEIGHT_M)
    return World("hallway", np.empty((0, 4)), walls, HALLWAY_HEIGHT_M, _origin_start(),
                 _straight_task(centreline_ne_m))


def forest_world(seed: int) -> World:
    """The unbounded seeded forest (forest_tile) with a clear disc around the start."""
    return World("forest", np.empty((0, 4)), np.empty((0, 6)), np.inf, _origin_start(),
                 _straight_task(), seed=seed, forest_seed=seed)


def winding_hallway_world(seed: int) -> World:
    """The seeded winding hallway (winding_centreline_ne_m), start facing its first piece."""
    centreline_ne_m = winding_centreline_ne_m(seed)
    walls = hallway_walls(centreline_ne_m, HALLWAY_WIDTH_M, HALLWAY_WALL_THICKNESS_M,
                          HALLWAY_HEIGHT_M)
    return World("winding-hallway", np.empty((0, 4)), walls, HALLWAY_HEIGHT_M, _origin_start(),
                 _straight_task(centreline_ne_m), seed=seed)


def empty_world(seed: int) -> World:
    """Ground only, no ceiling and nothing to hit: general flight at any altitude; seed unused."""
    del seed
    return World("empty", np.empty((0, 4)), np.empty((0, 6)), np.inf, _origin_start(),
                 _straight_task(), fly_over_obstacles=True)


def make_world(name: str, seed: int = 0) -> World:
    """The registered world name at seed (the seed matters for the seeded ones); WorldError
    naming the registered worlds for an unknown name."""
    return WORLDS[name].build(seed)


def world_by_name_or_file(arg: str, seed: int = 0) -> World:
    """A registered world by name, else the world file at path arg (whose seed is its own)."""
    return resolve_world(arg).build(seed)
