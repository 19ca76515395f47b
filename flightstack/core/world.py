"""The world a vehicle flies in: its obstacles, start and task, and the obstacles near a point.

Frame and units: local NED in metres with the origin on the ground (docs/design.md §4), so a world
and the vehicle's LOCAL_POSITION_NED compare directly. Obstacle arrays follow
``flightstack.core.geometry`` (cylinders (N, 4), walls (M, 6)). The built-in worlds are made by
``flightstack.core.worlds``; world files are read and written by ``flightstack.core.worldfile``.
An unbounded forest is listed by tile as the vehicle flies (``forest_tile``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from flightstack.core.errors import WorldError
from flightstack.core.forest import tile_trees, tiles_touching

OBSTACLE_RADIUS_M = 0.5
"""Radius of the cylinders of the cylinder and forest worlds (iris_plus.toml [paper])."""
OBSTACLE_HEIGHT_M = 4.0
"""Height of the cylinders of the cylinder and forest worlds (iris_plus.toml [paper])."""
FOREST_CLEAR_RADIUS_M = 3.0
"""Radius of the disc around the start that no tree surface enters."""
_FOREST_MAX_TILES = 65536
"""Tiles kept in memory (about 10 MB); past this the tile cache starts over."""
_NEAR_MARGIN_M = 2.0
"""Extra radius fetched by ``obstacles_near`` so queries from nearby points reuse the result."""


@dataclass(frozen=True)
class Start:
    """Initial pose of the vehicle, hovering."""

    north_m: float
    """Start position north of the world origin, local NED."""
    east_m: float
    """Start position east of the world origin, local NED."""
    down_m: float
    """Start position down, local NED: -1.5 is 1.5 m above the ground."""
    yaw_deg: float
    """Heading, degrees clockwise from north seen from above."""


@dataclass(frozen=True)
class Task:
    """What the controller is asked to do: the targets of the paper's cost l(x, u)."""

    velocity_ned_m_s: tuple[float, float, float]
    """Target velocity v*, local NED."""
    altitude_m: float
    """Target altitude -z* above the ground."""
    d_safe_m: float
    """Safety distance of the obstacle term max(d_safe - signed_distance(x), 0)."""
    course_ne_m: tuple[tuple[float, float], ...] = ()
    """The path along which a flight's progress is measured (north, east vertices, m): a
    hallway's centreline. Empty: the straight line through the start along the task velocity
    (flightstack/core/progress.py)."""


@dataclass
class _Memo:
    """Mutable memo of a frozen World: generated forest tiles and the last neighbourhood."""

    tiles: dict[tuple[int, int], np.ndarray] = field(default_factory=dict)
    """Forest cylinders (n, 4) by tile index (i, j)."""
    centre_ne_m: tuple[float, float] = (math.nan, math.nan)
    """Centre of the cached neighbourhood."""
    radius_m: float = -1.0
    """Radius of the cached neighbourhood; negative when nothing is cached."""
    cylinders: np.ndarray = field(default_factory=lambda: np.empty((0, 4)))
    """Cylinders of the cached neighbourhood."""
    walls: np.ndarray = field(default_factory=lambda: np.empty((0, 6)))
    """Walls of the cached neighbourhood."""


@dataclass(frozen=True, eq=False)
class World:
    """Obstacles, start and task of one world; arrays are read-only. Compare via world_to_dict."""

    name: str
    """Generator name or file stem, used to name runs."""
    cylinders: np.ndarray
    """Listed cylinders (N, 4): north_m, east_m, radius_m, height_m (geometry.py)."""
    walls: np.ndarray
    """Listed walls (M, 6): from_n_m, from_e_m, to_n_m, to_e_m, height_m, thickness_m."""
    ceiling_m: float
    """Ceiling altitude, np.inf for none."""
    start: Start
    """Initial pose."""
    task: Task
    """Targets of the cost."""
    seed: int | None = None
    """Seed the world was generated with; None for fixed worlds."""
    forest_seed: int | None = None
    """Seed of the unbounded forest added to the listed obstacles; None for a finite world."""
    fly_over_obstacles: bool = False
    """Whether flight above the obstacles is allowed (False: the paper's rule, a crash)."""
    _memo: _Memo = field(default_factory=_Memo, init=False, repr=False)
    """Forest tiles and the last obstacles_near answer; not part of the world's value."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "cylinders", _obstacle_array(self.cylinders, 4, "cylinders"))
        object.__setattr__(self, "walls", _obstacle_array(self.walls, 6, "walls"))

    @property
    def crash_altitude_m(self) -> float:
        """Altitude above which flight counts as a crash (docs/design.md §2: no flying over
        obstacles in the paper's worlds).

        The ceiling altitude when there is a ceiling; else, unless the world lets the vehicle
        fly over its obstacles, the tallest obstacle, including the forest's trees; np.inf
        when nothing limits the altitude.
        """
        if self.ceiling_m < np.inf:
            return self.ceiling_m
        if self.fly_over_obstacles:
            return np.inf
        heights = [*self.cylinders[:, 3], *self.walls[:, 4]]
        if self.forest_seed is not None:
            heights.append(OBSTACLE_HEIGHT_M)
        return max(heights, default=np.inf)

    def obstacles_near(self, north_m: float, east_m: float,
                       radius_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Cylinders (n, 4) and walls (m, 6) whose footprint comes within radius_m of the point.

        The result may also hold obstacles up to _NEAR_MARGIN_M farther: it is cached, and a
        later query whose disc lies inside the cached one returns the same arrays, which makes
        the per-step query of a flying vehicle cheap. Do not modify the returned arrays.
        """
        memo = self._memo
        offset_m = math.hypot(north_m - memo.centre_ne_m[0], east_m - memo.centre_ne_m[1])
        if offset_m + radius_m <= memo.radius_m:
            return memo.cylinders, memo.walls
        fetch_m = radius_m + _NEAR_MARGIN_M
        cylinders = self.cylinders
        if self.forest_seed is not None:
            cylinders = np.concatenate([cylinders, self._forest_around(north_m, east_m, fetch_m)])
        near_cylinders = np.ascontiguousarray(
            cylinders[_cylinder_gaps_m(cylinders, north_m, east_m) <= fetch_m])
        near_walls = np.ascontiguousarray(
            self.walls[_wall_gaps_m(self.walls, north_m, east_m) <= fetch_m])
        memo.centre_ne_m = (north_m, east_m)
        memo.radius_m = fetch_m
        memo.cylinders = near_cylinders
        memo.walls = near_walls
        return near_cylinders, near_walls

    def _forest_around(self, north_m: float, east_m: float, radius_m: float) -> np.ndarray:
        """Forest cylinders of every tile that a disc of radius_m (plus a tree radius) touches."""
        tiles = self._memo.tiles
        if len(tiles) > _FOREST_MAX_TILES:
            tiles.clear()
        parts = []
        for key in tiles_touching(north_m, east_m, radius_m + OBSTACLE_RADIUS_M):
            if key not in tiles:
                tiles[key] = forest_tile(self.forest_seed, *key,
                                         (self.start.north_m, self.start.east_m))
            parts.append(tiles[key])
        return np.concatenate(parts)


def _obstacle_array(values: object, columns: int, what: str) -> np.ndarray:
    """A read-only C-contiguous float64 (n, columns) copy of values; WorldError on bad shape."""
    array = np.array(values, dtype=np.float64)
    if array.size == 0:
        array = array.reshape(0, columns)
    if array.ndim != 2 or array.shape[1] != columns:
        raise WorldError(f"World.{what} must have shape (n, {columns}), got {array.shape}")
    array.setflags(write=False)
    return array


def _cylinder_gaps_m(cylinders: np.ndarray, north_m: float, east_m: float) -> np.ndarray:
    """Horizontal distance (n,) from the point to each cylinder's footprint (0 inside)."""
    centre_m = np.hypot(cylinders[:, 0] - north_m, cylinders[:, 1] - east_m)
    return np.maximum(centre_m - cylinders[:, 2], 0.0)


def _wall_gaps_m(walls: np.ndarray, north_m: float, east_m: float) -> np.ndarray:
    """Horizontal distance (m,) from the point to each wall's footprint, rounded at the ends.

    The rounded footprint (segment distance minus half the thickness) lies inside the true
    rectangle's, so no wall within the radius is ever left out.
    """
    if not len(walls):
        return np.zeros(0)
    start = walls[:, 0:2]
    along = walls[:, 2:4] - start
    rel = np.array([north_m, east_m]) - start
    length2 = np.maximum(np.sum(along * along, axis=1), 1e-300)
    s = np.clip(np.sum(rel * along, axis=1) / length2, 0.0, 1.0)
    nearest = start + s[:, None] * along
    centre_m = np.hypot(nearest[:, 0] - north_m, nearest[:, 1] - east_m)
    return np.maximum(centre_m - 0.5 * walls[:, 5], 0.0)


def forest_tile(seed: int, tile_i: int, tile_j: int,
                clear_ne_m: tuple[float, float]) -> np.ndarray:
    """Cylinders (n, 4) of forest tile (tile_i, tile_j): north in [i, i+1) * forest.TILE_M.

    The trees of ``flightstack.core.forest`` (a Poisson-disc pattern, the same whatever order
    its tiles are visited in), less those whose surface would enter the
    FOREST_CLEAR_RADIUS_M disc around clear_ne_m (the start).
    """
    centres = tile_trees(seed, tile_i, tile_j)
    clear = (np.hypot(centres[:, 0] - clear_ne_m[0], centres[:, 1] - clear_ne_m[1])
             >= FOREST_CLEAR_RADIUS_M + OBSTACLE_RADIUS_M)
    count = int(np.count_nonzero(clear))
    return np.column_stack([centres[clear], np.full(count, OBSTACLE_RADIUS_M),
                            np.full(count, OBSTACLE_HEIGHT_M)])
