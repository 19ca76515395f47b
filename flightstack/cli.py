"""The ``mpcgps`` command: one console script whose subcommands live in their packages.

Each subcommand's module is imported only when it is run, so ``mpcgps deploy`` never imports
torch or ``training``.
"""

from __future__ import annotations

import importlib
import sys

SUBCOMMANDS = {
    "sitl": ("flightstack.sitlcli", "run the SITL vehicle process"),
    "world": ("flightstack.worldcli", "write a built-in world to a JSON file"),
    "fly": ("groundstation.flycli", "one instrumented MPC flight over MAVLink"),
    "train": ("training.traincli", "guided policy search: train the policy (CONFIG.toml)"),
    "export": ("training.exportcli", "export a run's policy to ONNX"),
    "rl": ("training.rl.cli", "model-free RL (PPO, SAC; Stable-Baselines3 or RLlib): "
           "mpcgps rl train"),
    "deploy": ("deploy.cli", "fly an ONNX policy onboard from sensor messages only"),
    "evaluate": ("groundstation.evaluatecli", "the paper's test flights of a deployed policy"),
    "robustness": ("groundstation.robustnesscli", "a deployed policy's takeovers from a grid of "
                   "start states"),
    "table": ("training.table.cli", "the paper's Table 1: every cell trained and flown, "
              "resumable (local or Ray)"),
    "report": ("groundstation.report.cli", "one HTML page of an evaluation, a training run or "
               "the table: flights in 3-D, figures, intervals"),
    "results": ("training.results", "docs/results.md rendered from docs/results/*.json"),
    "demo": ("training.demo", "the whole pipeline in a few minutes: train, export, deploy"),
    "bench": ("benchmarks.cli", "benchmarks: mpcgps bench [deploy|mpc|...] [--quick]"),
    "px4-suite": ("flightstack.px4suite", "PX4's own MAVSDK integration tests against a fresh "
                  "vehicle per case"),
}
"""Subcommand -> (module with main(argv) -> int, one-line help)."""


def version() -> str:
    """The installed package's version ('unknown' when run from a tree not installed)."""
    from importlib import metadata  # 0.1 s: only for --version

    try:
        return metadata.version("mpcgps")
    except metadata.PackageNotFoundError:
        return "unknown"


def usage() -> str:
    """The help text listing the subcommands."""
    lines = ["usage: mpcgps [--version] COMMAND [ARGS...]", "", "commands:"]
    lines += [f"  {name:<11} {help_text}" for name, (_, help_text) in SUBCOMMANDS.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Dispatch ``mpcgps COMMAND ...`` to the command's module."""
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help"):
        print(usage())
        return 0 if argv else 2
    if argv[0] == "--version":
        print(f"mpcgps {version()}")
        return 0
    name, rest = argv[0], argv[1:]
    if name not in SUBCOMMANDS:
        print(f"mpcgps: unknown command '{name}'\n\n{usage()}", file=sys.stderr)
        return 2
    module = importlib.import_module(SUBCOMMANDS[name][0])
    return module.main(rest)


if __name__ == "__main__":
    sys.exit(main())
