"""Model-free training, timed: one Stable-Baselines3 PPO run on the batched vector environment.

One ``mpcgps rl train`` run (training/rl/sb3.py) in a temporary folder: PPO on Forest-v0, 10
million environment steps of 64 vehicles stepped together on every CPU (``--quick``: 100,000),
rollouts of 64 x 256 steps in minibatches of 4,096, otherwise Stable-Baselines3's defaults
(ten epochs per update). Rows: the run's wall time (issue L's target: 10 million steps in at
most 30 minutes on this machine), its steps per second, and the episodes it flew and crashed.
Forest-v0 is the slowest task to learn on: its seeds' trees are generated as vehicles first
meet them, within the timed run. One run, so each row has one sample.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from benchmarks.stats import Row

SECTION = "model-free training (mpcgps rl train)"
TARGET_S = 30 * 60.0
"""Issue L: PPO for 10 million environment steps in at most 30 minutes."""
FULL_STEPS = 10_000_000


@dataclass(frozen=True)
class RlBenchConfig:
    """The PPO run's size."""

    steps: int = FULL_STEPS
    """Environment steps, over all vehicles."""
    envs: int = 64
    """Vehicles of the batched vector environment."""
    world: str = "forest"
    """The registered world trained on."""


def run(config: RlBenchConfig) -> list[Row]:
    """Train once; rows of wall time, steps per second and training crashes."""
    from training.rl.config import RlConfig  # here: the other parts run without torch
    from training.rl.sb3 import train

    with tempfile.TemporaryDirectory(prefix="mpcgps-bench-rl-") as tmp:
        rl = RlConfig(out=Path(tmp) / "run", world=config.world, steps=config.steps,
                      envs=config.envs, vec_env="batched", checkpoint_every=config.steps,
                      params={"n_steps": 256, "batch_size": 4096})
        t0 = time.monotonic()
        summary = train(rl)
        total = time.monotonic() - t0
    note = (f"PPO on {config.world}, {config.envs} batched vehicles on {rl.kernel_threads} "
            f"threads, n_steps 256, batch_size 4096; one run (startup and export included)")
    target = TARGET_S * config.steps / FULL_STEPS
    return [Row(f"PPO {config.steps:,} steps, total wall time", "s", [total], target, False,
                note, SECTION),
            Row("  steps per second", "steps/s", [summary["steps"] / total], note=note,
                section=SECTION),
            Row("training crashes", "count", [float(summary["crashes"])],
                note=f"of {summary['episodes']} episodes while learning", section=SECTION)]
