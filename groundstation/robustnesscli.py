"""``mpcgps robustness``: a deployed policy's takeovers from a grid of start states, over MAVLink.

The command line of groundstation/robustness.py; the flights' modules load when it runs, so
``--help`` answers at once.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from flightstack.core.errors import ConfigError
from flightstack.core.help import HelpFormatter, description
from groundstation.evaluatecli import add_flight_options, add_world_option, flight_scenario


def _numbers(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected numbers separated by commas, got {text!r}") from None
    if not values or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected finite numbers, got {text!r}")
    return values


def main(argv: list[str] | None = None) -> int:
    """Parse, fly the grid; 2 for a bad policy, world or start."""
    p = argparse.ArgumentParser(prog="mpcgps robustness", description=description(__doc__),
                                formatter_class=HelpFormatter)
    p.add_argument("--policy", type=Path, required=True, help="the policy.onnx to deploy")
    add_world_option(p)
    p.add_argument("--speeds", type=_numbers, default=[0.0, 1.0, 1.5, 2.0, 2.5], help="m/s")
    p.add_argument("--altitudes", type=_numbers, default=[1.0, 1.5, 2.0], help="m")
    p.add_argument("--headings", type=_numbers, default=[-20.0, 0.0, 20.0],
                   help="degrees from the task direction, clockwise")
    p.add_argument("--vertical-speeds", type=_numbers, default=[0.0],
                   help="m/s, down positive")
    add_flight_options(p, Path("runs/robustness"), "robustness.json and the flights' records")
    args = p.parse_args(argv)
    if not args.max_duration > 0 or any(a <= 0 for a in args.altitudes) \
            or any(s < 0 for s in args.speeds):
        p.error("--max-duration and --altitudes must be > 0, --speeds >= 0")
    from groundstation.robustness import grid, run  # numba: to fly, not for --help
    from groundstation.testflights import EvaluationConfig

    starts = grid(args.speeds, args.altitudes, args.headings, args.vertical_speeds)
    try:
        config = EvaluationConfig(args.policy, flight_scenario(args), len(starts),
                                  args.max_duration, seed=args.seed, out=args.out,
                                  instance=args.instance, jobs=args.jobs, resume=args.resume,
                                  signing_key=args.signing_key)
        run(config, starts)
    except ConfigError as exc:
        print(f"mpcgps robustness: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
