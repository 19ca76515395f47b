"""The environments' vehicle: what a backend does at reset and at each step, and the
in-process backend, which steps the one ``Simulation`` (docs/design.md §9).

A backend places the vehicle at an episode's start, held in the air, answers
``PREFLIGHT_FRAMES`` frames with the hover command as the ground station's episode protocol
does before OFFBOARD and arming (groundstation/episode.py), releases it, and then flies one
motor command per control step. It reports what the vehicle said: the observation as the
onboard link carries it, the motion-capture state, and whether it crashed and why. The
in-process backend does what ``SitlServer.tick`` does in motor-level OFFBOARD, without the
links: the motor command's controls as float32, as the vehicle receives them, and the
sensors sampled after every step, a crashing one too. The MAVLink backend
(training/envs/mavlinkbackend.py) asks a lockstep vehicle process for the same, and
tests/process/test_env_backends.py finds both the same step for step.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np

from flightstack.core import codec
from flightstack.core.layout import ObservationLayout
from flightstack.core.scenario import Scenario
from flightstack.sim.sensors import NoiseStd, Sensors
from flightstack.sim.simulation import DEFAULT_HOME, Simulation
from groundstation.episode import PREFLIGHT_FRAMES
from training.envs.batch import observe_frame, wire_table
from training.envs.episodes import EpisodeStart


class Observed(NamedTuple):
    """What the vehicle reported after a reset or a step."""

    observation: np.ndarray
    """The onboard policy's input (layout.size,), float64, as the onboard link carries it."""
    state: np.ndarray
    """The motion-capture state x (13,): position, velocity NED, attitude, body rates."""
    crashed: bool
    """The vehicle crashed (in this step or before)."""
    crash_reason: str
    """The vehicle's words for the crash ('' if none)."""


class Backend(Protocol):
    """A vehicle an environment flies."""

    def reset(self, start: EpisodeStart) -> Observed:
        """Place the vehicle at the start, answer the preflight frames, release it."""

    def step(self, rotor_speed_rad_s: np.ndarray) -> Observed:
        """One control step under rotor speeds (4,) rad/s, sent as a motor command."""

    def close(self) -> None:
        """Release what the backend holds (a vehicle process, sockets)."""


class InProcessBackend:
    """The vehicle as ``SitlServer.tick`` steps it in motor-level OFFBOARD, in this process."""

    def __init__(self, scenario: Scenario, layout: ObservationLayout):
        self._scenario = scenario
        self._layout = layout
        self._noise = NoiseStd().scaled(scenario.sensor_noise)
        self._low_rad_s = scenario.nominal_params.min_speed_rad_s
        self._sim: Simulation | None = None
        self._wire = wire_table(layout)
        self._unbounded = (np.full(layout.size, -np.inf), np.full(layout.size, np.inf))

    def reset(self, start: EpisodeStart) -> Observed:
        """Place, answer PREFLIGHT_FRAMES held frames (disarmed: rotors stopped), release."""
        sensors = Sensors(np.random.default_rng(start.noise_seed), self._noise, DEFAULT_HOME[2])
        sim = self._sim = Simulation(self._scenario.true_params, start.world, sensors)
        p_ned_m, yaw_rad, v_ned_m_s = codec.decode_reset_command(start.start.reset_params())
        refused = sim.place(p_ned_m, yaw_rad, v_ned_m_s)
        if refused:
            raise ValueError(refused)
        for _ in range(PREFLIGHT_FRAMES):
            sim.motor_step(np.zeros(4), 0.0, True)
            sim.sample()
        sim.vehicle.release()
        return self._observed()

    def step(self, rotor_speed_rad_s: np.ndarray) -> Observed:
        """The motor command's rotor speeds as the vehicle receives them (float32 controls),
        through the true rotors' bias and limits, one control period, then the sensors
        sampled, as ``SitlServer.tick`` samples them after a crash too."""
        sim = self._sim
        command = codec.command_from_rotor_speed(rotor_speed_rad_s).astype(np.float32)
        sim.motor_step(codec.rotor_speed_from_command(command), self._low_rad_s, False)
        sim.sample()
        return self._observed()

    def _observed(self) -> Observed:
        sim = self._sim
        vehicle = sim.vehicle
        observation = np.empty(self._layout.size, np.float32)
        observe_frame(sim.frame.readings, *self._wire, *self._unbounded, observation)
        return Observed(observation.astype(np.float64), sim.frame.mocap_state.copy(),
                        vehicle.crashed, vehicle.crash_reason)

    def close(self) -> None:
        """Nothing to release."""
        self._sim = None

    @property
    def simulation(self) -> Simulation | None:
        """The episode's simulation (for rendering), None before the first reset."""
        return self._sim
