"""``mpcgps bench [PART ...] [OPTIONS]``: ``python -m benchmarks`` with the parts named first.

``mpcgps bench deploy --quick`` is ``python -m benchmarks --only deploy --quick``; ``mpcgps bench``
alone runs the default parts (benchmarks.DEFAULT_PARTS: all but training and
coldstart). The options are the runner's.
"""

from __future__ import annotations

import argparse
import sys

from benchmarks.options import DEFAULT_PARTS, PARTS, parser


def split_parts(argv: list[str]) -> tuple[list[str], list[str]]:
    """(leading part names, the rest): the arguments before the first option are parts."""
    n = next((i for i, arg in enumerate(argv) if arg.startswith("-")), len(argv))
    return argv[:n], argv[n:]


def help_parser() -> argparse.ArgumentParser:
    """The runner's options under this command's name, with the parts it takes first: what
    ``--help`` prints, one usage block."""
    p = parser("mpcgps bench")
    p.usage = "%(prog)s [PART ...] [OPTIONS]"
    p.add_argument("part", nargs="*", metavar="PART", default=DEFAULT_PARTS,
                   help=f"parts to run, before any option: {' | '.join(PARTS)}")
    return p


def main(argv: list[str] | None = None) -> int:
    """Map the parts to ``--only`` and run the benchmarks; 2 for an unknown part."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parts, rest = split_parts(argv)
    if any(arg in ("-h", "--help") for arg in rest):
        help_parser().print_help()
        return 0
    unknown = [p for p in parts if p not in PARTS]
    if unknown:
        print(f"mpcgps bench: unknown part {unknown[0]!r}; choose from "
              f"{', '.join(PARTS)}", file=sys.stderr)
        return 2
    from benchmarks import runner  # every part's modules: to run, not for --help

    return runner.main([arg for part in parts for arg in ("--only", part)] + rest,
                       command=("mpcgps", "bench", *argv))
