"""Training conditions: counts, spread, clearance and the infeasible-start error."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flightstack.core.errors import ConfigError
from flightstack.core.geometry import signed_distance
from flightstack.core.params import iris_plus
from flightstack.core.quaternion import quat_from_euler
from flightstack.core.registry import WORLDS
from flightstack.core.worlds import make_world
from groundstation.conditions import (
    MIN_START_CLEARANCE_M,
    Condition,
    check_clearance,
    condition,
    conditions,
)


def east_offsets(world_name):
    return np.array([c.p_ned_m[1] for c in conditions(WORLDS[world_name])])


def test_counts_are_the_papers():
    assert len(conditions(WORLDS["cylinder"])) == 18
    assert len(conditions(WORLDS["hallway"])) == 6
    for name in ("cylinder", "hallway"):
        made = conditions(WORLDS[name])
        assert [c.index for c in made] == list(range(len(made)))
        assert {c.world_name for c in conditions(WORLDS[name])} == {name}


def test_cylinder_starts_spread_across_the_cylinder():
    np.testing.assert_allclose(east_offsets("cylinder"), np.linspace(-1.7, 1.7, 18),
                               atol=1e-15)
    for c in conditions(WORLDS["cylinder"]):
        assert c.p_ned_m[0] == 0.0 and c.p_ned_m[2] == -1.5
    east = np.abs(east_offsets("cylinder"))
    assert east.min() > 0.05  # nobody on the axis, where left and right tie
    world = make_world("cylinder")
    band_m = world.cylinders[0, 2] + world.task.d_safe_m  # 1.2 m
    assert np.count_nonzero(east < band_m) == 12  # must swerve
    half_width_m = 0.5 * iris_plus().collision_box_m[1]  # 0.235 m
    hits = east < world.cylinders[0, 2] + half_width_m
    assert np.count_nonzero(hits) == 8  # would hit it flying straight
    assert np.count_nonzero(east > band_m) == 6  # pass clear flying straight


def test_hallway_starts_spread_across_the_entrance():
    world = make_world("hallway")
    np.testing.assert_allclose(east_offsets("hallway"),
                               world.start.east_m + np.linspace(-1.25, 1.25, 6), atol=1e-15)
    for c in conditions(WORLDS["hallway"]):
        assert c.p_ned_m[0] == world.start.north_m
        assert c.p_ned_m[2] == -1.5


@pytest.mark.parametrize("name", ["cylinder", "hallway"])
def test_starts_fly_the_task_velocity_level_and_facing_north(name):
    world = make_world(name)
    for c in conditions(WORLDS[name]):
        assert c.yaw_rad == 0.0
        assert c.v_ned_m_s == tuple(world.task.velocity_ned_m_s) == (1.5, 0.0, 0.0)
        x = c.initial_state()
        np.testing.assert_array_equal(x[0:3], c.p_ned_m)
        np.testing.assert_array_equal(x[3:6], c.v_ned_m_s)
        np.testing.assert_allclose(x[6:10], quat_from_euler(0.0, 0.0, 0.0))
        np.testing.assert_array_equal(x[10:13], 0.0)


@pytest.mark.parametrize("name", ["cylinder", "hallway"])
def test_every_start_has_clearance(name):
    world = make_world(name)
    for c in conditions(WORLDS[name]):
        p = np.array(c.p_ned_m)
        sd = signed_distance(p, world.cylinders, world.walls, world.ceiling_m, True)
        assert sd >= MIN_START_CLEARANCE_M
        assert check_clearance(c, world) == pytest.approx(sd)
    if name == "hallway":  # the outer starts are 1.25 m from the walls' inner faces
        assert min(signed_distance(np.array(c.p_ned_m), world.cylinders, world.walls,
                                   world.ceiling_m, True)
                   for c in conditions(WORLDS[name])) == pytest.approx(1.25)


def test_an_infeasible_start_is_a_config_error_naming_it():
    world = make_world("cylinder")
    north = (1.5, 0.0, 0.0)
    inside = Condition("cylinder", 99, (5.0, 0.3, -1.5), 0.0, north, north, 1.5)
    with pytest.raises(ConfigError, match=r"cylinder\[99\].*clearance -0.200 m < 0.5"):
        check_clearance(inside, world)
    close = Condition("cylinder", 7, (5.0, 0.8, -1.5), 0.0, north, north, 1.5)  # 0.3 m away
    with pytest.raises(ConfigError, match=r"cylinder\[7\]"):
        check_clearance(close, world)
    low = Condition("hallway", 3, (0.0, 0.0, -0.2), 0.0, north, north, 1.5)  # 0.2 m up
    with pytest.raises(ConfigError, match=r"hallway\[3\]"):
        check_clearance(low, make_world("hallway"))


def test_condition_lookup_and_errors():
    assert condition(WORLDS["hallway"], 2) == conditions(WORLDS["hallway"])[2]
    assert condition(WORLDS["cylinder"], 17).name == "cylinder[17]"
    with pytest.raises(ConfigError, match="0..5"):
        condition(WORLDS["hallway"], 6)
    with pytest.raises(ConfigError, match="forest"):
        conditions(WORLDS["forest"])
    with pytest.raises(dataclasses.FrozenInstanceError):
        conditions(WORLDS["cylinder"])[0].yaw_rad = 1.0
