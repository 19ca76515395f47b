"""A machine's first run: the compiled kernels made ready from an empty numba cache.

``kernels.prepare`` with the vehicle's and the ground station's stages (what a training run
prepares before its workers start), in a child process whose ``NUMBA_CACHE_DIR`` is a fresh
temporary folder: once compiling in that one process (``jobs=1``), once in as many child
processes as cores (the default), then once more warm (loading what the second run cached).
On request only (``--only coldstart``): two cold compiles take a few minutes.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass

from benchmarks.stats import Row
from flightstack.kernels import VEHICLE_STAGES
from groundstation.kernels import GROUND_STATION_STAGES

SECTION = "first run (numba kernels from an empty cache)"
PREPARE = ("import sys; from flightstack import kernels; "
           "from groundstation.kernels import GROUND_STATION_STAGES; "
           "kernels.prepare(kernels.VEHICLE_STAGES + GROUND_STATION_STAGES, "
           "jobs=int(sys.argv[1]) or None)")


@dataclass(frozen=True)
class ColdStartConfig:
    """How many compiling processes the parallel run uses (0: the core count)."""

    jobs: int = 0


def prepare_s(cache_dir: str, jobs: int) -> float:
    """Wall seconds of one ``prepare`` in a child process with that numba cache folder."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    t0 = time.monotonic()
    subprocess.run([sys.executable, "-c", PREPARE, str(jobs)], env=env, check=True,
                   stderr=subprocess.DEVNULL)
    return time.monotonic() - t0


def run(config: ColdStartConfig) -> list[Row]:
    """Rows: cold in one process, cold in parallel, warm; one sample each."""
    cores = config.jobs or os.cpu_count() or 1
    with tempfile.TemporaryDirectory(prefix="mpcgps-cold-a-") as one, \
            tempfile.TemporaryDirectory(prefix="mpcgps-cold-b-") as many:
        serial = prepare_s(one, 1)
        parallel = prepare_s(many, cores)
        warm = prepare_s(many, cores)
    note = (f"kernels.prepare of the vehicle's and the ground station's kernels "
            f"({len(VEHICLE_STAGES + GROUND_STATION_STAGES)} groups)")
    return [
        Row("cold start, compiled in one process", "s", [serial], section=SECTION, note=note),
        Row(f"cold start, compiled in {cores} processes at once", "s", [parallel],
            section=SECTION, note=note),
        Row("warm start (loaded from the cache)", "s", [warm], section=SECTION, note=note),
    ]
