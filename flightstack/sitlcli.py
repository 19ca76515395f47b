"""``mpcgps sitl`` (also ``python -m flightstack``): parse arguments, run the vehicle."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from flightstack.core.choices import AIRFRAMES, LOCKSTEP_SILENCE_S
from flightstack.core.errors import ConfigError
from flightstack.core.help import HelpFormatter, description
from flightstack.core.registry import MODEL_ERRORS, WORLDS

if TYPE_CHECKING:
    from flightstack.server import SitlConfig


def parser() -> argparse.ArgumentParser:
    """Command-line options (docs/design.md §6)."""
    p = argparse.ArgumentParser(prog="mpcgps sitl", description=description(__doc__),
                                formatter_class=HelpFormatter)
    p.add_argument("--instance", type=int, default=0, help="ports shift by I, sysid 1+I")
    p.add_argument("--world", default="cylinder",
                   help=f"{' | '.join(WORLDS.names())} or a world JSON file")
    p.add_argument("--seed", type=int, default=0, help="world and sensor-noise seed")
    p.add_argument("--api-link", choices=("instrumented", "onboard"), default="instrumented",
                   help="instrumented: with motion capture (training); onboard: onboard "
                   "sensors only, no position (deployment)")
    timing = p.add_mutually_exclusive_group()
    timing.add_argument("--lockstep", action="store_true", help="step with the API controller")
    timing.add_argument("--speed", type=float, default=1.0, help="real-time factor")
    p.add_argument("--airframe", choices=AIRFRAMES, default=AIRFRAMES[0],
                   help="quad: the IRIS+ (PX4's SYS_AUTOSTART 10015); hex: a hexarotor X with "
                        "PX4's SIH hex motor layout (10044)")
    p.add_argument("--model-error", choices=MODEL_ERRORS.names(), default="none",
                   help="what the vehicle's true parameters differ by from the nominal airframe")
    p.add_argument("--sensor-noise", type=float, default=1.0,
                   help="initial SIM_NOISE_SCALE (0 = exact sensors)")
    p.add_argument("--bind", default="127.0.0.1", help="address the links bind")
    p.add_argument("--remote-host", default="127.0.0.1", help="address the links send to")
    p.add_argument("--gcs-port", type=int, help="local GCS port (default 18570+I; 0: the OS "
                   "picks a free one)")
    p.add_argument("--gcs-remote-port", type=int, help="remote GCS port (default 14550; 0: none, "
                   "answer only who sends to the local port)")
    p.add_argument("--api-port", type=int, help="local API port (default 14580+I; 0: the OS "
                   "picks a free one)")
    p.add_argument("--api-remote-port", type=int, help="remote API port (default 14540+I; 0: "
                   "none, answer only who sends to the local port)")
    p.add_argument("--payload-port", type=int, help="local port of the onboard payload link "
                   "(default 14280+I; 0: the OS picks a free one)")
    p.add_argument("--payload-remote-port", type=int, help="remote payload port (default "
                   "14030+I; 0: none, answer only who sends to the local port)")
    p.add_argument("--no-payload-link", action="store_true",
                   help="open no payload link (PX4's third SITL link)")
    p.add_argument("--ports-file", type=Path, metavar="PATH", help="once every link is bound, "
                   "write their ports there as JSON (for launchers: docs/design.md §1)")
    p.add_argument("--log-dir", type=Path, default=Path("logs"), help="where .tlogs go")
    p.add_argument("--no-tlog", action="store_true", help="write no .tlog (nor .ulg)")
    p.add_argument("--no-ulog", action="store_true",
                   help="write no ULog (.ulg, PX4's flight log) beside the .tlogs")
    p.add_argument("--max-steps", type=int, help="stop after N control steps")
    p.add_argument("--spin-us", type=float, default=2000.0,
                   help="lockstep: poll this long before sleeping (0 = always sleep)")
    p.add_argument("--lockstep-silence", type=float, default=LOCKSTEP_SILENCE_S, metavar="S",
                   help="lockstep: after S s of wall time without the controller's answer, run "
                        "in real time (0: wait for it forever)")
    p.add_argument("--signing-key", type=Path, metavar="FILE", help="MAVLink 2 signing key "
                   "(64 hex digits): sign every frame sent, refuse frames not signed with it")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="set a parameter at boot, as PX4's `param set` (repeatable), "
                        "e.g. SYS_FAILURE_EN=1")
    p.add_argument("-v", "--verbose", action="store_true", help="log every link event")
    return p


def boot_params(pairs: list[str]) -> tuple[tuple[str, float], ...]:
    """NAME=VALUE strings -> (name, value) pairs; ConfigError names a malformed one."""
    out = []
    for pair in pairs:
        name, sep, value = pair.partition("=")
        try:
            out.append((name.strip(), float(value)))
        except ValueError:
            sep = ""
        if not sep or not name.strip():
            raise ConfigError(f"--param {pair!r}: expected NAME=VALUE with a number")
    return tuple(out)


def config_from_args(args: argparse.Namespace) -> SitlConfig:
    """The SitlConfig of parsed arguments, its world and model error resolved once into its
    Scenario (flightstack/core/scenario.py); WorldError for an unknown world."""
    from flightstack.core.scenario import resolve_scenario
    from flightstack.server import SitlConfig  # numba and pymavlink: to run, not for --help

    if args.speed <= 0:
        raise ConfigError(f"--speed must be > 0, got {args.speed}")
    return SitlConfig(
        instance=args.instance, seed=args.seed, api_link=args.api_link,
        scenario=resolve_scenario(world=args.world, model_error=args.model_error,
                                  sensor_noise=args.sensor_noise, airframe=args.airframe),
        lockstep=args.lockstep, speed=args.speed,
        bind_host=args.bind, remote_host=args.remote_host, gcs_local_port=args.gcs_port,
        gcs_remote_port=args.gcs_remote_port, api_local_port=args.api_port,
        api_remote_port=args.api_remote_port, payload_link=not args.no_payload_link,
        payload_local_port=args.payload_port, payload_remote_port=args.payload_remote_port,
        log_dir=None if args.no_tlog else args.log_dir, ulog=not args.no_ulog,
        noise_scale=args.sensor_noise,
        max_steps=args.max_steps, spin_s=max(args.spin_us, 0.0) * 1e-6,
        lockstep_silence_s=max(args.lockstep_silence, 0.0),
        params=boot_params(args.param), signing_key=args.signing_key,
        ports_file=args.ports_file,
    )


def main(argv: list[str] | None = None) -> int:
    """Run one vehicle until SIGINT/SIGTERM."""
    args = parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(asctime)s %(name)s %(levelname)s: %(message)s")
    try:
        config = config_from_args(args)
        from flightstack import kernels
        from flightstack.server import SitlServer

        kernels.prepare_if_cold()  # a machine's first run: say what compiles, not a silence

        with SitlServer(config) as server:
            return server.run()
    except ConfigError as exc:
        print(f"mpcgps sitl: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"mpcgps sitl: cannot open the links: {exc}", file=sys.stderr)
        return 2
