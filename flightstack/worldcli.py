"""``mpcgps world NAME|FILE --seed S --out F.json``: write a built-in or checked world file.

The forest is written in its generator form (``"generator": {"name": "forest", "seed": S}``),
every other world with its obstacles listed; see flightstack/core/worldfile.py for the format.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from flightstack.core.errors import WorldError
from flightstack.core.help import HelpFormatter, description
from flightstack.core.registry import WORLDS, seeded_names


def parser() -> argparse.ArgumentParser:
    """Arguments of ``mpcgps world`` (docs/design.md §5: the world file)."""
    parser = argparse.ArgumentParser(prog="mpcgps world", description=description(__doc__),
                                     formatter_class=HelpFormatter)
    parser.add_argument("world", metavar="NAME|FILE",
                        help="a built-in world or a world file: " + "; ".join(
                            f"{w.name} ({w.help})" for w in WORLDS))
    parser.add_argument("--seed", type=int, default=0,
                        help=f"seed of the {' and '.join(seeded_names())} generators")
    parser.add_argument("--out", type=Path, required=True, help="world file to write (.json)")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Write the world; print where. Returns 0, or 2 with one line on stderr, ``mpcgps world:
    <what is wrong>`` as the other commands say it, on bad input."""
    args = parser().parse_args(argv)
    from flightstack.core.worldfile import save_world  # numba: to write, not for --help
    from flightstack.core.worlds import world_by_name_or_file

    try:
        world = world_by_name_or_file(args.world, args.seed)
        path = save_world(world, args.out)
    except WorldError as error:
        print(f"mpcgps world: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        print(f"mpcgps world: {args.out}: cannot write the world file: {error.strerror}",
              file=sys.stderr)
        return 2
    print(f"wrote world {world.name!r} (seed {world.seed}) to {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
