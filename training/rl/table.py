"""The model-free cells of Table 1 (variant ``ppo``): Stable-Baselines3's PPO on the cell's
task environment, with the same sensor-only observation, model error, training seed and
episode length as the guided-policy-search cells, and the same test flights.

It is the comparison the paper argues but does not run: what a model-free learner needs
(environment steps, wall time) and what it costs in safety (its training crashes: episodes
that ended in a crash while learning, where guided policy search's MPC rollouts crash none).
The cell's training is ``mpcgps rl train`` at ``--rl-steps`` (``mpcgps table``), resumed from
its checkpoint when the cell is run again.
"""

from __future__ import annotations

import shlex
import time
from dataclasses import replace
from pathlib import Path

from flightstack.core.layout import CONTROL_PERIOD_S
from flightstack.core.scenario import resolve_scenario
from training.rl.config import RlConfig
from training.table.cell import TableSettings, Trained
from training.table.grid import Cell

ENVS = 64
"""Vehicles of the batched vector environment."""
PARAMS = {"n_steps": 256, "batch_size": 512}
"""PPO's keywords beyond Stable-Baselines3's defaults: rollouts of 64 x 256 steps (16,384, what
SB3's default 2048 steps of 8 vehicles make), in its default ten epochs of minibatches of 512
(32 per rollout)."""
SMOKE_STEPS = 1024
"""A smoke table's model-free training: one PPO update of 64 x 16 steps."""
SMOKE_PARAMS = {"n_steps": 16, "batch_size": 64}
"""A smoke table's PPO rollout and minibatch sizes."""


class PpoCell:
    """A ``ppo`` cell's training (training/table/cell.py's ``CellTraining``)."""

    def __init__(self, cell: Cell, settings: TableSettings):
        gps = settings.configs[cell.task]
        self.config = RlConfig(
            out=Path("run"), algo="ppo", world=cell.task, model_error=cell.model_error,
            observation=gps.observation, max_duration_s=gps.steps * CONTROL_PERIOD_S,
            steps=SMOKE_STEPS if settings.smoke else settings.rl_steps, seed=cell.seed,
            envs=ENVS, vec_env="batched", params=SMOKE_PARAMS if settings.smoke else PARAMS,
            threads=settings.workers)
        self.scenario = resolve_scenario(cell.task, cell.model_error, task=cell.task,
                                         variant=cell.variant, split="training")

    def record(self) -> str:
        return repr(sorted(self.config.record().items()))

    def command(self, folder: Path) -> str:
        c = self.config
        args = ["mpcgps", "rl", "train", "--algo", c.algo, "--world", c.world,
                "--model-error", c.model_error, "--observation", c.observation,
                "--max-duration", str(c.max_duration_s), "--steps", str(c.steps),
                "--seed", str(c.seed), "--envs", str(c.envs), "--vec-env", c.vec_env,
                "--out", str(folder / "run")]
        for name, value in c.params.items():
            args += ["--param", f"{name}={value}"]
        return shlex.join(args)

    def train(self, folder: Path) -> Trained:
        """PPO to config.steps in folder/run (resuming its checkpoint), policy exported."""
        from training.rl.sb3 import train  # torch, Stable-Baselines3: for the cell that trains

        t0 = time.monotonic()
        summary = train(replace(self.config, out=folder / "run"))
        return Trained(summary["crashes"], summary["episodes"], 1, summary["steps"],
                       {"learning": round(time.monotonic() - t0, 3)})
