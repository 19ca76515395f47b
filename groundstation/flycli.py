"""``mpcgps fly`` (also ``python -m groundstation``): one instrumented MPC flight over MAVLink.

The command line of groundstation/flight.py, which loads when the flight starts, so ``--help``
answers at once.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from flightstack.core.choices import DEFAULT_HORIZON, DEFAULT_ITERATIONS
from flightstack.core.errors import ConfigError
from flightstack.core.help import HelpFormatter, description
from flightstack.core.registry import MODEL_ERRORS, WORLDS, task_names


def parser() -> argparse.ArgumentParser:
    """Command-line options (docs/design.md §6)."""
    p = argparse.ArgumentParser(prog="mpcgps fly", description=description(__doc__),
                                formatter_class=HelpFormatter)
    p.add_argument("--world", default="cylinder",
                   help=f"world of the flight: {' | '.join(WORLDS.names())} | FILE.json (a seeded "
                   "world with seed 0; without --spawn the vehicle must fly the same)")
    p.add_argument("--condition", type=int, default=0,
                   help=f"start state: condition index in {' or '.join(task_names())} "
                   "(other worlds start at their own start)")
    p.add_argument("--cost", choices=("task", "tracking"), default="tracking",
                   help="what the MPC minimizes: the task cost or tracking the offline plan")
    p.add_argument("--model-error", choices=MODEL_ERRORS.names(), default="none",
                   help="what the controller's model gets wrong")
    p.add_argument("--steps", type=int, default=150, help="control steps T (0.05 s each)")
    p.add_argument("--horizon", type=int, default=DEFAULT_HORIZON, help="MPC horizon, steps")
    p.add_argument("--iterations", type=int, default=DEFAULT_ITERATIONS,
                   help="DDP iterations per MPC step")
    p.add_argument("--noise-scale", type=float, default=1.0,
                   help="scale of the sampled action noise (0: the mean action)")
    p.add_argument("--seed", type=int, default=0, help="seeds the action noise")
    p.add_argument("--instance", type=int, default=0,
                   help="PX4 instance of the vehicle (API port 14540+I)")
    p.add_argument("--api-port", type=int, help="port to bind (default 14540 + instance)")
    p.add_argument("--spawn", action="store_true", help="start a vehicle process of our own")
    p.add_argument("--realtime", action="store_true",
                   help="with --spawn: the vehicle runs against the wall clock, not lockstep")
    p.add_argument("--out", type=Path, default=Path("runs/fly"),
                   help="where the rollout and its tlog go")
    p.add_argument("--signing-key", type=Path, metavar="FILE",
                   help="MAVLink 2 signing key of the vehicle (sign every frame sent)")
    p.add_argument("-v", "--verbose", action="store_true", help="log the flight's progress")
    return p


def main(argv: list[str] | None = None) -> int:
    """Parse, fly, report."""
    args = parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(asctime)s %(name)s %(levelname)s: %(message)s")
    from flightstack.core.endpoint import PortTaken  # pymavlink, numba: to fly, not for --help
    from flightstack.core.scenario import resolve_scenario, resolve_world
    from groundstation.client import VehicleError
    from groundstation.flight import FlyConfig, run

    try:
        world = resolve_world(args.world)
        cfg = FlyConfig(resolve_scenario(world=world, model_error=args.model_error,
                                 task=world if world.is_task else None),
                        condition=args.condition, cost=args.cost, steps=args.steps,
                        horizon=args.horizon, iterations=args.iterations,
                        noise_scale=args.noise_scale, seed=args.seed, instance=args.instance,
                        api_port=args.api_port, spawn=args.spawn, realtime=args.realtime,
                        out=args.out, signing_key=args.signing_key)
        return run(cfg)
    except (ConfigError, ValueError) as exc:
        print(f"mpcgps fly: {exc}", file=sys.stderr)
        return 2
    except PortTaken as exc:
        print(f"mpcgps fly: {exc}; --api-port P or --instance I binds another", file=sys.stderr)
        return 1
    except VehicleError as exc:
        print(f"mpcgps fly: {exc}", file=sys.stderr)
        return 1
