"""Yaw-turned copies of the policy step's samples: what the turned vehicle really observes."""

import math

import numpy as np

from flightstack.core.layout import OBSERVATION, OBSERVATION_WITH_RANGE
from flightstack.core.params import iris_plus
from flightstack.core.worlds import make_world
from flightstack.sim.sensors import NoiseStd
from groundstation.episode import StartState
from training.augment import turned_observations, with_turned_copies
from training.inprocess import fly_policy
from training.starts import turned_world

NO_NOISE = NoiseStd(laser_m=0.0, accel_m_s2=0.0, gyro_rad_s=0.0, attitude_rad=0.0,
                    velocity_m_s=0.0, rangefinder_m=0.0)


def uneven_rotors(observations):
    """A policy that ignores what it sees: slightly uneven rotors tilt and spin the vehicle,
    so the flight has a changing attitude, velocity and yaw."""
    hover = iris_plus().hover_speed_rad_s
    return np.tile(np.array([1.002, 0.999, 1.001, 1.0]) * hover, (len(observations), 1))


def test_a_turned_world_is_observed_as_the_turned_observations():
    world = make_world("cylinder")
    psi = math.radians(70.0)
    start = StartState((1.0, 0.4, -1.5), 0.2, (1.2, 0.3, -0.1))
    ne = np.array([start.p_ned_m[0], start.p_ned_m[1]])
    c, s = math.cos(psi), math.sin(psi)
    v = start.v_ned_m_s
    turned_start = StartState((c * ne[0] - s * ne[1], s * ne[0] + c * ne[1], start.p_ned_m[2]),
                              start.yaw_rad + psi,
                              (c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]))
    params = iris_plus()
    flown = fly_policy(uneven_rotors, world, start, 40, params, NO_NOISE, seed=1)
    turned = fly_policy(uneven_rotors, turned_world(world, psi, 0.0), turned_start, 40, params,
                        NO_NOISE, seed=1)
    assert flown.steps == turned.steps == 40
    assert np.ptp(flown.observations[:, OBSERVATION.ranges]) > 0.1  # the cylinder is seen
    expected = turned_observations(flown.observations.astype(np.float64),
                                   np.full(flown.steps, psi))
    np.testing.assert_allclose(turned.observations, expected, atol=2e-4)


def test_turning_keeps_the_body_fixed_sensors_and_undoes_itself():
    rng = np.random.default_rng(3)
    o = rng.normal(size=(50, OBSERVATION_WITH_RANGE.size))
    q = rng.normal(size=(50, 4))
    o[:, OBSERVATION.q_wxyz] = q / np.linalg.norm(q, axis=1, keepdims=True)
    yaw = rng.uniform(-np.pi, np.pi, 50)
    out = turned_observations(o, yaw)
    body = np.r_[0:30, 37:41]
    np.testing.assert_array_equal(out[:, body], o[:, body])
    np.testing.assert_allclose(np.linalg.norm(out[:, 30:32], axis=1),
                               np.linalg.norm(o[:, 30:32], axis=1))
    np.testing.assert_allclose(np.linalg.norm(out[:, OBSERVATION.q_wxyz], axis=1), 1.0)
    assert np.all(out[:, 33] >= 0)
    back = turned_observations(out, -yaw)
    same_sign = np.where(o[:, 33:34] < 0, -1.0, 1.0)
    np.testing.assert_allclose(back[:, OBSERVATION.q_wxyz], o[:, OBSERVATION.q_wxyz] * same_sign,
                               atol=1e-12)
    np.testing.assert_allclose(back[:, OBSERVATION.v_ned], o[:, OBSERVATION.v_ned], atol=1e-12)


def test_copies_point_back_at_their_originals():
    o = np.random.default_rng(0).normal(size=(7, OBSERVATION.size)).astype(np.float32)
    stacked, rows = with_turned_copies(o, 3, 5)
    assert stacked.shape == (28, OBSERVATION.size) and stacked.dtype == np.float32
    np.testing.assert_array_equal(rows, np.tile(np.arange(7), 4))
    np.testing.assert_array_equal(stacked[:7], o)
    np.testing.assert_array_equal(stacked[7:, :30], np.tile(o[:, :30], (3, 1)))
    assert not np.allclose(stacked[7:14, 30:32], o[:, 30:32])
    same, rows0 = with_turned_copies(o, 0, 5)
    assert same is o and list(rows0) == list(range(7))
