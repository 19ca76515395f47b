"""The batched vector environment (training/envs/vector.py) as a Stable-Baselines3 ``VecEnv``.

Stable-Baselines3 resets an environment in the step that ended its episode and hands the
last observation over in ``infos[i]["terminal_observation"]``; the batched environment does
the same in Gymnasium's ``SAME_STEP`` autoreset mode (its ``final_obs`` and ``final_info``),
so each step is one compiled call for every vehicle, and ``infos[i]`` of an ended episode is
its last step's info (its ``crash`` among them), as ``DummyVecEnv`` gives.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env import VecEnv

from training.envs.vector import QuadrotorVectorEnv


class BatchedVecEnv(VecEnv):
    """N vehicles of a world stepped in one compiled call, behind SB3's VecEnv API."""

    def __init__(self, num_envs: int, **env_kwargs):
        self.venv = QuadrotorVectorEnv(num_envs, autoreset_mode=AutoresetMode.SAME_STEP,
                                       **env_kwargs)
        super().__init__(num_envs, self.venv.single_observation_space,
                         self.venv.single_action_space)
        self._actions: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        seeds = None if self._seeds[0] is None else list(self._seeds)
        obs, _ = self.venv.reset(seed=seeds)
        self._reset_seeds()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        obs, rewards, terminated, truncated, infos = self.venv.step(self._actions)
        dones = terminated | truncated
        per_env = []
        step_items = _values(infos)
        final_items = _values(infos.get("final_info", {}))
        for i in range(self.num_envs):
            info = {k: v[i] for k, v in (final_items if dones[i] else step_items)}
            if dones[i]:
                info["terminal_observation"] = infos["final_obs"][i]
                info["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            per_env.append(info)
        return obs, rewards.astype(np.float32), dones, per_env

    def close(self) -> None:
        self.venv.close()

    def _indices(self, indices: None | int | Iterable[int]) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        return [indices] if isinstance(indices, int) else list(indices)

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self.venv.envs[i], attr_name) for i in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        for i in self._indices(indices):
            setattr(self.venv.envs[i], attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs):
        return [getattr(self.venv.envs[i], method_name)(*method_args, **method_kwargs)
                for i in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None] * self.num_envs


def _values(infos: dict) -> list[tuple[str, np.ndarray]]:
    """The batched info's (key, values) pairs, masks and the final observation's keys left
    out: what each vehicle's SB3 info is made of."""
    return [(k, v) for k, v in infos.items()
            if not k.startswith("_") and k not in ("final_obs", "final_info")]
