"""The options of ``python -m benchmarks`` and ``mpcgps bench``, and the parts they name.

Apart from the runner (benchmarks/runner.py), which imports every part, so that ``--help``
answers at once.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from flightstack.core.help import HelpFormatter

PARTS = ("inprocess", "envs", "closed-loop", "mpc", "deploy", "training", "rl", "coldstart",
         "firsthour", "report")
DEFAULT_PARTS = ("inprocess", "envs", "closed-loop", "mpc", "deploy")
"""What runs without --only: the paper-size training run (minutes, needs the train extra),
PPO for 10 million steps (half an hour, needs the rl extra),
the first-run compile (minutes), the README's commands in a fresh clone (a quarter of an
hour or more, needs the package registries) and the report page of a 20-flight evaluation
(minutes of flying first, needs a Chromium) run on request."""


def parser(prog: str = "python -m benchmarks") -> argparse.ArgumentParser:
    """Command-line options, under the name of the command they are given to."""
    p = argparse.ArgumentParser(prog=prog, formatter_class=HelpFormatter,
                                description="every speed target of the project in one table")
    p.add_argument("--quick", action="store_true",
                   help="short measurements: a smoke test of every part")
    p.add_argument("--json", type=Path, help="write the result here (default "
                   "benchmarks/results/<name>.json)")
    p.add_argument("--name", help="run name (default bench[-quick]__<utc>)")
    p.add_argument("--only", choices=PARTS, action="append",
                   help=f"run only this part (repeatable; without it: {' '.join(DEFAULT_PARTS)})")
    p.add_argument("--world", default="cylinder", help="the closed loop's vehicle world")
    p.add_argument("--phases", help="closed-loop phases STATE:PARSE[:WAIT],... (default "
                   "disarmed:lazy,armed:lazy,armed:full; e.g. add armed:lazy:spin)")
    p.add_argument("--vehicle-arg", action="append", default=[], metavar="ARG",
                   help="extra vehicle argument, repeatable (e.g. --vehicle-arg=--spin-us=0)")
    p.add_argument("--profile-vehicle", type=Path, metavar="FILE",
                   help="run the closed loop's vehicle under cProfile (slower; diagnosis)")
    p.add_argument("-v", "--verbose", action="store_true", help="log each part's progress")
    return p
