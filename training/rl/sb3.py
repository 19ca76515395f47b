"""Stable-Baselines3's PPO or SAC on an environment, checkpointed so that a run killed at any
moment continues where its newest checkpoint left it (docs/usage.md, ``mpcgps rl train``).

A checkpoint (training/rl/checkpoints.py), taken at the first rollout boundary past every
``checkpoint_every`` steps and at the end, holds the model (``model.zip``: weights, optimiser
state and the step count), VecNormalize's running statistics (``vecnormalize.pkl``), SAC's
replay buffer (``replay_buffer.pkl``) and the episodes flown so far with their crashes
(``episodes.json``). A restart loads them and trains the steps left; its
environments and generators are seeded from (seed, step count), so it does not fly again the
episodes it flew from the start. At the end the actor is exported as ``policy.onnx``
(training/rl/export.py). Training runs torch on one thread: the networks are small, and the
cores are the environments'.
"""

from __future__ import annotations

import json
import logging
import pickle
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import (
    DummyVecEnv,
    SubprocVecEnv,
    VecEnv,
    VecMonitor,
    VecNormalize,
)

from flightstack.core.errors import ConfigError
from flightstack.core.layout import OBSERVATIONS
from flightstack.core.provenance import commit as source_commit
from training.envs import env_id
from training.envs.spaces import observation_bounds, rotor_speed_from_action
from training.rl import checkpoints
from training.rl.config import RlConfig
from training.rl.export import Standardize, export_actor

log = logging.getLogger(__name__)

CLASSES: dict[str, type[BaseAlgorithm]] = {"ppo": PPO, "sac": SAC}
"""--algo -> the Stable-Baselines3 class."""
VEC_ENV_CLASSES = {"dummy": DummyVecEnv, "subproc": SubprocVecEnv}
"""--vec-env -> Stable-Baselines3's vectorisation."""
MODEL, STATISTICS, REPLAY, TALLY = ("model.zip", "vecnormalize.pkl", "replay_buffer.pkl",
                                    "episodes.json")
"""A checkpoint's files."""
MAX_BUFFER = 1_000_000
"""SAC's replay buffer holds min(steps, MAX_BUFFER) transitions (Stable-Baselines3's
default size; a run never needs more than its steps)."""


def vector_env(config: RlConfig, seed: int) -> VecEnv:
    """The run's config.envs environments, env i seeded seed + i: the batched vector
    environment (one compiled call per step) under VecMonitor, or single environments each in
    a Monitor in a DummyVecEnv or SubprocVecEnv (the id names its module, so that a
    SubprocVecEnv's fresh processes register it)."""
    if config.vec_env == "batched":
        from training.rl.batched import BatchedVecEnv

        env = BatchedVecEnv(config.envs, threads=config.kernel_threads, **config.env_kwargs)
        env.seed(seed)
        return VecMonitor(env)
    return make_vec_env(f"training.envs:{env_id(config.world)}", n_envs=config.envs, seed=seed,
                        env_kwargs=config.env_kwargs, vec_env_cls=VEC_ENV_CLASSES[config.vec_env])


def new_model(config: RlConfig, env: VecEnv, seed: int) -> BaseAlgorithm:
    """A fresh model of config.algo with config.params; ConfigError for a keyword the
    algorithm does not take."""
    params = dict(config.params)
    if config.algo == "sac":
        params.setdefault("buffer_size", min(config.steps, MAX_BUFFER))
    try:
        return CLASSES[config.algo]("MlpPolicy", env, seed=seed, device="cpu", verbose=0,
                                       **params)
    except TypeError as exc:
        raise ConfigError(f"--param: {exc}") from None


@dataclass
class Tally:
    """The episodes a run has flown while learning, and how many ended in a crash (the
    paper's training crashes: the safety argument for guided policy search)."""

    episodes: int = 0
    crashes: int = 0

    def count(self, dones, infos) -> None:
        """Add the episodes that ended in this vector step (an info's ``crash`` names one)."""
        for done, info in zip(dones, infos, strict=True):
            if done:
                self.episodes += 1
                self.crashes += int(bool(info.get("crash")))


class Checkpoints(BaseCallback):
    """Count the episodes; save a checkpoint at the first rollout boundary past each multiple
    of every."""

    def __init__(self, config: RlConfig, env: VecEnv, start: int, tally: Tally):
        super().__init__()
        self._config = config
        self._env = env
        self.tally = tally
        self._next = (start // config.checkpoint_every + 1) * config.checkpoint_every

    def _on_rollout_start(self) -> None:
        if self.num_timesteps >= self._next:
            save(self._config, self.model, self._env, self.tally)
            self._next = (self.num_timesteps // self._config.checkpoint_every + 1) \
                * self._config.checkpoint_every

    def _on_step(self) -> bool:
        self.tally.count(self.locals["dones"], self.locals["infos"])
        return True


def save(config: RlConfig, model: BaseAlgorithm, env: VecEnv, tally: Tally) -> None:
    """One checkpoint of the model at its step count (module docstring)."""
    steps = int(model.num_timesteps)
    folder = checkpoints.folder_of(config.out, steps)
    model.save(folder / MODEL)
    (folder / TALLY).write_text(json.dumps(asdict(tally)))
    if isinstance(env, VecNormalize):
        with open(folder / STATISTICS, "wb") as f:
            pickle.dump(env, f)
    if config.algo == "sac":
        model.save_replay_buffer(folder / REPLAY)
    checkpoints.commit(folder, steps)
    log.info("checkpoint at %d steps", steps)


def restore(config: RlConfig) -> tuple[BaseAlgorithm, VecEnv, Tally]:
    """The model, its environments and its episodes so far: from the newest checkpoint if
    there is one, else new."""
    found = checkpoints.newest(config.out)
    start = found[1] if found else 0
    seed = checkpoints.seed_at(config.seed, start)
    env = vector_env(config, seed)
    if found is None:
        if config.normalize:
            env = VecNormalize(env)
        return new_model(config, env, seed), env, Tally()
    folder = found[0]
    tally = Tally(**json.loads((folder / TALLY).read_text()))
    if config.normalize:
        env = VecNormalize.load(str(folder / STATISTICS), env)
    model = CLASSES[config.algo].load(folder / MODEL, env=env, device="cpu")
    model.set_random_seed(seed)
    if config.algo == "sac":
        model.load_replay_buffer(folder / REPLAY)
    log.info("resumed from %s at %d steps", folder, start)
    return model, env, tally


def actor_of(model: BaseAlgorithm) -> torch.nn.Module:
    """The model's deterministic action of standardised observations, as a module."""
    policy = model.policy
    if isinstance(model, PPO):
        return _PpoMean(policy)
    return _SacMode(policy.actor)


class _PpoMean(torch.nn.Module):
    """PPO's Gaussian mean: features, the actor's latent, action_net."""

    def __init__(self, policy):
        super().__init__()
        self.policy = policy

    def forward(self, o: torch.Tensor) -> torch.Tensor:
        p = self.policy
        features = p.extract_features(o, p.pi_features_extractor)
        return p.action_net(p.mlp_extractor.forward_actor(features))


class _SacMode(torch.nn.Module):
    """SAC's squashed Gaussian mode: tanh of the actor's mean."""

    def __init__(self, actor):
        super().__init__()
        self.actor = actor

    def forward(self, o: torch.Tensor) -> torch.Tensor:
        a = self.actor
        return torch.tanh(a.mu(a.latent_pi(a.extract_features(o, a.features_extractor))))


def library_rotor_speeds(model: BaseAlgorithm, statistics: VecNormalize | None,
                         layout_name: str):
    """o (N, size) -> the rotor speeds (N, 4) of Stable-Baselines3's own deterministic action:
    the environment's clip to the Box, VecNormalize's normalize_obs, predict, the env's
    action mapping."""
    low, high = observation_bounds(OBSERVATIONS[layout_name])

    def reference(o: np.ndarray) -> np.ndarray:
        clipped = np.clip(o, low, high)
        if statistics is not None:
            clipped = statistics.normalize_obs(clipped)
        action, _ = model.predict(clipped.astype(np.float32), deterministic=True)
        return rotor_speed_from_action(action)

    return reference


def export(config: RlConfig, model: BaseAlgorithm, env: VecEnv) -> Path:
    """DIR/policy.onnx of the model's actor (training/rl/export.py)."""
    statistics = env if isinstance(env, VecNormalize) else None
    standardize = None if statistics is None else Standardize(
        statistics.obs_rms.mean, statistics.obs_rms.var, statistics.epsilon, statistics.clip_obs)
    meta = {"task": config.world, "model_error": config.model_error, "variant": config.variant,
            "iterations": int(model.num_timesteps), "seed": config.seed,
            "commit": source_commit()}
    return export_actor(actor_of(model), OBSERVATIONS[config.observation], standardize,
                        library_rotor_speeds(model, statistics, config.observation),
                        config.out / "policy.onnx", meta)


def train(config: RlConfig) -> dict:
    """Train (or continue) the run to config.steps, checkpoint it, export its policy; a
    summary: steps, the episodes flown while learning and how many crashed, the recent
    episodes' (up to 100) mean return and length, the policy's path."""
    torch.set_num_threads(1)
    config.check_folder()
    model, env, tally = restore(config)
    config.write_record()
    try:
        left = config.steps - int(model.num_timesteps)
        if left > 0:
            model.learn(left, callback=Checkpoints(config, env, int(model.num_timesteps), tally),
                        reset_num_timesteps=False)
            save(config, model, env, tally)
        episodes = list(model.ep_info_buffer or ())
        return {"steps": int(model.num_timesteps), "episodes": tally.episodes,
                "crashes": tally.crashes,
                "return_mean": float(np.mean([e["r"] for e in episodes])) if episodes else None,
                "length_mean": float(np.mean([e["l"] for e in episodes])) if episodes else None,
                "policy": str(export(config, model, env))}
    finally:
        env.close()
