"""The world a vehicle flies in: obstacles, start and task; its JSON file; built-in generators.

Frame and units: local NED in metres with the origin on the ground (docs/design.md §4), so a world
file and the vehicle's LOCAL_POSITION_NED compare directly. Obstacle arrays follow
``flightstack.core.geometry`` (cylinders (N, 4), walls (M, 6)).

World file (docs/design.md §5), JSON with ``"format": "mpcgps-world/1"``::

    {"format": "mpcgps-world/1",
     "name": "hallway",                                     optional, default: the file stem
     "seed": 3,                                             optional, the generator's seed
     "cylinders": [{"north_m": 5.0, "east_m": 0.0, "radius_m": 0.5, "height_m": 4.0}],
     "walls": [{"from_ne_m": [0.0, 2.6], "to_ne_m": [40.0, 2.6],
                "height_m": 4.0, "thickness_m": 0.2}],
     "ceiling_m": 4.0,                                      optional, absent: no ceiling
     "fly_over_obstacles": false,                           optional, default false
     "generator": {"name": "forest", "seed": 3},            optional, see below
     "start": {"north_m": 0.0, "east_m": 0.0, "down_m": -1.5, "yaw_deg": 0.0},
     "task": {"velocity_ned_m_s": [1.5, 0.0, 0.0], "altitude_m": 1.5, "d_safe_m": 0.7}}

``fly_over_obstacles`` false is the paper's rule for its task worlds (docs/design.md §2): climbing
above the tallest obstacle is a crash. A world for general flight sets it true; the ``empty``
world has no obstacles at all, so nothing limits its altitude.

The unbounded forest cannot be listed, so its file stores the generator instead:
``"generator": {"name": "forest", "seed": S}`` adds the seeded forest of ``forest_tile`` to the
listed obstacles (usually none), with its clear disc around ``start``. Every other key is an
error, as are missing keys, wrong types, non-finite numbers and non-positive sizes; each
WorldError names the file and the field path, e.g. ``w.json: cylinders[2].radius_m must be > 0``.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import NoReturn

import numpy as np

from flightstack.core.errors import WorldError
from flightstack.core.files import atomic_write
from flightstack.core.forest import tile_trees, tiles_touching
from flightstack.core.geometry import signed_distance

WORLD_FORMAT = "mpcgps-world/1"
"""Value of the ``format`` key of every world file."""
WORLD_NAMES = ("cylinder", "hallway", "forest", "winding-hallway", "empty")
"""Built-in generators accepted by ``make_world``."""

TASK_SPEED_M_S = 1.5
"""Commanded forward speed of the built-in tasks (paper §V)."""
TASK_ALTITUDE_M = 1.5
"""Commanded altitude of the built-in tasks; also the start altitude."""
TASK_D_SAFE_M = 0.7
"""Safety distance of the obstacle cost, max(d_safe - signed_distance, 0)."""

OBSTACLE_RADIUS_M = 0.5
"""Radius of the cylinders of the cylinder and forest worlds (iris_plus.toml [paper])."""
OBSTACLE_HEIGHT_M = 4.0
"""Height of the cylinders of the cylinder and forest worlds (iris_plus.toml [paper])."""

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


class _Fields:
    """Reads one JSON object of a world file, raising WorldError naming source and field path."""

    def __init__(self, value: object, source: str, path: str, required: tuple[str, ...],
                 optional: tuple[str, ...] = ()) -> None:
        self.source = source
        self.path = path
        if not isinstance(value, dict):
            self.fail(path, f"must be an object, got {_json_type(value)}")
        known = required + optional
        for key in value:
            if key not in known:
                self.fail(self.at(key), f"is not a known key (expected one of {', '.join(known)})")
        for key in required:
            if key not in value:
                self.fail(self.at(key), "is missing")
        self.value = value

    def at(self, key: str) -> str:
        """Field path of key inside this object."""
        return f"{self.path}.{key}" if self.path else key

    def fail(self, path: str, message: str) -> NoReturn:
        """Raise the WorldError for the field at path."""
        raise WorldError(f"{self.source}: {path or 'the world'} {message}")

    def has(self, key: str) -> bool:
        """Whether the optional key is present."""
        return key in self.value

    def number(self, key: str, minimum: float | None = None, inclusive: bool = False,
               maximum: float | None = None) -> float:
        """A finite number, optionally bounded below (> minimum, or >= if inclusive) or above."""
        return _number(self.value[key], self.at(key), self, minimum, inclusive, maximum)

    def vector(self, key: str, size: int) -> tuple[float, ...]:
        """A list of exactly size finite numbers."""
        values = self.value[key]
        if not isinstance(values, list) or len(values) != size:
            self.fail(self.at(key), f"must be a list of {size} numbers")
        return tuple(_number(v, f"{self.at(key)}[{i}]", self) for i, v in enumerate(values))

    def items(self, key: str) -> list[object]:
        """A list of objects, each checked by the caller."""
        values = self.value[key]
        if not isinstance(values, list):
            self.fail(self.at(key), f"must be a list, got {_json_type(values)}")
        return values

    def text(self, key: str) -> str:
        """A string."""
        value = self.value[key]
        if not isinstance(value, str):
            self.fail(self.at(key), f"must be a string, got {_json_type(value)}")
        return value

    def boolean(self, key: str) -> bool:
        """true or false."""
        value = self.value[key]
        if not isinstance(value, bool):
            self.fail(self.at(key), f"must be true or false, got {_json_type(value)}")
        return value

    def seed(self, key: str) -> int:
        """A non-negative integer."""
        value = self.value[key]
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            self.fail(self.at(key), f"must be a non-negative integer, got {value!r}")
        return value


def _json_type(value: object) -> str:
    """JSON name of a decoded value's type, for error messages."""
    names = {dict: "an object", list: "a list", str: "a string", bool: "a boolean",
             int: "a number", float: "a number", type(None): "null"}
    return names.get(type(value), type(value).__name__)


def _number(value: object, path: str, fields: _Fields, minimum: float | None = None,
            inclusive: bool = False, maximum: float | None = None) -> float:
    """Check that value is a finite JSON number within the bounds; return it as float."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        fields.fail(path, f"must be a number, got {_json_type(value)}")
    number = float(value)
    if not math.isfinite(number):
        fields.fail(path, f"must be finite, got {value!r}")
    if minimum is not None and (number < minimum or (number == minimum and not inclusive)):
        fields.fail(path, f"must be {'>=' if inclusive else '>'} {minimum:g}, got {number:g}")
    if maximum is not None and number > maximum:
        fields.fail(path, f"must be <= {maximum:g}, got {number:g}")
    return number


def _read_cylinder(value: object, source: str, path: str) -> list[float]:
    """One cylinders[] entry as a row (north_m, east_m, radius_m, height_m)."""
    f = _Fields(value, source, path, ("north_m", "east_m", "radius_m", "height_m"))
    return [f.number("north_m"), f.number("east_m"), f.number("radius_m", minimum=0.0),
            f.number("height_m", minimum=0.0)]


def _read_wall(value: object, source: str, path: str) -> list[float]:
    """One walls[] entry as a row (from_n, from_e, to_n, to_e, height_m, thickness_m)."""
    f = _Fields(value, source, path, ("from_ne_m", "to_ne_m", "height_m", "thickness_m"))
    from_ne = f.vector("from_ne_m", 2)
    to_ne = f.vector("to_ne_m", 2)
    if from_ne == to_ne:
        f.fail(path, "has zero length (from_ne_m equals to_ne_m)")
    return [*from_ne, *to_ne, f.number("height_m", minimum=0.0),
            f.number("thickness_m", minimum=0.0)]


def world_from_dict(d: object, source: str = "<dict>", default_name: str = "world") -> World:
    """Build a World from a decoded world file (module docstring), checking every field.

    source names the file in error messages; default_name is used when the file has no name.
    Raises WorldError naming the field, also when the start lies inside an obstacle.
    """
    f = _Fields(d, source, "", ("format", "cylinders", "walls", "start", "task"),
                ("name", "seed", "ceiling_m", "generator", "fly_over_obstacles"))
    if f.value["format"] != WORLD_FORMAT:
        f.fail("format", f"must be {WORLD_FORMAT!r}, got {f.value['format']!r}")
    cylinders = [_read_cylinder(c, source, f"cylinders[{i}]")
                 for i, c in enumerate(f.items("cylinders"))]
    walls = [_read_wall(w, source, f"walls[{i}]") for i, w in enumerate(f.items("walls"))]
    forest_seed = None
    if f.has("generator"):
        g = _Fields(f.value["generator"], source, "generator", ("name", "seed"))
        if g.text("name") != "forest":
            g.fail("generator.name", f"must be 'forest', got {g.value['name']!r}")
        forest_seed = g.seed("seed")
    s = _Fields(f.value["start"], source, "start", ("north_m", "east_m", "down_m", "yaw_deg"))
    start = Start(s.number("north_m"), s.number("east_m"),
                  s.number("down_m", maximum=0.0), s.number("yaw_deg"))
    t = _Fields(f.value["task"], source, "task", ("velocity_ned_m_s", "altitude_m", "d_safe_m"))
    task = Task(t.vector("velocity_ned_m_s", 3), t.number("altitude_m", minimum=0.0),
                t.number("d_safe_m", minimum=0.0, inclusive=True))
    world = World(
        name=f.text("name") if f.has("name") else default_name,
        cylinders=cylinders,
        walls=walls,
        ceiling_m=f.number("ceiling_m", minimum=0.0) if f.has("ceiling_m") else np.inf,
        start=start,
        task=task,
        seed=f.seed("seed") if f.has("seed") else forest_seed,
        forest_seed=forest_seed,
        fly_over_obstacles=f.boolean("fly_over_obstacles") if f.has("fly_over_obstacles")
        else False,
    )
    start_ned_m = np.array([start.north_m, start.east_m, start.down_m])
    near_cylinders, near_walls = world.obstacles_near(start.north_m, start.east_m, 0.0)
    if signed_distance(start_ned_m, near_cylinders, near_walls, world.ceiling_m, False) <= 0.0:
        f.fail("start", "lies inside an obstacle or above the ceiling")
    return world


def world_to_dict(world: World) -> dict:
    """The world-file form of a world (module docstring); the forest stays a generator."""
    d: dict = {"format": WORLD_FORMAT, "name": world.name}
    if world.seed is not None:
        d["seed"] = world.seed
    if world.forest_seed is not None:
        d["generator"] = {"name": "forest", "seed": world.forest_seed}
    if world.ceiling_m < np.inf:
        d["ceiling_m"] = float(world.ceiling_m)
    if world.fly_over_obstacles:
        d["fly_over_obstacles"] = True
    d["start"] = {"north_m": world.start.north_m, "east_m": world.start.east_m,
                  "down_m": world.start.down_m, "yaw_deg": world.start.yaw_deg}
    d["task"] = {"velocity_ned_m_s": [float(v) for v in world.task.velocity_ned_m_s],
                 "altitude_m": world.task.altitude_m, "d_safe_m": world.task.d_safe_m}
    d["cylinders"] = [dict(zip(("north_m", "east_m", "radius_m", "height_m"),
                               map(float, row), strict=True)) for row in world.cylinders]
    d["walls"] = [{"from_ne_m": [float(row[0]), float(row[1])],
                   "to_ne_m": [float(row[2]), float(row[3])],
                   "height_m": float(row[4]), "thickness_m": float(row[5])}
                  for row in world.walls]
    return d


def load_world(path: str | os.PathLike) -> World:
    """Read and check a world file; WorldError names the file and the field at fault."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise WorldError(f"{path}: cannot read the world file: {error}") from error
    try:
        d = json.loads(text)
    except json.JSONDecodeError as error:
        raise WorldError(f"{path}: malformed JSON at line {error.lineno} column "
                         f"{error.colno}: {error.msg}") from error
    return world_from_dict(d, source=str(path), default_name=path.stem)


def save_world(world: World, path: str | os.PathLike) -> Path:
    """Write the world file whole or not at all (``atomic_write``); return the path."""
    text = json.dumps(world_to_dict(world), indent=2) + "\n"
    return atomic_write(Path(path), lambda f: f.write(text.encode("utf-8")))


def _straight_task() -> Task:
    """Fly north at TASK_SPEED_M_S, TASK_ALTITUDE_M up, keeping TASK_D_SAFE_M from obstacles."""
    return Task((TASK_SPEED_M_S, 0.0, 0.0), TASK_ALTITUDE_M, TASK_D_SAFE_M)


def _origin_start() -> Start:
    """Hover at the origin, TASK_ALTITUDE_M up, facing north."""
    return Start(0.0, 0.0, -TASK_ALTITUDE_M, 0.0)


def _cylinder_world(seed: int) -> World:
    """The embedded default (paper §V): fly forward around one cylinder; seed is unused."""
    del seed
    source = resources.files("flightstack.core") / "data" / "cylinder.json"
    return world_from_dict(json.loads(source.read_text(encoding="utf-8")),
                           source="flightstack/core/data/cylinder.json", default_name="cylinder")


def _hallway_world(seed: int) -> World:
    """A straight hallway north, closed HALLWAY_BACK_M behind the start; seed is unused."""
    del seed
    centreline_ne_m = np.array([[-HALLWAY_BACK_M, 0.0], [HALLWAY_LENGTH_M, 0.0]])
    walls = hallway_walls(centreline_ne_m, HALLWAY_WIDTH_M, HALLWAY_WALL_THICKNESS_M,
                          HALLWAY_HEIGHT_M)
    return World("hallway", np.empty((0, 4)), walls, HALLWAY_HEIGHT_M, _origin_start(),
                 _straight_task())


def _forest_world(seed: int) -> World:
    """The unbounded seeded forest (forest_tile) with a clear disc around the start."""
    return World("forest", np.empty((0, 4)), np.empty((0, 6)), np.inf, _origin_start(),
                 _straight_task(), seed=seed, forest_seed=seed)


def _winding_hallway_world(seed: int) -> World:
    """The seeded winding hallway (winding_centreline_ne_m), start facing its first piece."""
    walls = hallway_walls(winding_centreline_ne_m(seed), HALLWAY_WIDTH_M,
                          HALLWAY_WALL_THICKNESS_M, HALLWAY_HEIGHT_M)
    return World("winding-hallway", np.empty((0, 4)), walls, HALLWAY_HEIGHT_M, _origin_start(),
                 _straight_task(), seed=seed)


def _empty_world(seed: int) -> World:
    """Ground only, no ceiling and nothing to hit: general flight at any altitude; seed unused."""
    del seed
    return World("empty", np.empty((0, 4)), np.empty((0, 6)), np.inf, _origin_start(),
                 _straight_task(), fly_over_obstacles=True)


_GENERATORS = {
    "cylinder": _cylinder_world,
    "hallway": _hallway_world,
    "forest": _forest_world,
    "winding-hallway": _winding_hallway_world,
    "empty": _empty_world,
}


def make_world(name: str, seed: int = 0) -> World:
    """The built-in world name (WORLD_NAMES); seed matters for forest and winding-hallway."""
    if name not in _GENERATORS:
        raise WorldError(f"unknown world {name!r}: expected one of {', '.join(WORLD_NAMES)}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise WorldError(f"world seed must be a non-negative integer, got {seed!r}")
    return _GENERATORS[name](seed)


def world_by_name_or_file(arg: str, seed: int = 0) -> World:
    """A built-in world by name, else the world file at path arg (whose seed is its own)."""
    if arg in _GENERATORS:
        return make_world(arg, seed)
    if not Path(arg).is_file():
        raise WorldError(f"unknown world {arg!r}: neither a built-in world "
                         f"({', '.join(WORLD_NAMES)}) nor a world file")
    return load_world(arg)
