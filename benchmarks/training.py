"""The guided-policy-search run, timed by phase.

One complete ``mpcgps train`` run in a temporary run folder: the paper-size ``cylinder`` run
(configs/cylinder.toml: N = 18, M = 4, T = 150, K = 5) by default, ``configs/smoke.toml`` with
``--quick``. Rows: total wall time (target ≤ 15 min on 2 cores) and the sum over iterations of
each phase — offline iLQG, rollouts, SGD, fitting (π̂), duals, the in-process policy flights —
plus the training crashes. One run, so each row has one sample.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from benchmarks.stats import Row

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
SECTION = "guided policy search (mpcgps train)"
TARGET_S = 15 * 60.0
"""Issue C: the paper-size cylinder run in at most 15 minutes on 2 cores."""
PHASES = ("offline", "rollouts", "sgd", "fit", "duals", "evaluate")


@dataclass(frozen=True)
class TrainingBenchConfig:
    """Which config to run, with how many vehicle instances."""

    config: Path = CONFIGS / "cylinder.toml"
    """The training config (the paper's cylinder run)."""
    workers: int = 0
    """Vehicle instances; 0 = the core count."""


def run(config: TrainingBenchConfig) -> list[Row]:
    """Train once; rows of wall time per phase and in total, and the crash count."""
    from training.config import load_config  # here: the other parts run without torch
    from training.gps import Trainer
    from training.runfolder import RunFolder

    train_config = load_config(config.config)
    with tempfile.TemporaryDirectory(prefix="mpcgps-bench-train-") as tmp:
        run_folder = RunFolder.create(train_config, Path(tmp))
        trainer = Trainer(train_config, run_folder, config.workers or None)
        t0 = time.monotonic()
        state = trainer.train()
        total = time.monotonic() - t0
    metrics = state.metrics
    name = config.config.stem
    note = (f"{name}: N = {len(trainer.indices)}, M = {train_config.samples}, "
            f"T = {train_config.steps}, K = {train_config.iterations}, "
            f"W = {trainer.workers} vehicles; one run (the total includes starting them)")
    rows = [Row(f"{name} run, total wall time", "s", [total], TARGET_S, False, note, SECTION)]
    for phase in PHASES:
        rows.append(Row(f"  phase: {phase}", "s", [sum(m["wall_s"][phase] for m in metrics)],
                        note=note, section=SECTION))
    rows.append(Row("training crashes", "count", [float(sum(m["crashes"] for m in metrics))],
                    note=f"{sum(m['rollouts'] for m in metrics)} rollouts", section=SECTION))
    rows.append(Row("policy crashes in process, last iteration", "count",
                    [float(metrics[-1]["policy_crashes"])],
                    note=f"{metrics[-1]['policy_flights']} flights from the conditions",
                    section=SECTION))
    return rows
