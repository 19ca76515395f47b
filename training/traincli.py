"""``mpcgps train CONFIG.toml`` (also ``python -m training``): one guided-policy-search run.

``mpcgps train CONFIG.toml [--runs DIR] [--workers W]`` starts a run folder
``DIR/<task>__<model-error>__<variant>__<seed>__<utc>/``; ``mpcgps train --resume RUN``
continues RUN from its last complete iteration. At the end it prints the per-iteration table,
writes the plots (``progress.png``, ``rollouts.png``, ``policy_flights.png``) and exports
``policy.onnx``. Exit status 0 when the run completed, 2 for a bad config or run folder.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from flightstack.core.errors import ConfigError
from flightstack.core.help import HelpFormatter, description

if TYPE_CHECKING:
    from training.gps import Trainer, TrainState

log = logging.getLogger(__name__)

COLUMNS = (("iteration", "k", "{}"), ("crashes", "crashes", "{}"),
           ("task_cost_mean", "cost/step", "{:.1f}"), ("kl_mean", "KL(p||pi)", "{:.3g}"),
           ("kl_linearized_mean", "KL(p||pi_hat)", "{:.3g}"),
           ("nu_mean", "nu mean", "{:.3g}"), ("policy_crashes", "policy crashes", "{}"),
           ("policy_loss", "loss", "{:.3g}"))
"""Summary table: metric key, header, format."""


def summary_table(metrics: list[dict]) -> str:
    """The per-iteration table printed at the end of a run."""
    lines = ["  ".join(f"{header:>14}" for _, header, _ in COLUMNS) + f"{'wall s':>10}"]
    for m in metrics:
        cells = []
        for key, _, fmt in COLUMNS:
            value = m.get(key)
            cells.append(f"{'-' if value is None else fmt.format(value):>14}")
        lines.append("  ".join(cells) + f"{m['wall_s']['total']:>10.1f}")
    return "\n".join(lines)


def report(trainer: Trainer, state: TrainState) -> None:
    """Table, plots and the policy file of a finished run."""
    from flightstack.plots import plot_progress, plot_top_down
    from groundstation.rollout import Rollout
    from training.exportcli import export_run

    run = trainer.run
    print(summary_table(state.metrics))
    last = state.metrics[-1]
    print(f"training crashes: {sum(m['crashes'] for m in state.metrics)} in "
          f"{sum(m['rollouts'] for m in state.metrics)} rollouts; policy in process: "
          f"{last['policy_crashes']} crashes in {last['policy_flights']} flights")
    phases = {}
    for m in state.metrics:
        for phase, seconds in m["wall_s"].items():
            phases[phase] = phases.get(phase, 0.0) + seconds
    print("wall time by phase (s): " + ", ".join(f"{p} {s:.1f}" for p, s in phases.items()))
    plot_progress(state.metrics, run.path / "progress.png")
    k = state.iteration
    rollouts = sorted(run.iteration_dir(k).glob("rollouts/*.npz"))
    paths, crashed = [], []
    for path in rollouts:
        r = Rollout.load(path)
        paths.append(r.x[:, :3])
        crashed.append(r.crashed)
    plot_top_down(trainer.world, paths, run.path / "rollouts.png",
                  f"iteration {k}: {len(paths)} rollouts", crashed, "training rollout")
    flights = trainer.evaluate_policy(state.network)
    plot_top_down(trainer.world, [f.positions for f in flights], run.path / "policy_flights.png",
                  f"policy after iteration {k}, onboard observations only",
                  [f.crashed for f in flights], "policy flight")
    onnx = export_run(run.path)
    (run.path / "summary.json").write_text(json.dumps({"metrics": state.metrics,
                                                       "phases_s": phases}, indent=2))
    from groundstation.report.page import report_line

    print(f"run folder: {run.path}\npolicy: {onnx}\nplots: progress.png, rollouts.png, "
          f"policy_flights.png\n{report_line(run.path)}")


def main(argv: list[str] | None = None) -> int:
    """Parse the arguments, train, report."""
    p = argparse.ArgumentParser(prog="mpcgps train", description=description(__doc__),
                                formatter_class=HelpFormatter)
    p.add_argument("config", nargs="?", type=Path, help="training config (TOML), e.g. "
                   "configs/cylinder-robust.toml")
    p.add_argument("--resume", type=Path, metavar="RUN", help="continue this run folder from "
                   "its last complete iteration")
    p.add_argument("--runs", type=Path, default=Path("runs"), help="where run folders go")
    p.add_argument("--workers", type=int, default=None, help="vehicle instances flying "
                   "rollouts in parallel (default: the config's workers, 0 = one per core)")
    p.add_argument("--signing-key", type=Path, metavar="FILE", help="MAVLink 2 signing key of "
                   "the rollout vehicles (every vehicle and link signs with it)")
    p.add_argument("-v", "--verbose", action="store_true", help="log every phase's progress")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s: %(message)s")
    if (args.config is None) == (args.resume is None):
        p.error("give a CONFIG.toml or --resume RUN")
    # torch and the trainer load only now, so that --help and argument errors answer at once
    from training.config import load_config
    from training.gps import Trainer
    from training.runfolder import RunFolder
    from training.workers import RolloutsFailed

    try:
        if args.resume is not None:
            run = RunFolder.open(args.resume)
            trainer = Trainer(run.config, run, args.workers, args.signing_key)
            done = run.last_complete_iteration()
            state = trainer.load(done) if done else None
            print(f"resuming {run.path} after iteration {done}", file=sys.stderr)
        else:
            run = RunFolder.create(load_config(args.config), args.runs)
            trainer = Trainer(run.config, run, args.workers, args.signing_key)
            state = None
            print(f"run folder {run.path}", file=sys.stderr)
        state = trainer.train(state)
    except ConfigError as exc:
        print(f"mpcgps train: {exc}", file=sys.stderr)
        return 2
    except RolloutsFailed as exc:
        print(f"mpcgps train: {exc} (run folder kept: mpcgps train --resume {run.path})",
              file=sys.stderr)
        return 1
    report(trainer, state)
    return 0


if __name__ == "__main__":
    sys.exit(main())
