"""The training set: the paper's conditions by default, varied starts and turned tasks."""

import math

import numpy as np
import pytest

from flightstack.core.errors import ConfigError
from flightstack.core.geometry import signed_distance
from flightstack.core.registry import WORLDS
from flightstack.core.worlds import make_world
from groundstation.conditions import conditions
from training.config import config_from_toml
from training.starts import SITE_SPACING_M, assigned, training_set


def test_default_lists_give_the_papers_conditions_in_the_task_world():
    for task in ("cylinder", "hallway"):
        world, chosen = training_set(WORLDS[task], range(len(conditions(WORLDS[task]))))
        assert world.name == task and chosen == list(conditions(WORLDS[task]))
        for c in chosen:
            assert c.task_velocity_ned_m_s == (1.5, 0.0, 0.0) and c.task_altitude_m == 1.5


def test_assigned_uses_every_value_equally_often_in_a_fixed_order():
    a = assigned([0.0, 1.0, 2.0], 18, 0)
    assert sorted(a.tolist()) == [0.0] * 6 + [1.0] * 6 + [2.0] * 6
    np.testing.assert_array_equal(a, assigned([0.0, 1.0, 2.0], 18, 0))
    assert not np.array_equal(a, assigned([0.0, 1.0, 2.0], 18, 1))  # decorrelated lists
    assert not np.array_equal(a, np.resize([0.0, 1.0, 2.0], 18))  # not in index order


def clearance(world, p):
    cylinders, walls = world.obstacles_near(p[0], p[1], 20.0)
    return signed_distance(np.asarray(p, float), cylinders, walls, world.ceiling_m, False)


@pytest.mark.parametrize("task", ["cylinder", "hallway"])
def test_turned_tasks_keep_each_starts_geometry_and_aim_along_the_heading(task):
    paper = conditions(WORLDS[task])
    world, varied = training_set(WORLDS[task], range(len(paper)), speeds_m_s=[0.0, 2.0],
                                 altitudes_m=[1.0, 2.0], vertical_speeds_m_s=[-0.5, 0.5],
                                 headings_deg=[-30.0, 0.0, 25.0])
    sites = {round(c.p_ned_m[1] / SITE_SPACING_M) for c in varied}
    assert sites == {0, 1, 2}  # one copy of the task world per heading
    for p, c in zip(paper, varied, strict=True):
        heading = c.yaw_rad - p.yaw_rad
        assert round(math.degrees(heading)) in (-30, 0, 25)
        along = np.array([math.cos(c.yaw_rad), math.sin(c.yaw_rad)])
        speed = float(np.hypot(*c.v_ned_m_s[:2]))
        assert speed in (pytest.approx(0.0), pytest.approx(2.0))
        np.testing.assert_allclose(np.array(c.v_ned_m_s[:2]), speed * along, atol=1e-12)
        assert c.v_ned_m_s[2] in (-0.5, 0.5)
        np.testing.assert_allclose(c.task_velocity_ned_m_s, (*(1.5 * along), 0.0), atol=1e-12)
        assert c.task_altitude_m == -c.p_ned_m[2] and c.task_altitude_m in (1.0, 2.0)
        # The obstacles seen from the start are the paper start's, turned: same clearances at
        # the start and 4 m ahead along the task direction.
        for ahead_m in (0.0, 4.0):
            here = (*(np.array(c.p_ned_m[:2]) + ahead_m * along), -1.5)
            there = (p.p_ned_m[0] + ahead_m, p.p_ned_m[1], -1.5)
            assert clearance(world, here) == pytest.approx(clearance(make_world(task), there))


def test_along_offsets_move_each_start_along_its_task_direction():
    paper = conditions(WORLDS["cylinder"])
    _, moved = training_set(WORLDS["cylinder"], range(18), along_offsets_m=[-3.0, 0.0],
                            headings_deg=[0.0])
    offsets = sorted(round(c.p_ned_m[0] - p.p_ned_m[0], 9) for p, c in zip(paper, moved,
                                                                            strict=True))
    assert offsets == [-3.0] * 9 + [0.0] * 9
    assert all(c.p_ned_m[1:] == p.p_ned_m[1:] for p, c in zip(paper, moved, strict=True))


def test_yaw_offsets_turn_the_start_but_not_the_task():
    _, varied = training_set(WORLDS["hallway"], range(6), speeds_m_s=[2.0],
                             yaw_offsets_deg=[-30.0, 30.0])
    for c in varied:
        assert round(math.degrees(c.yaw_rad)) in (-30, 30)
        np.testing.assert_allclose(c.v_ned_m_s[:2], 2.0 * np.array([math.cos(c.yaw_rad),
                                                                     math.sin(c.yaw_rad)]))
        assert c.task_velocity_ned_m_s == pytest.approx((1.5, 0.0, 0.0))  # along the hallway


def test_lateral_spread_stretches_the_starts_across_the_hallway_and_keeps_the_rest():
    paper = conditions(WORLDS["hallway"])
    _, wide = training_set(WORLDS["hallway"], range(6), lateral_spread_m=1.9)
    centre = make_world("hallway").start.east_m
    east = [c.p_ned_m[1] - centre for c in wide]
    assert max(east) == pytest.approx(1.9) and min(east) == pytest.approx(-1.9)
    for p, c in zip(paper, wide, strict=True):
        assert (c.p_ned_m[0], c.p_ned_m[2], c.yaw_rad, c.v_ned_m_s) == \
            (p.p_ned_m[0], p.p_ned_m[2], p.yaw_rad, p.v_ned_m_s)
        assert (c.p_ned_m[1] - centre) * (p.p_ned_m[1] - centre) >= 0  # same side, farther out
    with pytest.raises(ConfigError, match="clearance"):
        training_set(WORLDS["hallway"], range(6), lateral_spread_m=2.45)  # at the wall
    assert config_from_toml("[start]\nlateral_spread_m = 1.9\n").start.lateral_spread_m == 1.9


def test_a_varied_start_too_close_to_the_ground_is_a_config_error():
    with pytest.raises(ConfigError, match=r"cylinder\[\d+\].*clearance"):
        training_set(WORLDS["cylinder"], range(18), altitudes_m=[0.3])


def test_the_start_lists_are_read_from_the_config():
    config = config_from_toml("[start]\nspeeds_m_s = [0, 1.5]\nheadings_deg = [-20, 20]\n")
    assert config.start.speeds_m_s == (0.0, 1.5) and config.start.headings_deg == (-20.0, 20.0)
    assert config_from_toml("").start.altitudes_m == ()
    with pytest.raises(ConfigError, match="speeds_m_s: must be >= 0"):
        config_from_toml("[start]\nspeeds_m_s = [-1.0]\n")
    with pytest.raises(ConfigError, match="altitudes_m: must be > 0"):
        config_from_toml("[start]\naltitudes_m = [0.0]\n")

