"""``mpcgps deploy`` (also ``python -m deploy``): fly an ONNX policy onboard, from sensors only.

Binds the vehicle's API link (udp 14540+I, as a companion computer), checks the policy file,
and flies it every control step. With ``--takeover`` it flies one flight: a vehicle standing on
the ground first takes off (AUTO.TAKEOFF to the training task's start altitude) and is taken
over in OFFBOARD once it holds there, at hover; the run ends with that flight (its
``--max-duration`` seconds of simulated time, the vehicle leaving OFFBOARD, the watchdog's
LAND, a crash, a restart, SIGINT/SIGTERM). Without it an operator engages OFFBOARD, as often as
they like, until a crash, ``--max-duration`` since the latest takeover, or a signal. Then it
prints what was flown and the timing (and writes them as JSON with ``--timing-json``). Exit
codes: 0 stopped as asked (duration, signal), 1 an ending that is not a full flight (crash,
watchdog LAND, left OFFBOARD, restarted, never airborne, takeoff or takeover refused or
failed, no vehicle), 2 a usage error or an unusable policy file.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from flightstack.core.errors import ConfigError
from flightstack.core.help import HelpFormatter, description

if TYPE_CHECKING:
    from deploy.runner import DeployConfig


def parser() -> argparse.ArgumentParser:
    """Command-line options (docs/design.md §6)."""
    p = argparse.ArgumentParser(prog="mpcgps deploy", description=description(__doc__),
                                formatter_class=HelpFormatter)
    p.add_argument("--policy", type=Path, required=True, help="policy.onnx (docs/design.md §5)")
    p.add_argument("--instance", type=int, default=0, help="vehicle instance I: udp 14540+I, "
                   "system id 1+I")
    p.add_argument("--takeover", action="store_true", help="fly one flight: after 1 s of "
                   "streamed commands, select OFFBOARD and arm; a vehicle on the ground takes "
                   "off first and is taken over at hover; the run ends with the flight "
                   "(default: wait for an operator, any number of flights)")
    p.add_argument("--takeoff-altitude", type=float, metavar="M", help="height above the "
                   "ground to take off to with --takeover (default: the start altitude of "
                   "the policy's training task)")
    timing = p.add_mutually_exclusive_group()
    timing.add_argument("--lockstep", action="store_true",
                        help="the vehicle runs --lockstep: answer every frame")
    timing.add_argument("--realtime", action="store_true",
                        help="the vehicle runs in real time (default)")
    p.add_argument("--max-duration", type=float, metavar="S",
                   help="stop after S seconds of simulated time since the takeover "
                   "(with --takeover the flight's own end stops it sooner)")
    p.add_argument("--timing-json", type=Path, metavar="PATH",
                   help="write the flight summary (takeoff, each flight's end, duration, "
                   "distance, altitude range) and timing here as JSON")
    p.add_argument("--api-port", type=int, metavar="P", help="udp port to bind, where the "
                   "vehicle sends its API link (default 14540+I; 0: a port the OS picks, "
                   "the default with --vehicle-port)")
    p.add_argument("--vehicle-port", type=int, metavar="P", help="the vehicle's own API port: "
                   "say HEARTBEAT there until it answers (udpout; then --api-port defaults to "
                   "a free one)")
    p.add_argument("--bind", default="127.0.0.1", help="address to bind")
    p.add_argument("--system-id", type=int, help="the vehicle's system id (default 1+I)")
    p.add_argument("--connect-timeout", type=float, default=30.0, metavar="S",
                   help="wait this long for the vehicle's HEARTBEAT")
    p.add_argument("--onnxruntime", action="store_true", help="run the network with "
                   "onnxruntime even where the compiled kernel supports the graph")
    p.add_argument("--signing-key", type=Path, metavar="FILE", help="MAVLink 2 signing key "
                   "of the vehicle (sign every frame sent)")
    p.add_argument("-v", "--verbose", action="store_true", help="log every link event")
    return p


def config_from_args(args: argparse.Namespace) -> DeployConfig:
    """The DeployConfig of parsed arguments (ConfigError for a bad value)."""
    from deploy.runner import DeployConfig  # onnx and the kernels: not for --help

    return DeployConfig(
        policy=args.policy, instance=args.instance, takeover=args.takeover,
        takeoff_altitude_m=args.takeoff_altitude, lockstep=args.lockstep,
        max_duration_s=args.max_duration, timing_json=args.timing_json,
        api_port=args.api_port, vehicle_port=args.vehicle_port, bind_host=args.bind,
        system_id=args.system_id,
        connect_timeout_s=args.connect_timeout, force_onnxruntime=args.onnxruntime,
        signing_key=args.signing_key,
    )


def main(argv: list[str] | None = None) -> int:
    """Parse the options and run; errors a user can fix are one line on stderr, exit 2."""
    args = parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(asctime)s %(name)s %(levelname)s: %(message)s")
    from deploy.runner import run
    from flightstack.core.endpoint import PortTaken
    from flightstack.core.policyfile import PolicyFileError

    try:
        return run(config_from_args(args))
    except (ConfigError, PolicyFileError) as exc:
        print(f"mpcgps deploy: {exc}", file=sys.stderr)
        return 2
    except PortTaken as exc:
        print(f"mpcgps deploy: {exc}; --api-port P or --instance I binds another",
              file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"mpcgps deploy: cannot open the link: {exc}", file=sys.stderr)
        return 2
