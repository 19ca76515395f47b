"""``mpcgps evaluate``: the paper's test protocol (§V-D) for a deployed policy, over MAVLink.

The command line of groundstation/testflights.py, and the options every command that flies
test flights shares (evaluate, robustness). The flights' modules load when a command runs, so
``--help`` answers at once.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from flightstack.core.errors import ConfigError
from flightstack.core.help import HelpFormatter, description
from flightstack.core.registry import MODEL_ERRORS, WORLDS, task_names, tasks
from flightstack.core.splits import FLIGHT_SPLITS

if TYPE_CHECKING:
    from flightstack.core.scenario import Scenario


def add_flight_options(p: argparse.ArgumentParser, out: Path, written: str) -> None:
    """The options of every command that flies test flights (evaluate, robustness): each
    flight's length and noise, the worlds' seed, where the vehicles run and the output."""
    p.add_argument("--max-duration", type=float, default=120.0, help="simulated seconds")
    p.add_argument("--sensor-noise", type=float, default=1.0,
                   help="the vehicle's SIM_NOISE_SCALE (0: exact sensors)")
    p.add_argument("--split", choices=tuple(FLIGHT_SPLITS), default="test",
                   help="the worlds' seed range (flightstack/core/splits.py): test for "
                        "reported figures, validation for a design's screening")
    p.add_argument("--seed", type=int, default=None,
                   help="world seed of flight 0 (flight i: +i) instead of the split's first")
    p.add_argument("--instance", type=int, default=0,
                   help="instance of the vehicle: system id 1+I (ports: free ones)")
    p.add_argument("--out", type=Path, default=out, help=f"where {written} go")
    p.add_argument("--jobs", type=int, default=1, help="flights at once (instances I..I+J-1)")
    p.add_argument("--resume", action="store_true",
                   help="keep the flights already recorded in --out for the same settings")
    p.add_argument("--signing-key", type=Path, metavar="FILE",
                   help="MAVLink 2 signing key for the vehicles and deploy (signed links)")


def add_world_option(p: argparse.ArgumentParser) -> None:
    """--world: where the test flights fly, by default the policy's task's test world (the
    registered tasks' test worlds are named first, then every other world)."""
    tested = dict.fromkeys(t.test_world for t in tasks())
    others = [w.name for w in WORLDS if w.name not in tested]
    p.add_argument("--world", default=None,
                   help=f"{' | '.join([*tested, *others])} | FILE.json "
                        "(default: where the policy's training task is tested: "
                        + ", ".join(f"{t.name} -> {t.test_world}" for t in tasks()) + ")")


def flight_scenario(args: argparse.Namespace) -> Scenario:
    """The test flights' scenario from the parsed options, resolved once: --world (else the
    policy's task's test world), the vehicle's --model-error and --sensor-noise, --split and
    --starts; ConfigError for an unknown name or a policy without a test world."""
    from flightstack.core.scenario import resolve_scenario  # numpy: to fly, not for --help
    from groundstation.testflights import policy_test_world  # pymavlink

    return resolve_scenario(world=args.world or policy_test_world(args.policy),
                    model_error=getattr(args, "model_error", "none"),
                    task=getattr(args, "starts", "") or None, sensor_noise=args.sensor_noise,
                    split=args.split)


def main(argv: list[str] | None = None) -> int:
    """Parse into an EvaluationConfig and run; 2 for a bad policy or world."""
    p = argparse.ArgumentParser(prog="mpcgps evaluate", description=description(__doc__),
                                formatter_class=HelpFormatter)
    p.add_argument("--policy", type=Path, required=True, help="the policy.onnx to deploy")
    add_world_option(p)
    p.add_argument("--flights", type=int, default=20, help="test flights, each in a new world")
    p.add_argument("--model-error", choices=MODEL_ERRORS.names(), default="none",
                   help="what the vehicle's true parameters get wrong")
    p.add_argument("--starts", choices=task_names(), default="",
                   help="fly from this training task's conditions (flight i: condition i)")
    add_flight_options(p, Path("runs/evaluation"), "the table, JSON, plots and tlogs")
    p.add_argument("-v", "--verbose", action="store_true", help="log each flight")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s: %(message)s")
    if args.flights < 1 or not args.max_duration > 0:
        p.error("--flights must be >= 1 and --max-duration > 0")
    from groundstation.conditions import conditions  # numba: to fly, not for --help
    from groundstation.testflights import EvaluationConfig, run

    try:
        scenario = flight_scenario(args)
    except ConfigError as exc:
        print(f"mpcgps evaluate: {exc}", file=sys.stderr)
        return 2
    if scenario.task is not None and args.flights > len(conditions(scenario.task)):
        p.error(f"--starts {args.starts} has {len(conditions(scenario.task))} conditions")
    config = EvaluationConfig(args.policy, scenario, args.flights, args.max_duration, args.seed,
                              args.out, args.instance, args.jobs, args.resume, args.signing_key)
    try:
        run(config)
    except ConfigError as exc:
        print(f"mpcgps evaluate: {exc}", file=sys.stderr)
        return 2
    except (RuntimeError, OSError) as exc:  # a vehicle or deploy that could not fly
        print(f"mpcgps evaluate: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
