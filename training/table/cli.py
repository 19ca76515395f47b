"""``mpcgps table``: run the paper's Table 1 and write it beside the paper's figures.

``mpcgps table [--out runs/table] [--tasks T,..] [--model-errors E,..] [--variants V,..]
[--seeds N] [--flights 20] [--max-duration 120] [--smoke] [--rl-steps N]
[--backend local|ray] [--address ADDR] [--cpus-per-cell C] [--jobs J] [--cylinder-config F]
[--hallway-config F]``

Runs every selected cell (training/table/grid.py) that ``OUT`` does not already hold,
resuming any the last run left half done (training/table/cell.py), then writes
``OUT/table.md``, ``table.csv``, ``table.json`` and ``table.png`` and prints the Markdown.
Rerun the same command after a kill, or with more seeds, and only the missing work is done.
``--smoke`` trains every cell at a few seconds' size and flies 2 flights of 4 s: the whole grid
in minutes, for tests and a first look. The variants are the paper's three by default;
``--variants ppo`` adds the model-free row (training/rl/table.py: PPO for ``--rl-steps``
environment steps). Exit status 0 when every cell finished, 1 when some
failed (the table marks them), 2 for bad arguments or configs.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from flightstack.core.choices import BACKENDS
from flightstack.core.errors import ConfigError
from flightstack.core.help import HelpFormatter, description
from flightstack.core.registry import (
    MODEL_ERRORS,
    VARIANTS,
    WORLDS,
    default_variant_names,
    task_names,
)
from flightstack.core.splits import FLIGHT_SPLITS, REPORTED_TRAINING_SEED, TRAINING
from training.table.grid import cells

if TYPE_CHECKING:
    from training.table.cell import TableSettings

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
"""The repository's configs, where a task's registered training config is (the paper's tasks':
<task>-robust.toml)."""
SMOKE_FLIGHTS = 2
SMOKE_MAX_DURATION_S = 4.0


def _choices(allowed: tuple[str, ...]):
    def parse(text: str) -> tuple[str, ...]:
        chosen = tuple(v.strip() for v in text.split(",") if v.strip())
        bad = [v for v in chosen if v not in allowed]
        if bad or not chosen:
            raise argparse.ArgumentTypeError(f"choose from {', '.join(allowed)}, got {text!r}")
        return chosen
    return parse


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mpcgps table", description=description(__doc__),
                                formatter_class=HelpFormatter)
    p.add_argument("--out", type=Path, default=None,
                   help="the table's folder (default runs/table, runs/table-smoke)")
    tasks, errors, variants = task_names(), MODEL_ERRORS.names(), VARIANTS.names()
    defaults = default_variant_names()
    p.add_argument("--tasks", type=_choices(tasks), default=tasks,
                   help=f"comma-separated subset of {','.join(tasks)}")
    p.add_argument("--model-errors", type=_choices(errors), default=errors,
                   help=f"comma-separated subset of {','.join(errors)}")
    p.add_argument("--variants", type=_choices(variants), default=defaults,
                   help=f"comma-separated subset of {','.join(variants)} (default "
                   f"{','.join(defaults)})")
    p.add_argument("--seeds", type=int, default=1,
                   help="training seeds per cell: S .. S+N-1, S = --first-seed")
    p.add_argument("--first-seed", type=int, default=0,
                   help=f"first training seed (the reported runs: {REPORTED_TRAINING_SEED})")
    p.add_argument("--flights", type=int, default=None, help="test flights per cell (20)")
    p.add_argument("--max-duration", type=float, default=None,
                   help="simulated seconds per test flight (120)")
    p.add_argument("--split", choices=tuple(FLIGHT_SPLITS), default="test",
                   help="the test worlds' seed range: validation for a design's screening")
    p.add_argument("--smoke", action="store_true", help="the whole grid in minutes")
    p.add_argument("--rl-steps", type=int, default=1_000_000,
                   help="environment steps of a model-free (ppo) cell's training")
    p.add_argument("--backend", choices=BACKENDS, default="local",
                   help="where cells run: this machine, or a Ray cluster (the cluster extra)")
    p.add_argument("--address", default=None, help="Ray cluster (default: start a local one)")
    p.add_argument("--cpus-per-cell", type=int, default=None,
                   help="vehicle workers of a cell's training (default: this machine's cores)")
    p.add_argument("--jobs", type=int, default=None,
                   help="test flights at once (default: --cpus-per-cell)")
    for task in tasks:
        config = WORLDS[task].config
        p.add_argument(f"--{task}-config", type=Path, default=CONFIGS / config if config else None,
                       help=f"training config of the {task} cells" + (
                           "" if config else " (default: the config defaults)"))
    return p


def settings_from(args: argparse.Namespace, cpus: int) -> TableSettings:
    """TableSettings of the arguments; ConfigError for a missing or bad config."""
    from flightstack.core.provenance import commit
    from training.config import TrainConfig, load_config  # numba: to run, not for --help
    from training.table.cell import TableSettings

    configs = {}
    for task in args.tasks:
        path = getattr(args, f"{task.replace('-', '_')}_config")
        if path is None:
            configs[task] = TrainConfig(task=task)
            continue
        if not path.is_file():
            raise ConfigError(f"{path}: no such config (give --{task}-config)")
        configs[task] = load_config(path)
    flights = args.flights or (SMOKE_FLIGHTS if args.smoke else 20)
    duration = args.max_duration or (SMOKE_MAX_DURATION_S if args.smoke else 120.0)
    return TableSettings(configs, args.smoke, flights, duration, 1.0, args.split,
                         workers=cpus, jobs=args.jobs or cpus, rl_steps=args.rl_steps,
                         commit=commit())


def main(argv: list[str] | None = None) -> int:
    """Parse, run the cells, write and print the table."""
    p = parser()
    args = p.parse_args(argv)
    if args.seeds < 1 or (args.flights is not None and args.flights < 1) \
            or (args.max_duration is not None and not args.max_duration > 0) \
            or (args.cpus_per_cell is not None and args.cpus_per_cell < 1) \
            or (args.jobs is not None and args.jobs < 1) or args.rl_steps < 1:
        p.error("--seeds, --flights, --cpus-per-cell, --jobs, --rl-steps must be >= 1, "
                "--max-duration > 0")
    last = args.first_seed + args.seeds - 1
    if args.first_seed not in TRAINING or last not in TRAINING:
        p.error(f"training seeds {args.first_seed}..{last} must lie in the training range "
                f"{TRAINING.first}..{TRAINING.stop - 1}")
    cpus = args.cpus_per_cell or os.cpu_count() or 1
    out = args.out or Path("runs/table-smoke" if args.smoke else "runs/table")
    t0 = time.monotonic()
    try:
        settings = settings_from(args, cpus)
        chosen = cells(args.tasks, args.model_errors, args.variants, args.seeds,
                       args.first_seed)
        print(f"mpcgps table: {len(chosen)} cells in {out} ({args.backend} backend, "
              f"{cpus} CPUs per cell)", file=sys.stderr)
        from training.table.backends import run_cells

        results = run_cells(args.backend, chosen, settings, out, cpus, args.address)
    except ConfigError as exc:
        print(f"mpcgps table: {exc}", file=sys.stderr)
        return 2
    header = (f"`{shlex.join(['mpcgps', 'table', *(argv if argv is not None else sys.argv[1:])])}`"
              f" — {len(chosen)} cells, {settings.flights} test flights of at most "
              f"{settings.max_duration_s:g} s each, commit {settings.commit[:12]}.")
    from flightstack.core.provenance import provenance

    args_given = list(argv if argv is not None else sys.argv[1:])
    meta = {"format": "mpcgps-table/2", **provenance(["mpcgps", "table", *args_given]),
            "argv": args_given,
            "backend": args.backend, "cpus_per_cell": cpus, "seeds": args.seeds,
            "flights": settings.flights, "max_duration_s": settings.max_duration_s,
            "training_seeds": [args.first_seed, last],
            "test_worlds": FLIGHT_SPLITS[settings.split].describe(settings.flights),
            "smoke": args.smoke, "commit": settings.commit,
            "wall_s_this_run": round(time.monotonic() - t0, 1)}
    from groundstation.report.page import report_line  # plotly: not for --help
    from training.table import report  # matplotlib: for the table's files, not for --help

    paths = report.write(results, out, header, meta)
    print(paths["md"].read_text())
    print("files: " + ", ".join(str(p) for p in paths.values()), file=sys.stderr)
    print(report_line(out))
    return 1 if any("error" in r for r in results.values()) else 0


if __name__ == "__main__":
    sys.exit(main())
