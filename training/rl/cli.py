"""``mpcgps rl train``: PPO or SAC (Stable-Baselines3) or PPO (RLlib on Ray) on an
environment, resumable, its actor exported as DIR/policy.onnx.

``mpcgps rl train --algo ppo --world cylinder --steps N --seed S --out DIR`` trains N
environment steps in DIR, checkpointing every ``--checkpoint-every`` steps; the same command
after a kill (even SIGKILL) continues from the newest checkpoint, and with a larger
``--steps`` continues a finished run. ``DIR/policy.onnx`` flies with ``mpcgps deploy`` and
``mpcgps evaluate`` as a GPS policy does. Exit status 0 when the run completed, 2 for bad
options or a folder holding another run.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from flightstack.core.errors import ConfigError
from flightstack.core.help import HelpFormatter, description
from flightstack.core.layout import OBSERVATIONS
from flightstack.core.registry import MODEL_ERRORS, WORLDS
from training.rl.config import ALGORITHMS, VEC_ENVS, RlConfig, parse_params


def parser() -> argparse.ArgumentParser:
    """``mpcgps rl`` and its one command, ``train``."""
    p = argparse.ArgumentParser(prog="mpcgps rl", description=description(__doc__),
                                formatter_class=HelpFormatter)
    commands = p.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                help="train: train a policy in a run folder")
    t = commands.add_parser("train", help="train a policy in a run folder",
                            description=description(__doc__), formatter_class=HelpFormatter)
    defaults = RlConfig(out=Path("."))
    algorithms = sorted({a for names in ALGORITHMS.values() for a in names})
    t.add_argument("--algo", choices=algorithms, default=defaults.algo,
                   help="the algorithm (rllib: ppo only)")
    t.add_argument("--backend", choices=tuple(ALGORITHMS), default=defaults.backend,
                   help="sb3: Stable-Baselines3 in this process; rllib: RLlib on Ray")
    t.add_argument("--world", choices=WORLDS.names(), default=defaults.world,
                   help="the registered world the environment flies (mpcgps/<World>-v0)")
    t.add_argument("--model-error", choices=MODEL_ERRORS.names(), default=defaults.model_error,
                   help="the vehicle's model error, as mpcgps sitl takes it")
    t.add_argument("--observation", choices=tuple(OBSERVATIONS), default=defaults.observation,
                   help="the policy's input layout (paper+range adds the downward range)")
    t.add_argument("--sensor-noise", type=float, default=defaults.sensor_noise,
                   help="the sensors' noise, a multiple of the vehicle's")
    t.add_argument("--max-duration", type=float, default=defaults.max_duration_s,
                   help="an episode's cap, simulated seconds")
    t.add_argument("--steps", type=int, required=True, help="environment steps to train")
    t.add_argument("--seed", type=int, default=defaults.seed,
                   help="the run's seed, in the training range 0..999")
    t.add_argument("--out", type=Path, required=True,
                   help="the run folder (config.json, checkpoints/, policy.onnx)")
    t.add_argument("--envs", type=int, default=defaults.envs,
                   help="environments stepped together (rllib: env runners)")
    t.add_argument("--vec-env", choices=VEC_ENVS, default=defaults.vec_env,
                   help="sb3: the environments in this process (dummy) or one process each")
    t.add_argument("--threads", type=int, default=defaults.threads,
                   help="sb3 batched: threads of the compiled step (default 0: every CPU)")
    t.add_argument("--normalize", action=argparse.BooleanOptionalAction,
                   default=defaults.normalize,
                   help="sb3: standardise observations by running statistics (VecNormalize)")
    t.add_argument("--checkpoint-every", type=int, default=defaults.checkpoint_every,
                   help="steps between checkpoints")
    t.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="an algorithm setting: sb3 a constructor keyword (n_steps=256), "
                        "rllib a training() keyword (train_batch_size_per_learner=400); "
                        "repeatable")
    t.add_argument("--address", default=None,
                   help="rllib: the Ray cluster's address (default: a local Ray)")
    t.add_argument("-v", "--verbose", action="store_true", help="log checkpoints")
    return p


def config_from_args(args: argparse.Namespace) -> RlConfig:
    """The run's RlConfig; ConfigError for a bad option."""
    return RlConfig(out=args.out, algo=args.algo, backend=args.backend, world=args.world,
                    model_error=args.model_error, observation=args.observation,
                    sensor_noise=args.sensor_noise, max_duration_s=args.max_duration,
                    steps=args.steps, seed=args.seed, envs=args.envs, vec_env=args.vec_env,
                    normalize=args.normalize, checkpoint_every=args.checkpoint_every,
                    params=parse_params(args.param), address=args.address,
                    threads=args.threads)


def run(config: RlConfig) -> dict:
    """Train with the config's backend; its summary."""
    if config.backend == "rllib":
        from training.rl.rllib import train  # Ray: only for this backend
    else:
        from training.rl.sb3 import train  # torch, Stable-Baselines3: not for --help
    return train(config)


def main(argv: list[str] | None = None) -> int:
    """Parse, train, print the summary; 2 for bad options or a folder of another run."""
    args = parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s: %(message)s")
    try:
        summary = run(config_from_args(args))
    except ConfigError as exc:
        print(f"mpcgps rl train: {exc}", file=sys.stderr)
        return 2
    ret = summary["return_mean"]
    crashes = (f"{summary['crashes']} of {summary['episodes']} episodes crashed; "
               if "crashes" in summary else "")
    print(f"trained {summary['steps']} steps; {crashes}"
          + (f"recent episodes (up to 100): mean return {ret:.1f}, mean length "
             f"{summary['length_mean']:.0f} steps; " if ret is not None else "")
          + f"policy: {summary['policy']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
