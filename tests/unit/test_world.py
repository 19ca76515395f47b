"""World files, their errors and the built-in generators (world.py, worldcli.py)."""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest

from flightstack.core.errors import WorldError
from flightstack.core.forest import TILE_M
from flightstack.core.geometry import cast_rays, signed_distance
from flightstack.core.worldfile import load_world, save_world, world_from_dict, world_to_dict
from flightstack.core.worlds import make_world, winding_centreline_ne_m, world_by_name_or_file
from flightstack.worldcli import main as world_main

NO_CYLINDERS = np.empty((0, 4))
VALID = {
    "format": "mpcgps-world/1",
    "cylinders": [{"north_m": 5.0, "east_m": 0.0, "radius_m": 0.5, "height_m": 4.0},
                  {"north_m": 9.0, "east_m": 2.0, "radius_m": 0.5, "height_m": 4.0}],
    "walls": [{"from_ne_m": [0.0, 3.0], "to_ne_m": [10.0, 3.0], "height_m": 4.0,
               "thickness_m": 0.2}],
    "ceiling_m": 4.0,
    "start": {"north_m": 0.0, "east_m": 0.0, "down_m": -1.5, "yaw_deg": 0.0},
    "task": {"velocity_ned_m_s": [1.5, 0.0, 0.0], "altitude_m": 1.5, "d_safe_m": 0.7},
}


def range_along(world, origin, direction, max_range_m=100.0):
    """One ray against the obstacles near its origin, ground excluded."""
    cylinders, walls = world.obstacles_near(origin[0], origin[1], max_range_m)
    out = np.empty(1)
    cast_rays(np.asarray(origin, dtype=np.float64), np.asarray([direction], dtype=np.float64),
              cylinders, walls, world.ceiling_m, False, max_range_m, out)
    return out[0]


def within(cylinders, north_m, east_m, radius_m):
    """The rows whose footprint comes within radius_m, sorted, to compare neighbourhoods."""
    gap = np.hypot(cylinders[:, 0] - north_m, cylinders[:, 1] - east_m) - cylinders[:, 2]
    rows = cylinders[gap <= radius_m]
    return rows[np.lexsort(rows.T[::-1])]


def test_cylinder_world_is_the_papers_task():
    world = make_world("cylinder")
    np.testing.assert_array_equal(world.cylinders, [[5.0, 0.0, 0.5, 4.0]])
    assert world.walls.shape == (0, 6)
    assert (world.start.north_m, world.start.east_m, world.start.down_m) == (0.0, 0.0, -1.5)
    assert world.start.yaw_deg == 0.0
    assert world.task.velocity_ned_m_s == (1.5, 0.0, 0.0)
    assert (world.task.altitude_m, world.task.d_safe_m) == (1.5, 0.7)
    assert world.ceiling_m == np.inf
    assert world.crash_altitude_m == 4.0
    assert range_along(world, [0.0, 0.0, -1.5], [1.0, 0.0, 0.0]) == pytest.approx(4.5)


@pytest.mark.parametrize("name", ["cylinder", "hallway", "forest", "winding-hallway"])
def test_round_trip_through_a_file(tmp_path, name):
    world = make_world(name, seed=3)
    path = save_world(world, tmp_path / f"{name}.json")
    loaded = load_world(path)
    assert world_to_dict(loaded) == world_to_dict(world)
    np.testing.assert_array_equal(loaded.walls, world.walls)
    assert loaded.name == name
    assert loaded.crash_altitude_m == world.crash_altitude_m
    a, _ = world.obstacles_near(30.0, 5.0, 8.0)
    b, _ = loaded.obstacles_near(30.0, 5.0, 8.0)
    np.testing.assert_array_equal(within(a, 30.0, 5.0, 8.0), within(b, 30.0, 5.0, 8.0))


def test_forest_file_stores_its_generator(tmp_path):
    path = save_world(make_world("forest", seed=7), tmp_path / "forest.json")
    d = json.loads(path.read_text())
    assert d["generator"] == {"name": "forest", "seed": 7}
    assert d["cylinders"] == [] and d["walls"] == []
    assert load_world(path).forest_seed == 7


def test_dict_without_optional_keys():
    d = copy.deepcopy(VALID)
    del d["ceiling_m"]
    world = world_from_dict(d, default_name="plain")
    assert world.ceiling_m == np.inf and world.name == "plain" and world.seed is None
    assert world.crash_altitude_m == 4.0


def set_at(d, path, value):
    """Set (or delete, for value DELETE) the entry at a path of keys and indices."""
    *parents, last = path
    for key in parents:
        d = d[key]
    if value is DELETE:
        del d[last]
    else:
        d[last] = value


DELETE = object()
MALFORMED = [
    (("colour",), "red", "colour is not a known key"),
    (("cylinders", 1, "colour"), "red", "cylinders[1].colour is not a known key"),
    (("task",), DELETE, "task is missing"),
    (("start", "yaw_deg"), DELETE, "start.yaw_deg is missing"),
    (("cylinders",), {}, "cylinders must be a list"),
    (("cylinders", 1), [9.0, 2.0], "cylinders[1] must be an object"),
    (("cylinders", 1, "radius_m"), "0.5", "cylinders[1].radius_m must be a number"),
    (("cylinders", 1, "radius_m"), True, "cylinders[1].radius_m must be a number"),
    (("cylinders", 1, "radius_m"), -0.5, "cylinders[1].radius_m must be > 0"),
    (("cylinders", 1, "height_m"), 0.0, "cylinders[1].height_m must be > 0"),
    (("cylinders", 0, "north_m"), math.nan, "cylinders[0].north_m must be finite"),
    (("walls", 0, "thickness_m"), -0.2, "walls[0].thickness_m must be > 0"),
    (("walls", 0, "height_m"), -4.0, "walls[0].height_m must be > 0"),
    (("walls", 0, "to_ne_m"), [10.0], "walls[0].to_ne_m must be a list of 2 numbers"),
    (("walls", 0, "to_ne_m", 1), math.inf, "walls[0].to_ne_m[1] must be finite"),
    (("walls", 0, "to_ne_m"), [0.0, 3.0], "walls[0] has zero length"),
    (("ceiling_m",), -1.0, "ceiling_m must be > 0"),
    (("format",), "mpcgps-world/2", "format must be 'mpcgps-world/1'"),
    (("task", "velocity_ned_m_s"), [1.5, 0.0], "task.velocity_ned_m_s must be a list of 3"),
    (("task", "d_safe_m"), -0.1, "task.d_safe_m must be >= 0"),
    (("start", "down_m"), 0.5, "start.down_m must be <= 0"),
    (("start", "north_m"), 5.2, "start lies inside an obstacle"),
    (("start", "down_m"), -4.5, "start lies inside an obstacle or above the ceiling"),
    (("generator",), {"name": "maze", "seed": 1}, "generator.name must be 'forest'"),
    (("generator",), {"name": "forest", "seed": -1}, "generator.seed must be a non-negative"),
    (("seed",), 1.5, "seed must be a non-negative integer"),
]


@pytest.mark.parametrize(("path", "value", "message"), MALFORMED)
def test_malformed_file_names_file_and_field(tmp_path, path, value, message):
    d = copy.deepcopy(VALID)
    set_at(d, path, value)
    file = tmp_path / "w.json"
    file.write_text(json.dumps(d))  # NaN and Infinity are written as JSON allows them
    with pytest.raises(WorldError) as error:
        load_world(file)
    assert str(error.value).startswith(f"{file}: {message}")


def test_malformed_json_and_missing_file(tmp_path):
    file = tmp_path / "broken.json"
    file.write_text('{"format": "mpcgps-world/1", "cylinders": [}')
    with pytest.raises(WorldError, match=r"broken\.json: malformed JSON at line 1 column 44"):
        load_world(file)
    with pytest.raises(WorldError, match=r"absent\.json: cannot read"):
        load_world(tmp_path / "absent.json")
    file.write_text("[1, 2]")
    with pytest.raises(WorldError, match=r"broken\.json: the world must be an object"):
        load_world(file)


def test_names_and_files_are_resolved(tmp_path):
    with pytest.raises(WorldError, match="unknown world 'maze'"):
        make_world("maze")
    with pytest.raises(WorldError, match="neither a built-in world"):
        world_by_name_or_file("maze.json", 0)
    file = tmp_path / "mine.json"
    file.write_text(json.dumps(VALID))
    assert world_by_name_or_file(str(file), 5).name == "mine"
    assert world_by_name_or_file("winding-hallway", 5).seed == 5


def test_hallway_is_five_metres_wide_four_high_and_closed_behind():
    world = make_world("hallway")
    at = [10.0, 0.0, -1.5]
    assert range_along(world, at, [0.0, 1.0, 0.0]) == pytest.approx(2.5)
    assert range_along(world, at, [0.0, -1.0, 0.0]) == pytest.approx(2.5)
    assert range_along(world, at, [0.0, 0.0, -1.0]) == pytest.approx(2.5)  # ceiling at 4 m
    assert range_along(world, [0.0, 0.0, -1.5], [-1.0, 0.0, 0.0]) == pytest.approx(1.5)
    assert range_along(world, [0.0, 0.0, -1.5], [1.0, 0.0, 0.0]) == np.inf  # open ahead
    assert world.crash_altitude_m == 4.0


def test_forest_is_the_same_whatever_order_it_is_visited_in():
    places = [(0.0, 0.0), (120.0, -35.0), (-60.0, 80.0), (15.0, 12.0)]
    forward, backward = make_world("forest", seed=11), make_world("forest", seed=11)
    seen_forward = {p: within(forward.obstacles_near(*p, 12.0)[0], *p, 12.0) for p in places}
    seen_backward = {p: within(backward.obstacles_near(*p, 12.0)[0], *p, 12.0)
                     for p in reversed(places)}
    for p in places:
        assert len(seen_forward[p]) > 10
        np.testing.assert_array_equal(seen_forward[p], seen_backward[p])
    other = within(make_world("forest", seed=12).obstacles_near(120.0, -35.0, 12.0)[0],
                   120.0, -35.0, 12.0)
    assert not np.array_equal(other, seen_forward[(120.0, -35.0)])


def test_forest_trees_and_clear_start():
    world = make_world("forest", seed=2)
    near_start, _ = world.obstacles_near(0.0, 0.0, 8.0)
    assert len(near_start) > 0 and np.all(near_start[:, 2:] == [0.5, 4.0])
    assert np.min(np.hypot(near_start[:, 0], near_start[:, 1]) - near_start[:, 2]) >= 3.0
    assert world.crash_altitude_m == 4.0


def test_obstacles_near_reuses_its_last_answer_nearby():
    world = make_world("forest", seed=4)
    first = world.obstacles_near(50.0, 50.0, 5.0)
    assert world.obstacles_near(50.5, 50.0, 5.0)[0] is first[0]  # inside the 2 m margin
    moved = world.obstacles_near(50.0 + TILE_M, 50.0, 5.0)
    assert moved[0] is not first[0]
    assert first[0].flags.c_contiguous and first[0].dtype == np.float64


def offset_polyline(vertices, offset_m):
    """Miter offset of a polyline to its left, by intersecting the offset lines (hand method)."""
    along = np.diff(vertices, axis=0)
    along /= np.linalg.norm(along, axis=1, keepdims=True)
    left = np.column_stack([along[:, 1], -along[:, 0]])
    points = [vertices[0] + offset_m * left[0]]
    for k in range(1, len(vertices) - 1):
        a = vertices[k] + offset_m * left[k - 1]
        b = vertices[k] + offset_m * left[k]
        s = np.linalg.solve(np.column_stack([along[k - 1], -along[k]]), b - a)
        points.append(a + s[0] * along[k - 1])
    points.append(vertices[-1] + offset_m * left[-1])
    return np.array(points)


def densify(polyline, step_m):
    """Points every step_m along a polyline, vertices included."""
    pieces = [np.linspace(a, b, max(2, math.ceil(np.linalg.norm(b - a) / step_m) + 1))
              for a, b in zip(polyline[:-1], polyline[1:], strict=True)]
    return np.vstack(pieces)


def walls_only_distance(world, points_ne, altitude_m=1.5):
    """Signed distance to the walls alone at each horizontal point, at altitude_m."""
    return np.array([signed_distance(np.array([n, e, -altitude_m]), NO_CYLINDERS,
                                     np.ascontiguousarray(world.walls), np.inf, False)
                     for n, e in points_ne])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_winding_hallway_turns_length_and_continuous_walls(seed):
    centreline = winding_centreline_ne_m(seed)
    steps = np.diff(centreline, axis=0)
    np.testing.assert_allclose(np.linalg.norm(steps, axis=1), 5.0)
    assert np.linalg.norm(steps, axis=1).sum() >= 600.0
    headings_deg = np.degrees(np.arctan2(steps[:, 1], steps[:, 0]))
    turns_deg = np.diff(headings_deg)
    assert np.all(np.abs(turns_deg) <= 30.0 + 1e-9)
    assert np.max(np.abs(turns_deg)) > 20.0  # the turns are random, not all tiny
    assert headings_deg[0] == 0.0 and np.all(np.abs(headings_deg) <= 60.0 + 1e-9)
    world = make_world("winding-hallway", seed)
    assert world.ceiling_m == 4.0 and world.crash_altitude_m == 4.0
    np.testing.assert_array_equal(world.walls, make_world("winding-hallway", seed).walls)
    # The centreline is 2.5 m from the walls everywhere: 5 m clear, never folding back.
    free = walls_only_distance(world, densify(centreline[1:], 0.5))
    assert free.min() == pytest.approx(2.5, abs=1e-9)
    # Wall centrelines (offset 2.6 m) lie strictly inside a wall all along, joints included
    # (the very ends lie on end faces) ...
    for side in (2.6, -2.6):
        inside = walls_only_distance(world, densify(offset_polyline(centreline, side), 0.05))
        assert inside[1:-1].max() < 0.0
        assert inside.min() == pytest.approx(-0.1)
    # ... and both faces (offsets 2.5 and 2.7 m) lie on the walls' surface: miter joints.
    for side in (2.5, -2.5, 2.7, -2.7):
        face = walls_only_distance(world, densify(offset_polyline(centreline, side), 0.05))
        assert np.abs(face).max() < 1e-9
    # Closed 1.5 m behind the start.
    assert range_along(world, [0.0, 0.0, -1.5], [-1.0, 0.0, 0.0]) == pytest.approx(1.5)


def test_worldcli_writes_each_world(tmp_path, capsys):
    out = tmp_path / "forest.json"
    assert world_main(["forest", "--seed", "9", "--out", str(out)]) == 0
    assert str(out) in capsys.readouterr().out
    assert load_world(out).forest_seed == 9
    copied = tmp_path / "copy.json"
    assert world_main([str(out), "--out", str(copied)]) == 0
    assert json.loads(copied.read_text()) == json.loads(out.read_text())
    assert world_main(["maze", "--out", str(tmp_path / "x.json")]) == 2
    assert "unknown world 'maze'" in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()


@pytest.mark.parametrize("args, what", [
    (["maze", "--out", "{out}"], "unknown world 'maze': neither a built-in world"),
    (["forest", "--seed", "-3", "--out", "{out}"], "world seed must be a non-negative integer"),
    (["{bad}", "--out", "{out}"], "bad.json: malformed JSON at line 1"),
    (["forest", "--out", "{tmp}"], "cannot write the world file: Is a directory"),
])
def test_worldcli_says_what_is_wrong_in_one_line_as_the_other_commands(tmp_path, capsys, args,
                                                                       what):
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    out = tmp_path / "x.json"
    assert world_main([a.format(bad=bad, out=out, tmp=tmp_path) for a in args]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1 and not out.exists()
    assert captured.err.startswith("mpcgps world: ") and what in captured.err, captured.err
    assert "error:" not in captured.err and "usage" not in captured.err
