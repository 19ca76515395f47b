"""Where a result came from: the command, the source commit, the date and the machine.

Every result file the project writes for docs/results.md (an evaluation, a robustness sweep,
a table, a benchmark run) carries this record, so that each figure can be traced to the
command that made it and rerun (docs/design.md §8).
"""

from __future__ import annotations

import os
import platform
import shlex
import subprocess
import sys
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path

SOURCE = Path(__file__).resolve().parents[2]
"""The source tree this module was loaded from."""
PACKAGES = ("numpy", "numba", "pymavlink", "scipy", "onnxruntime", "torch")
"""The libraries whose versions a result records."""


def commit() -> str:
    """The source tree's git commit, with ``-dirty`` if it has uncommitted changes to tracked
    files; 'unknown' outside a git checkout."""
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                              cwd=SOURCE, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, cwd=SOURCE, timeout=10,
                               check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head + ("-dirty" if dirty else "")


def machine() -> dict:
    """Platform, CPU model and count, Python and library versions."""
    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    versions = {}
    for package in PACKAGES:
        try:
            versions[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            versions[package] = None
    return {"platform": platform.platform(), "machine": platform.machine(),
            "cpu_model": model, "cpu_count": os.cpu_count(),
            "cpu_affinity": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
            else None,
            "python": sys.version.split()[0], "versions": versions}


def provenance(command: list[str]) -> dict:
    """The record of a result: the command that makes it again (as one shell line), the
    commit, the UTC date and the machine."""
    return {"command": shlex.join(command), "commit": commit(),
            "date_utc": datetime.now(UTC).isoformat(timespec="seconds"), "machine": machine()}
