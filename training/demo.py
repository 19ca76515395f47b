"""``mpcgps demo``: the whole pipeline at a reduced size on the embedded default world.

1. **Train** a small policy by MPC-guided policy search on ``cylinder`` with
   configs/cylinder-robust.toml's design, every value read from the file but the size
   (SIZE and SGD_BATCHES: fewer conditions, rollouts per condition, iterations and SGD
   batches), with SITL vehicles over MAVLink in lockstep;
2. **export** it to ``policy.onnx``;
3. **deploy** it onboard (``mpcgps deploy``, sensor messages only) in ``forest`` worlds it has
   never seen, the paper's test protocol (``mpcgps evaluate``) with short flights;
4. print the flight table and where the run folder, plots and tlogs are.

``--out DIR`` (default ``runs/demo``), ``--flights`` (3), ``--max-duration`` (30 s simulated),
``--workers``. Every vehicle binds ports the OS picks and reports them (flightstack/launch.py),
so the demo runs beside a PX4 SITL, a ``mavsdk_server``, QGroundControl or another demo
holding PX4's default ports.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from flightstack.core.errors import ConfigError
from flightstack.core.help import HelpFormatter, description
from training.table.cli import CONFIGS
from training.traincli import report

if TYPE_CHECKING:
    from training.config import TrainConfig

CONFIG = CONFIGS / "cylinder-robust.toml"
"""The design the demo trains with: the repository's file (docs/decisions.md §15–§21), the one
``mpcgps train`` and the table's cylinder cells read."""
SIZE = {"conditions": 6, "samples": 2, "iterations": 3}
"""N, M and K of the demo's training, in place of the file's (T is the file's)."""
SGD_BATCHES = 4000
"""Adam minibatches per iteration, in place of the file's [policy] batches."""


def demo_config() -> TrainConfig:
    """CONFIG at the demo's size (SIZE, SGD_BATCHES), every other value the file's: what the
    demo trains with. ConfigError naming the file if it is missing or bad."""
    from training.config import load_config  # numba: to train, not for --help

    config = load_config(CONFIG)
    return dataclasses.replace(config, **SIZE,
                               policy=dataclasses.replace(config.policy, batches=SGD_BATCHES))


def main(argv: list[str] | None = None) -> int:
    """Train, export, deploy in forest; print the tables; 0 when every stage ran."""
    p = argparse.ArgumentParser(prog="mpcgps demo", description=description(__doc__),
                                formatter_class=HelpFormatter)
    p.add_argument("--out", type=Path, default=Path("runs/demo"), help="where the run goes")
    p.add_argument("--flights", type=int, default=3, help="forest flights of the policy")
    p.add_argument("--max-duration", type=float, default=30.0, help="simulated s per flight")
    p.add_argument("--workers", type=int, default=None,
                   help="vehicles flying rollouts at once (default: one per core)")
    args = p.parse_args(argv)
    t0 = time.monotonic()
    workers = args.workers or os.cpu_count() or 1
    try:
        config = demo_config()
    except ConfigError as exc:
        print(f"mpcgps demo: {exc}", file=sys.stderr)
        return 2
    from groundstation.testflights import EvaluationConfig
    from groundstation.testflights import run as evaluate
    from training.gps import Trainer  # torch: imported to train, not for --help
    from training.runfolder import RunFolder

    run = RunFolder.create(config, args.out)
    trainer = Trainer(config, run, workers)
    print(f"[1/3] training on {config.task} with {CONFIG}'s design at N = "
          f"{len(trainer.indices)}, M = {config.samples}, T = {config.steps}, "
          f"K = {config.iterations}, {config.policy.batches} SGD batches", file=sys.stderr)
    state = trainer.train()
    report(trainer, state)  # the table, the plots and policy.onnx
    policy = run.path / "policy.onnx"
    print(f"[2/3] exported {policy}", file=sys.stderr)
    tested = trainer.scenario.tested(1.0, "test")  # the cylinder task's: the forest
    print(f"[3/3] deploying onboard in {args.flights} {tested.world.name} worlds",
          file=sys.stderr)
    evaluation = EvaluationConfig(policy, tested, args.flights, args.max_duration,
                                  out=run.path / tested.world.name)
    try:
        evaluate(evaluation)
    except ConfigError as exc:
        print(f"mpcgps demo: {exc}", file=sys.stderr)
        return 2
    from groundstation.report.page import report_line

    print(f"run folder: {run.path}: training plots progress.png, rollouts.png, "
          f"policy_flights.png; flights forest/*.png, forest/tlogs/; "
          f"{time.monotonic() - t0:.0f} s in all")
    print(report_line(run.path))  # again, now that it leads to the flights' page
    return 0


if __name__ == "__main__":
    sys.exit(main())
