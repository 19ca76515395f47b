"""World files: JSON to ``World`` and back, every field checked.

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
     "task": {"velocity_ned_m_s": [1.5, 0.0, 0.0], "altitude_m": 1.5, "d_safe_m": 0.7,
              "course_ne_m": [[-1.5, 0.0], [40.0, 0.0]]}}           course_ne_m optional

``task.course_ne_m`` is the path a flight's progress is measured along (a hallway's
centreline, flightstack/core/progress.py); without it, the straight line through the start
along the task velocity.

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
from pathlib import Path
from typing import NoReturn

import numpy as np

from flightstack.core.errors import WorldError
from flightstack.core.files import atomic_write
from flightstack.core.geometry import signed_distance
from flightstack.core.world import Start, Task, World

WORLD_FORMAT = "mpcgps-world/1"
"""Value of the ``format`` key of every world file."""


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


def _read_course(t: _Fields) -> tuple[tuple[float, float], ...]:
    """task.course_ne_m: at least two [north, east] vertices, each finite."""
    vertices = t.items("course_ne_m")
    if len(vertices) < 2:
        t.fail(t.at("course_ne_m"), f"needs at least 2 vertices, got {len(vertices)}")
    course = []
    for i, vertex in enumerate(vertices):
        where = f"{t.at('course_ne_m')}[{i}]"
        if not isinstance(vertex, list) or len(vertex) != 2:
            t.fail(where, f"must be [north_m, east_m], got {vertex!r}")
        course.append(tuple(_number(v, where, t) for v in vertex))
    return tuple(course)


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
    t = _Fields(f.value["task"], source, "task", ("velocity_ned_m_s", "altitude_m", "d_safe_m"),
                ("course_ne_m",))
    task = Task(t.vector("velocity_ned_m_s", 3), t.number("altitude_m", minimum=0.0),
                t.number("d_safe_m", minimum=0.0, inclusive=True),
                _read_course(t) if t.has("course_ne_m") else ())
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
    if world.task.course_ne_m:
        d["task"]["course_ne_m"] = [[float(n), float(e)] for n, e in world.task.course_ne_m]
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
