"""``QuadrotorEnv``: one vehicle of a registered world as a Gymnasium environment
(docs/design.md §9).

Observation: the deployed policy's input (training/envs/spaces.py), as the onboard link
carries it. Action: the four rotor speeds scaled to [-1, 1]. Reward: minus the paper's task
cost of the step (training/envs/episodes.py). ``terminated`` at a crash (``info["crash"]``
names the cause), ``truncated`` at ``max_duration_s``. ``info`` also carries the distance
made good along the task (``progress_m``), the simulated time, the episode's world and seeds,
and the step's cost. ``reset(seed=…)`` makes the same episode for the same seed and options;
``options={"split": "test"}`` flies the test worlds (training/envs/episodes.py).

The keyword arguments are the command lines': ``model_error`` and ``sensor_noise`` as
``mpcgps sitl`` takes them, ``observation`` as a training config's (``paper``,
``paper+range``), ``max_duration_s``, ``backend`` (``inprocess``: the one ``Simulation``,
training/envs/backends.py; ``mavlink``: a lockstep vehicle process over its instrumented API
link, started at the first reset and stopped at ``close()``,
training/envs/mavlinkbackend.py; both fly the same episode step for step), ``render_mode``
(``rgb_array``: a top and a side view, training/envs/render.py; the picture is drawn from the
episode's world and the reported states, so either backend renders).
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

from flightstack.core.errors import ConfigError
from flightstack.core.layout import CONTROL_PERIOD_S, OBSERVATIONS
from flightstack.core.registry import WorldSpec
from flightstack.core.scenario import resolve_scenario
from training.envs import spaces
from training.envs.backends import Backend, InProcessBackend, Observed
from training.envs.episodes import EpisodeStart, StepCost, draw_start, steps_of
from training.envs.mavlinkbackend import MavlinkBackend

BACKENDS = ("inprocess", "mavlink")
"""The ``backend`` keyword's choices."""
DEFAULT_MAX_DURATION_S = 7.5
"""An episode's default cap: the paper's training episode (T = 150 steps, §V-C)."""


class QuadrotorEnv(gymnasium.Env):
    """One vehicle in a registered world (module docstring)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(round(1 / CONTROL_PERIOD_S))}

    def __init__(self, world: str | WorldSpec = "cylinder", model_error: str = "none",
                 sensor_noise: float = 1.0, observation: str = "paper",
                 max_duration_s: float = DEFAULT_MAX_DURATION_S, backend: str = "inprocess",
                 render_mode: str | None = None):
        if observation not in OBSERVATIONS:
            raise ConfigError(f"observation must be one of {', '.join(OBSERVATIONS)}, "
                              f"got {observation!r}")
        if backend not in BACKENDS:
            raise ConfigError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ConfigError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if not (isinstance(sensor_noise, int | float) and sensor_noise >= 0):
            raise ConfigError(f"sensor_noise must be a number >= 0, got {sensor_noise!r}")
        self.scenario = resolve_scenario(world, model_error, sensor_noise=float(sensor_noise),
                                         split="training")
        """The world, model error (true and nominal parameters) and sensor noise flown."""
        self.layout = OBSERVATIONS[observation]
        self.steps = steps_of(max_duration_s)
        """The episode's cap, in control steps."""
        self.render_mode = render_mode
        self.observation_space = spaces.observation_space(self.layout)
        self.action_space = spaces.action_space()
        self._low, self._high = spaces.observation_bounds(self.layout)
        self._backend_name = backend
        self._backend: Backend | None = None
        self.episode: EpisodeStart | None = None
        """The present episode's world and start."""
        self._cost: StepCost | None = None
        self._last: Observed | None = None
        self._t = 0
        self._path: list[np.ndarray] = []

    def _make_backend(self) -> Backend:
        if self._backend_name == "mavlink":
            return MavlinkBackend(self.scenario, self.layout)
        return InProcessBackend(self.scenario, self.layout)

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        if self._backend is None:
            self._backend = self._make_backend()
        self.episode = draw_start(self.scenario, self.np_random, options)
        self._cost = StepCost(self.episode.world, self.scenario, self.steps)
        self._last = self._backend.reset(self.episode)
        self._t = 0
        self._path = [self._last.state]
        return self._observation(), self._info(cost=0.0)

    def step(self, action) -> tuple[np.ndarray, float, bool, bool, dict]:
        if self._last is None:
            raise gymnasium.error.ResetNeeded("call reset() before step()")
        if self._last.crashed or self._t >= self.steps:
            raise gymnasium.error.ResetNeeded("the episode has ended: call reset()")
        u = spaces.rotor_speed_from_action(action)
        cost = self._cost.step(self._last.state, u)
        self._last = self._backend.step(u)
        self._t += 1
        self._path.append(self._last.state)
        terminated = self._last.crashed
        if terminated:
            cost += self._cost.crash(self._last.state, self._t)
        truncated = not terminated and self._t >= self.steps
        return self._observation(), -cost, terminated, truncated, self._info(cost=cost)

    def _observation(self) -> np.ndarray:
        return np.minimum(np.maximum(self._last.observation, self._low), self._high).astype(
            np.float32)

    def _info(self, cost: float) -> dict:
        episode = self.episode
        return {"progress_m": self._cost.progress_m(self._last.state),
                "t_s": self._t * CONTROL_PERIOD_S, "crash": self._last.crash_reason,
                "cost": cost, "world": episode.world_name, "world_seed": episode.world_seed,
                "noise_seed": episode.noise_seed, "split": episode.split}

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array" or self.episode is None:
            return None
        from training.envs.render import draw_views  # matplotlib: only when rendering

        return draw_views(self.episode.world, np.array(self._path), self._last.observation,
                          self.layout, self._t * CONTROL_PERIOD_S, self._last.crash_reason)

    @property
    def step_cost(self) -> StepCost | None:
        """The episode's step cost (None before the first reset): its task cost's kernel
        targets are the batched environment's for the vehicle (training/envs/vector.py)."""
        return self._cost

    @property
    def simulation(self):
        """The episode's in-process ``Simulation`` (None before the first reset): where the
        batched environment takes each vehicle over after its reset (training/envs/vector.py).
        """
        return None if self._backend is None else self._backend.simulation

    def close(self) -> None:
        if self._backend is not None:
            self._backend.close()
            self._backend = None
        super().close()
