"""``QuadrotorVectorEnv``: N vehicles of a registered world as one Gymnasium vector environment,
stepped by one compiled call per step (docs/design.md §9).

``gymnasium.make_vec("mpcgps/Forest-v0", num_envs=N)`` (the registration's
``vector_entry_point``) makes it; each vehicle flies its own episodes (its own world seed,
start and sensor noise), as ``QuadrotorEnv`` does, and the batch gives, vehicle by vehicle,
what ``gymnasium.vector.SyncVectorEnv`` of N ``QuadrotorEnv`` gives (tests/unit/test_vector_env.py
checks observations, rewards, endings and infos step for step):

- **Seeds**: ``reset(seed=s)`` seeds vehicle i with s + i, ``reset(seed=[s_0, …])`` with
  s_i, ``reset()`` from fresh entropy: SyncVectorEnv's convention. ``options`` go to every
  vehicle's reset.
- **Autoreset**: Gymnasium's ``AutoresetMode.NEXT_STEP`` by default
  (``metadata["autoreset_mode"]``): the step after a vehicle's episode ended resets it (reset
  without seed or options, its generator continuing) and returns its first observation with
  reward 0, not terminated, not truncated, and its reset info; that vehicle's action is
  ignored. With ``autoreset_mode="SameStep"`` the step that ends an episode resets the vehicle
  at once and hands its last observation and info over in ``final_obs`` and ``final_info``,
  as SyncVectorEnv does (what Stable-Baselines3 expects: training/rl/batched.py).
- **Threads**: ``threads`` (default 1) is how many of numba's threads the kernel spreads the
  vehicles over, set for each step and restored after it: one by default, so that processes
  side by side (table cells, Ray workers) do not oversubscribe the cores; ``mpcgps rl train``
  and ``mpcgps bench`` give it the process's CPUs. The episodes do not depend on it.
- **Keywords**: the single environment's (``model_error``, ``sensor_noise``,
  ``observation``, ``max_duration_s``, ``backend`` ``inprocess`` only), validated by it.

A vehicle's reset is the single environment's own (``QuadrotorEnv.reset``, one per vehicle:
its start, world, preflight frames and first observation); the batch then takes the vehicle
over: its airframe state, and its episode's sensor noise drawn at once from the vehicle's
noise generator (the same normals, in the same order, as one frame at a time). Each step the
kernel (training/envs/batch.py) flies every vehicle against the obstacles near it, gathered
with ``World.obstacles_near`` into padded arrays whenever a vehicle leaves the disc gathered
last.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numba
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from flightstack.core.codec import command_from_rotor_speed, rotor_speed_from_command
from flightstack.core.errors import ConfigError
from flightstack.core.geometry import laser_directions_body
from flightstack.core.layout import CONTROL_PERIOD_S, STATE
from flightstack.core.progress import Course
from flightstack.sim.airframe import (
    CHECKS_PER_STEP,
    CLEAR,
    body_sample_points_frd,
    contact_reach_m,
    crash_reason,
    substeps_of,
)
from flightstack.sim.sensors import O_SIZE, SENSE_AT, SENSING_RADIUS_M, Z_SIZE
from training.envs import batch, spaces
from training.envs.quadrotor import DEFAULT_MAX_DURATION_S, QuadrotorEnv

REGATHER_MARGIN_M = 2.0
"""Radius gathered around a vehicle beyond what its next step needs: it moves about this far
before its obstacles are gathered again."""


class NearbyObstacles:
    """Each vehicle's nearby cylinders and walls, padded into (N, capacity, columns) arrays
    with their counts, and the disc (centre, radius) each was gathered in."""

    def __init__(self, num_envs: int, capacity: int = 32):
        self.cylinders = np.zeros((num_envs, capacity, 4))
        self.n_cylinders = np.zeros(num_envs, np.int64)
        self.walls = np.zeros((num_envs, capacity, 6))
        self.n_walls = np.zeros(num_envs, np.int64)
        self.centre_ne_m = np.zeros((num_envs, 2))
        self.radius_m = np.full(num_envs, -1.0)
        """The gathered discs' radii; negative: nothing gathered (a vehicle just reset)."""

    def refresh(self, worlds: list, s: np.ndarray, stepping: np.ndarray) -> None:
        """Gather again for each stepping vehicle whose next step leaves its disc: the
        physics' reach from vehicle state s (N, 17), then the sensors' radius."""
        speed_m_s = np.hypot(s[:, STATE.v_ned.start], s[:, STATE.v_ned.start + 1])
        need_m = SENSING_RADIUS_M + contact_reach_m(speed_m_s, CONTROL_PERIOD_S)
        offset_m = np.hypot(s[:, 0] - self.centre_ne_m[:, 0], s[:, 1] - self.centre_ne_m[:, 1])
        for i in np.flatnonzero(stepping & (offset_m + need_m > self.radius_m)):
            radius_m = need_m[i] + REGATHER_MARGIN_M
            cylinders, walls = worlds[i].obstacles_near(s[i, 0], s[i, 1], radius_m)
            self.cylinders = _fit(self.cylinders, len(cylinders))
            self.walls = _fit(self.walls, len(walls))
            self.cylinders[i, :len(cylinders)] = cylinders
            self.n_cylinders[i] = len(cylinders)
            self.walls[i, :len(walls)] = walls
            self.n_walls[i] = len(walls)
            self.centre_ne_m[i] = s[i, 0], s[i, 1]
            self.radius_m[i] = radius_m


def _fit(padded: np.ndarray, count: int) -> np.ndarray:
    """padded itself, or a copy of it twice as deep as count if count rows do not fit."""
    if count <= padded.shape[1]:
        return padded
    grown = np.zeros((padded.shape[0], 2 * count, padded.shape[2]))
    grown[:, :padded.shape[1]] = padded
    return grown


class QuadrotorVectorEnv(gymnasium.vector.VectorEnv):
    """N vehicles in a registered world, one compiled call per step (module docstring)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int, world: str = "cylinder", model_error: str = "none",
                 sensor_noise: float = 1.0, observation: str = "paper",
                 max_duration_s: float = DEFAULT_MAX_DURATION_S, backend: str = "inprocess",
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 threads: int = 1):
        if not (isinstance(num_envs, int) and num_envs >= 1):
            raise ConfigError(f"num_envs must be an int >= 1, got {num_envs!r}")
        if not (isinstance(threads, int) and 1 <= threads <= numba.config.NUMBA_NUM_THREADS):
            raise ConfigError(f"threads must be an int from 1 to {numba.config.NUMBA_NUM_THREADS}"
                              f" (this machine's), got {threads!r}")
        self.threads = threads
        """Threads the kernel spreads the vehicles over (module docstring)."""
        modes = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)
        if AutoresetMode(autoreset_mode) not in modes:
            raise ConfigError(f"autoreset_mode must be one of {', '.join(m.value for m in modes)}"
                              f", got {autoreset_mode!r}")
        self.metadata = {**self.metadata, "autoreset_mode": AutoresetMode(autoreset_mode)}
        self.envs = [QuadrotorEnv(world, model_error, sensor_noise, observation, max_duration_s,
                                  backend) for _ in range(num_envs)]
        """One single environment per vehicle: its resets and its episode's world."""
        first = self.envs[0]
        self.num_envs = num_envs
        self.scenario = first.scenario
        """The world, model error and sensor noise flown."""
        self.steps = first.steps
        """An episode's cap, in control steps."""
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        params = self.scenario.true_params
        n, h = substeps_of(CONTROL_PERIOD_S, CHECKS_PER_STEP)
        at, units, max_cm = batch.wire_table(first.layout)
        low, high = spaces.observation_bounds(first.layout)
        self._fixed = dict(
            steps=self.steps, p=params.packed(), low_rad_s=self.scenario.nominal_params
            .min_speed_rad_s, h=h, n=n, checks=CHECKS_PER_STEP,
            points_frd=body_sample_points_frd(params.collision_box_m),
            beams_frd=laser_directions_body(), sense_at=SENSE_AT,
            hover=np.full((1, 4), self.scenario.nominal_params.hover_speed_rad_s), at=at,
            units=units, max_cm=max_cm, obs_low=low.astype(np.float64),
            obs_high=high.astype(np.float64))
        self._s = np.zeros((num_envs, STATE.vehicle_size))
        self._courses: dict = {}
        """Each task's course, laid out once (keyed by the world's start and task)."""
        self._at_crash = np.zeros((num_envs, STATE.vehicle_size))
        """Each vehicle's state where its last crash happened, before the airframe froze."""
        self._airborne = np.zeros(num_envs, np.bool_)
        self._x = np.zeros((num_envs, 13))
        self._t = np.zeros(num_envs, np.int64)
        self._z = np.zeros((num_envs, self.steps, Z_SIZE))
        self._targets = dict(ceiling_m=np.zeros(num_envs), max_alt_m=np.zeros(num_envs),
                             v_star=np.zeros((num_envs, 3)), z_star=np.zeros(num_envs),
                             q_star=np.zeros((num_envs, 4)), w_star=np.zeros((num_envs, 3)),
                             d_safe=np.zeros(num_envs))
        self._stds = self._u_hover = self._weights = None
        """The sensors' stds, the hover speed and the cost's weights: every vehicle's, set
        at its reset."""
        self._readings = np.zeros((num_envs, O_SIZE))
        self._obs = np.zeros((num_envs, first.layout.size), np.float32)
        self._cost = np.zeros(num_envs)
        self._outcome = np.zeros(num_envs, np.int64)
        self._near = NearbyObstacles(num_envs)
        self._ended = np.zeros(num_envs, np.bool_)
        self._worlds: list = [None] * num_envs
        self._episode_infos = {key: np.zeros(num_envs, dtype) for key, dtype in
                               EPISODE_INFO.items()}
        """Each vehicle's episode's info values (EPISODE_INFO), set at its reset."""
        self._course_of: list = [None] * num_envs
        """Each vehicle's course (``Course``), set at its reset."""
        self._course_rows: dict | None = None
        """Course -> the vehicles flying it; None: to be grouped again (after a reset)."""

    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Reset every vehicle: vehicle i with seed + i (an int), seed[i] (a list) or fresh
        entropy (None), each with options."""
        if seed is None or isinstance(seed, int):
            seeds = [None if seed is None else seed + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
        if len(seeds) != self.num_envs:
            raise ValueError(f"need {self.num_envs} seeds, got {len(seeds)}")
        infos: dict = {}
        for i, single_seed in enumerate(seeds):
            infos = self._add_info(infos, self._reset_vehicle(i, single_seed, options), i)
        self._ended[:] = False
        return self._obs.copy(), infos

    def _reset_vehicle(self, i: int, seed: int | None, options: dict | None) -> dict:
        """The single environment's reset of vehicle i, then its state taken over; its info."""
        env = self.envs[i]
        self._obs[i], info = env.reset(seed=seed, options=options)
        sim = env.simulation
        self._s[i] = sim.vehicle.s
        self._airborne[i] = sim.vehicle.airborne
        self._x[i] = sim.frame.mocap_state
        self._t[i] = 0
        self._z[i] = sim.sensors.rng.standard_normal((self.steps, Z_SIZE))
        self._stds = sim.sensors.noise.packed()
        world = env.episode.world
        v, z, q, w, self._u_hover, self._weights, d_safe = env.step_cost.kernel_targets()
        targets = self._targets
        for name, value in (("v_star", v), ("z_star", z), ("q_star", q), ("w_star", w),
                            ("d_safe", d_safe), ("ceiling_m", world.ceiling_m),
                            ("max_alt_m", world.crash_altitude_m)):
            targets[name][i] = value
        self._worlds[i] = world
        key = (world.start, world.task)
        if key not in self._courses:
            self._courses[key] = Course(world)
        self._course_of[i] = self._courses[key]
        self._near.radius_m[i] = -1.0
        for key, values in self._episode_infos.items():
            values[i] = info[key]
        self._course_rows = None
        return info

    def step(self, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """One control step of every vehicle; those whose episode ended the step before are
        reset instead (NEXT_STEP autoreset, module docstring)."""
        resetting = self._ended.copy()
        stepping = ~resetting
        actions = np.where(resetting[:, None], 0.0, np.asarray(actions, dtype=np.float64))
        u = spaces.rotor_speed_from_action(actions)
        sent = rotor_speed_from_command(command_from_rotor_speed(u).astype(np.float32))
        near = self._near
        near.refresh(self._worlds, self._s, stepping)
        threads = numba.get_num_threads()
        numba.set_num_threads(self.threads)
        batch.step_batch(
            stepping, u, sent, self._s, self._airborne, self._x, self._t, self._z,
            stds=self._stds, cylinders=near.cylinders, n_cylinders=near.n_cylinders,
            walls=near.walls, n_walls=near.n_walls, u_hover=self._u_hover, weights=self._weights,
            readings=self._readings, obs=self._obs, cost=self._cost, outcome=self._outcome,
            at_crash=self._at_crash,
            **self._targets, **self._fixed)
        numba.set_num_threads(threads)
        terminated = stepping & (self._outcome != CLEAR)
        truncated = stepping & ~terminated & (self._t >= self.steps)
        rewards = np.where(stepping, -self._cost, 0.0)
        infos = self._step_infos(terminated)
        ended = terminated | truncated
        if self.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP:
            return self._reset_at_once(ended, rewards, terminated, truncated, infos)
        for i in np.flatnonzero(resetting):
            info = self._reset_vehicle(i, None, None)
            for key, value in info.items():
                infos[key][i] = value
        self._ended = ended
        return self._obs.copy(), rewards, terminated, truncated, infos

    def _reset_at_once(self, ended, rewards, terminated, truncated, infos):
        """SAME_STEP autoreset, as SyncVectorEnv does it: a vehicle whose episode ended is
        reset in the same step; its last observation and info go to ``final_obs`` and
        ``final_info``, its reset's observation and info take their place."""
        final_obs = np.full(self.num_envs, None, dtype=object)
        final_info: dict = {}
        for i in np.flatnonzero(ended):
            final_obs[i] = self._obs[i].copy()
            final_info = self._add_info(final_info, {k: v[i] for k, v in infos.items()
                                                     if not k.startswith("_")}, i)
            for key, value in self._reset_vehicle(i, None, None).items():
                infos[key][i] = value
        if ended.any():
            infos["final_obs"], infos["_final_obs"] = final_obs, ended.copy()
            infos["final_info"], infos["_final_info"] = final_info, ended.copy()
        return self._obs.copy(), rewards, terminated, truncated, infos

    def _step_infos(self, terminated: np.ndarray) -> dict:
        """The step's info of every vehicle, as SyncVectorEnv gathers the single
        environments' (``QuadrotorEnv._info``), every mask set."""
        crash = np.full(self.num_envs, "", dtype=object)
        for i in np.flatnonzero(terminated):
            crash[i] = crash_reason(int(self._outcome[i]), self._at_crash[i])
        infos = {"progress_m": self._progress_m(), "t_s": self._t * CONTROL_PERIOD_S,
                 "crash": crash, "cost": self._cost.copy()}
        for key, values in self._episode_infos.items():
            infos[key] = values.copy()
        every = np.ones(self.num_envs, np.bool_)
        for key in list(infos):
            infos[f"_{key}"] = every.copy()
        return infos

    def _progress_m(self) -> np.ndarray:
        """Each vehicle's progress along its task (``progress_m``), one call per course."""
        if self._course_rows is None:
            groups: dict = {}
            for i, course in enumerate(self._course_of):
                groups.setdefault(course, []).append(i)
            self._course_rows = {course: np.array(rows) for course, rows in groups.items()}
        out = np.empty(self.num_envs)
        for course, rows in self._course_rows.items():
            out[rows] = course.progress_m(self._x[rows, 0:2])
        return out

    def close_extras(self, **kwargs) -> None:
        """Close every vehicle's single environment."""
        for env in self.envs:
            env.close()


EPISODE_INFO = {"world": object, "world_seed": np.int64, "noise_seed": np.int64,
                "split": object}
"""The info keys that stay the same through an episode, with their batched dtypes."""
