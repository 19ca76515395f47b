"""RLlib's PPO (the new API stack: RLModule, Learner, EnvRunners) on an environment, on Ray,
checkpointed and resumed as the Stable-Baselines3 backend is (docs/usage.md).

Each of ``envs`` env runners flies one environment, built in the runner's process from the
run's keywords (QuadrotorEnv, training/envs/quadrotor.py); the learner runs in the driver. A
checkpoint (training/rl/checkpoints.py) is the algorithm's own (``algorithm/``: module,
optimiser, connectors), taken after the first training iteration past every
``checkpoint_every`` sampled steps and at the end; the step count is the checkpoint's, and a
restart adds the steps it samples to it. The actor exported as ``policy.onnx`` is the module's
inference forward, its Gaussian mean (RLlib's deterministic action), with the observation
clipped to the Box and no standardisation (RLlib's PPO has none by default).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import torch

from flightstack.core.errors import ConfigError
from flightstack.core.layout import CONTROL, OBSERVATIONS
from flightstack.core.provenance import commit as source_commit
from training.envs.spaces import observation_bounds, rotor_speed_from_action
from training.rl import checkpoints
from training.rl.config import RlConfig
from training.rl.export import export_actor

log = logging.getLogger(__name__)

ENV_NAME = "mpcgps-quadrotor"
"""The environment's name in RLlib's registry (its keywords come with the env_config)."""
ALGORITHM = "algorithm"
"""The algorithm's checkpoint folder inside a checkpoint."""


def make_env(env_config: dict):
    """One QuadrotorEnv of the run's keywords (RLlib passes env_config)."""
    from training.envs.quadrotor import QuadrotorEnv

    return QuadrotorEnv(**env_config)


def algorithm_config(config: RlConfig, seed: int):
    """The PPOConfig of the run: env runners, one local learner, config.params to training();
    ConfigError for a keyword training() does not take."""
    from ray.rllib.algorithms.ppo import PPOConfig

    ppo = (PPOConfig().environment(ENV_NAME, env_config=config.env_kwargs).framework("torch")
           .env_runners(num_env_runners=config.envs, num_envs_per_env_runner=1)
           .learners(num_learners=0).debugging(seed=seed))
    try:
        return ppo.training(**config.params)
    except TypeError as exc:
        raise ConfigError(f"--param: {exc}") from None


class DeterministicMean(torch.nn.Module):
    """The RLModule's inference forward: its action distribution's inputs, the Gaussian's mean
    (the first 4 columns: the rest is its log std; gathered by constant indices, so that the
    graph's output width is static, as a slice's is not when traced)."""

    def __init__(self, module):
        super().__init__()
        self.module = module
        self.register_buffer("mean_columns", torch.arange(CONTROL.size))

    def forward(self, o: torch.Tensor) -> torch.Tensor:
        inputs = self.module.forward_inference({"obs": o})["action_dist_inputs"]
        return torch.index_select(inputs, 1, self.mean_columns)


def library_rotor_speeds(module, layout_name: str):
    """o (N, size) -> the rotor speeds (N, 4) of RLlib's own deterministic action: the env's
    clip to the Box, the module's inference distribution made deterministic, the env's action
    mapping."""
    low, high = observation_bounds(OBSERVATIONS[layout_name])

    def reference(o: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            out = module.forward_inference({"obs": torch.as_tensor(np.clip(o, low, high))})
            dist = module.get_inference_action_dist_cls().from_logits(out["action_dist_inputs"])
            action = dist.to_deterministic().sample().numpy()
        return rotor_speed_from_action(action)

    return reference


def export(config: RlConfig, algo, steps: int) -> Path:
    """DIR/policy.onnx of the algorithm's module (training/rl/export.py)."""
    module = algo.get_module()
    meta = {"task": config.world, "model_error": config.model_error, "variant": config.variant,
            "iterations": steps, "seed": config.seed, "commit": source_commit()}
    return export_actor(DeterministicMean(module), OBSERVATIONS[config.observation], None,
                        library_rotor_speeds(module, config.observation),
                        config.out / "policy.onnx", meta)


def save(config: RlConfig, algo, steps: int) -> None:
    """One checkpoint of the algorithm at steps."""
    folder = checkpoints.folder_of(config.out, steps)
    algo.save_to_path(str((folder / ALGORITHM).resolve()))
    checkpoints.commit(folder, steps)
    log.info("checkpoint at %d steps", steps)


def train(config: RlConfig) -> dict:
    """Train (or continue) the run to config.steps on Ray (config.address, or a local Ray),
    checkpoint it, export its policy; the summary sb3.train gives."""
    try:
        import ray
        from ray.rllib.utils.metrics import ENV_RUNNER_RESULTS, NUM_ENV_STEPS_SAMPLED
        from ray.tune.registry import register_env
    except ImportError:
        raise ConfigError("--backend rllib needs RLlib: pip install -e '.[rllib]'") from None
    torch.set_num_threads(1)
    config.check_folder()
    found = checkpoints.newest(config.out)
    steps = found[1] if found else 0
    ray.init(address=config.address, include_dashboard=False, log_to_driver=False,
             logging_level="ERROR")
    algo = None
    try:
        register_env(ENV_NAME, make_env)
        algo = algorithm_config(config, checkpoints.seed_at(config.seed, steps)).build_algo()
        if found is not None:
            algo.restore_from_path(str((found[0] / ALGORITHM).resolve()))
            log.info("resumed from %s at %d steps", found[0], steps)
        config.write_record()
        every = config.checkpoint_every
        following = (steps // every + 1) * every
        result: dict = {}
        while steps < config.steps:
            result = algo.train()[ENV_RUNNER_RESULTS]
            steps += int(result[NUM_ENV_STEPS_SAMPLED])
            if steps >= following and steps < config.steps:
                save(config, algo, steps)
                following = (steps // every + 1) * every
        if found is None or steps > found[1]:
            save(config, algo, steps)
        return {"steps": steps, "return_mean": result.get("episode_return_mean"),
                "length_mean": result.get("episode_len_mean"),
                "policy": str(export(config, algo, steps))}
    finally:
        if algo is not None:
            algo.stop()
        ray.shutdown()
