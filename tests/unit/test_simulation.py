"""One Simulation under the SITL server and the in-process evaluator: the same states, step for
step, from the same start and noise seed (issue G)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.core import codec, modes
from flightstack.core.codec import mavlink
from flightstack.core.layout import OBSERVATION
from flightstack.core.observation import observation_from_frame
from flightstack.core.params import model_error_pair
from flightstack.core.scenario import resolve_scenario
from flightstack.core.worlds import make_world
from flightstack.mavlink.inbox import MotorCommand
from flightstack.server import SitlConfig, SitlServer
from flightstack.sim.simulation import Simulation, reset_refusal
from groundstation.episode import StartState
from training.inprocess import fly_policy

STEPS = 120


def levelling_policy(hover_rad_s: float):
    """A policy that reads the observation: holds the climb rate at zero and the attitude near
    a slight nose-down pitch (so it flies forward and meets obstacles), by the quad-X mixer."""
    def policy(o: np.ndarray) -> np.ndarray:
        o = np.atleast_2d(o).astype(np.float64)
        q, w = o[:, OBSERVATION.q_wxyz], o[:, OBSERVATION.w_frd]
        climb = 80.0 * o[:, OBSERVATION.v_ned][:, 2]
        roll = 400.0 * q[:, 1] + 40.0 * w[:, 0]
        pitch = 400.0 * (q[:, 2] + 0.04) + 40.0 * w[:, 1]
        mix = np.column_stack([roll - pitch, -roll + pitch, -roll - pitch, roll + pitch])
        return hover_rad_s + climb[:, None] + mix
    return policy


@pytest.mark.parametrize("world_name, model_error, seed", [
    ("forest", "rotor-bias", 11), ("winding-hallway", "perturbed", 4), ("cylinder", "none", 0)])
def test_server_and_evaluator_fly_the_same_states(world_name, model_error, seed):
    world = make_world(world_name, seed)
    start = StartState((0.0, 0.0, -1.5), math.radians(10.0), (1.2, 0.1, 0.0))
    flown = resolve_scenario(world=world_name, model_error=model_error)
    true_params, nominal = flown.true_params, flown.nominal_params
    policy = levelling_policy(nominal.hover_speed_rad_s)
    in_process = fly_policy(policy, world, start, STEPS, true_params, seed=seed, nominal=nominal)

    config = SitlConfig(scenario=flown, seed=seed, log_dir=None,
                        lockstep=True, gcs_local_port=0, gcs_remote_port=0, api_local_port=0,
                        api_remote_port=0)  # ports the OS picks; nothing sent
    states = []
    with SitlServer(config, world) as server:
        assert server.reset_episode(start.p_ned_m, start.yaw_rad, start.v_ned_m_s) == ""
        states.append(server.vehicle.x)
        for k in range(STEPS):
            o = observation_from_frame(server.frame).astype(np.float32)  # as the record keeps it
            np.testing.assert_array_equal(o, in_process.observations[k], err_msg=f"step {k}")
            u = policy(o[None, :])[0]
            server.inbox.put(MotorCommand(
                tuple(np.clip(codec.command_from_rotor_speed(u), 0, 1).tolist()),
                codec.time_usec(server.t_s), "api"))
            if k == 0:
                server.drain()
                assert server.command(mavlink.MAV_CMD_DO_SET_MODE, modes.MODE_FLAG_CUSTOM,
                                      modes.MAIN_OFFBOARD).reason == ""
                assert server.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).reason == ""
            server.tick()
            states.append(server.vehicle.x)
            if server.vehicle.crashed:
                break
    assert len(states) == in_process.states.shape[0]
    np.testing.assert_array_equal(np.array(states), in_process.states)
    assert server.vehicle.crashed == in_process.crashed


def test_reset_refusals():
    world = make_world("cylinder")
    assert reset_refusal(world, np.array([0.0, 0.0, -1.5])) == ""
    assert "below the ground" in reset_refusal(world, np.array([0.0, 0.0, 0.2]))
    assert "clearance" in reset_refusal(world, np.array([5.0, 0.6, -1.5]))  # cylinder at n=5
    sim = Simulation(model_error_pair("none")[0], world, None)
    assert "clearance" in sim.place([5.0, 0.0, -1.5], 0.0)  # refused before any sampling
