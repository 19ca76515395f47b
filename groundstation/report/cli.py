"""``mpcgps report FOLDER [--out FILE]``: one HTML page, opened offline, of what an evaluation,
a robustness sweep, a training run or the table wrote (groundstation/report/page.py).

FOLDER is what ``mpcgps evaluate``, ``robustness``, ``train`` or ``table`` wrote; the page goes
to FOLDER/report.html unless ``--out`` says otherwise, and its path is printed.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from flightstack.core.errors import ConfigError
from flightstack.core.help import HelpFormatter, description


def main(argv: list[str] | None = None) -> int:
    """Write the page; a folder that is none of the four kinds is a one-line error."""
    p = argparse.ArgumentParser(prog="mpcgps report", description=description(__doc__),
                                formatter_class=HelpFormatter)
    p.add_argument("folder", type=Path, help="an evaluation, robustness, run or table folder")
    p.add_argument("--out", type=Path, default=None, help="the page's path (default "
                   "FOLDER/report.html)")
    args = p.parse_args(argv)
    from groundstation.report.page import report_folder  # plotly: not for --help

    try:
        path = report_folder(args.folder, args.out)
    except ConfigError as exc:
        print(f"mpcgps report: {exc}", file=sys.stderr)
        return 2
    print(f"report: {path}")
    return 0
