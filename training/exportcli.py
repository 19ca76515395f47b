"""``mpcgps export RUN``: the run's newest policy as ``RUN/policy.onnx`` (docs/design.md §5).

The network of the last complete iteration's checkpoint, normalization and clamping inside
the graph, metadata filled (task, model error, variant, iterations, seed, commit).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from flightstack.core.errors import ConfigError
from flightstack.core.help import HelpFormatter, description
from flightstack.core.provenance import commit


def export_run(run_path: Path, out: Path | None = None) -> Path:
    """Export the newest checkpoint's policy; ConfigError if the run has none."""
    from training.export import export_policy  # torch and onnx: not for --help
    from training.gps import Trainer
    from training.runfolder import RunFolder

    run = RunFolder.open(run_path)
    k = run.last_complete_iteration()
    if k == 0:
        raise ConfigError(f"{run_path}: no complete iteration to export")
    trainer = Trainer(run.config, run, workers=1)
    state = trainer.load(k)
    c = run.config
    meta = {"task": c.task, "model_error": c.model_error, "variant": c.variant,
            "iterations": k, "seed": c.seed, "commit": commit()}
    return export_policy(state.network, out or run.path / "policy.onnx", meta)


def main(argv: list[str] | None = None) -> int:
    """Parse, export, print the file's path; 2 for a bad run folder."""
    p = argparse.ArgumentParser(prog="mpcgps export", description=description(__doc__),
                                formatter_class=HelpFormatter)
    p.add_argument("run", type=Path, help="run folder (runs/<task>__...__<utc>)")
    p.add_argument("--out", type=Path, default=None, help="the ONNX file to write "
                   "(default: RUN/policy.onnx)")
    args = p.parse_args(argv)
    try:
        path = export_run(args.run, args.out)
    except ConfigError as exc:
        print(f"mpcgps export: {exc}", file=sys.stderr)
        return 2
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
