"""Where the cells run: one after another on this machine, or as Ray tasks on a cluster.

Both backends run the same ``run_cell`` and leave the same folder behind, so a table is the
same whichever ran it. The local backend runs each cell in ``<out>/cells/<name>`` with every
core (training workers, test flights in parallel). The Ray backend makes each cell a task
that asks for the CPUs its vehicle workers use; the task unpacks what the driver holds of
the cell into a temporary folder on its node, finds free ports there, runs the cell and
returns the folder packed, which the driver unpacks into ``<out>/cells/<name>`` (no shared
filesystem). The training rollouts' ``.tlog``s stay on the node: they are the bulk of a run
and the table needs none of them.

Resume: a cell whose cell.json is in the driver's folder is never recomputed. Killed, the
local backend resumes a cell inside its training (after the last complete iteration) or its
test flights (the recorded ones kept); the Ray backend resumes from what the driver holds of
the cell, which for a cell in flight on another node is what it had before the task began.
"""

from __future__ import annotations

import io
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from flightstack.core.errors import ConfigError
from training.table.cell import TableSettings, finished, run_cell
from training.table.grid import Cell

Say = Callable[[str], None]


class Tally:
    """Cells done / running / left, and a line per finished cell with its phase times."""

    def __init__(self, cells: list[Cell], say: Say):
        self.left = list(cells)
        self.running: list[Cell] = []
        self.done: list[Cell] = []
        self.say = say
        self.t0 = time.monotonic()

    def start(self, cell: Cell) -> None:
        self.left.remove(cell)
        self.running.append(cell)
        self.say(f"{self.counts()} | started {cell.name}")

    def finish(self, cell: Cell, result: dict | None, recorded: bool = False) -> None:
        if cell in self.left:
            self.left.remove(cell)
        if cell in self.running:
            self.running.remove(cell)
        self.done.append(cell)
        self.say(f"{self.counts()} | {cell.name}: {describe(result, recorded)}")

    def counts(self) -> str:
        return (f"[table {time.monotonic() - self.t0:7.0f} s] cells: {len(self.done)} done, "
                f"{len(self.running)} running, {len(self.left)} left")


def describe(result: dict | None, recorded: bool) -> str:
    """One line: the cell's figures and where its time went."""
    if result is None:
        return "failed"
    if "error" in result:
        return f"failed: {result['error']}"
    wall = result["wall_s"]
    phases = ", ".join(f"{p} {s:.0f}" for p, s in wall["training_phases"].items())
    return (f"{result['training_crashes']} crashes in {result['training_rollouts']} rollouts; "
            f"test flights {result['duration_mean_s']:.1f} ± {result['duration_std_s']:.1f} s, "
            f"{sum(result['progress_m']) / len(result['progress_m']):.1f} m along the task"
            + (" (done before)" if recorded else
               f"; wall s: training {wall['training']:.0f} ({phases}), test flights "
               f"{wall['test_flights']:.0f}"))


def run_local(cells: list[Cell], settings: TableSettings, out: Path,
              say: Say) -> dict[Cell, dict]:
    """Every cell in turn on this machine; a cell that fails is reported and left undone."""
    tally = Tally(cells, say)
    results = {}
    for cell in cells:
        folder = out / "cells" / cell.name
        done = finished(cell, settings, folder)
        if done is None:
            tally.start(cell)
            try:
                done = run_cell(cell, settings, folder)
            except (ConfigError, RuntimeError, OSError, subprocess.SubprocessError) as exc:
                done = {"error": f"{type(exc).__name__}: {exc}"}
            tally.finish(cell, done)
        else:
            tally.finish(cell, done, recorded=True)
        results[cell] = done
    return results


EXCLUDED_SUFFIX = ".tlog"
"""Files of a training run's rollouts that the Ray backend leaves on the node."""


def pack(folder: Path) -> bytes:
    """The folder as a gzipped tar, its training rollouts' .tlogs left out (b'' if absent)."""
    if not folder.is_dir():
        return b""
    buffer = io.BytesIO()

    def keep(info: tarfile.TarInfo) -> tarfile.TarInfo | None:
        in_rollouts = "/rollouts/" in info.name
        return None if in_rollouts and info.name.endswith(EXCLUDED_SUFFIX) else info

    with tarfile.open(fileobj=buffer, mode="w:gz") as tar:
        tar.add(folder, arcname=".", filter=keep)
    return buffer.getvalue()


def unpack(blob: bytes, folder: Path) -> None:
    """pack's bytes into folder (made if needed); files already there are replaced."""
    folder.mkdir(parents=True, exist_ok=True)
    if blob:
        with tarfile.open(fileobj=io.BytesIO(blob), mode="r:gz") as tar:
            tar.extractall(folder, filter="data")


def ray_cell(cell: Cell, settings: TableSettings, blob: bytes) -> bytes:
    """A Ray task: the cell run in a temporary folder of its node, returned packed."""
    scratch = Path(tempfile.mkdtemp(prefix=f"mpcgps-{cell.name}-"))
    try:
        folder = scratch / cell.name
        unpack(blob, folder)
        run_cell(cell, settings, folder)
        return pack(folder)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def run_ray(cells: list[Cell], settings: TableSettings, out: Path, say: Say, cpus: int,
            address: str | None) -> dict[Cell, dict]:
    """Every unfinished cell as a Ray task of ``cpus`` CPUs on the cluster at address (None:
    a local one); each finished cell unpacked into out as it arrives."""
    try:
        import ray
    except ImportError:
        raise ConfigError("--backend ray needs Ray: pip install 'mpcgps[cluster]'") from None
    ray.init(address=address, include_dashboard=False, log_to_driver=False,
             logging_level="ERROR")
    try:
        task = ray.remote(num_cpus=cpus, max_retries=0)(ray_cell)
        tally = Tally(cells, say)
        results, pending = {}, {}
        for cell in cells:
            folder = out / "cells" / cell.name
            done = finished(cell, settings, folder)
            if done is not None:
                results[cell] = done
                tally.finish(cell, done, recorded=True)
                continue
            pending[task.remote(cell, settings, pack(folder))] = cell
            tally.start(cell)
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            cell = pending.pop(ready[0])
            folder = out / "cells" / cell.name
            try:
                unpack(ray.get(ready[0]), folder)
                results[cell] = finished(cell, settings, folder) or {"error": "no cell.json"}
            except ray.exceptions.RayError as exc:
                results[cell] = {"error": str(exc).strip().splitlines()[-1]}
            tally.finish(cell, results[cell])
        return results
    finally:
        ray.shutdown()


def run_cells(backend: str, cells: list[Cell], settings: TableSettings, out: Path,
              cpus: int, address: str | None = None, say: Say | None = None
              ) -> dict[Cell, dict]:
    """The cells' results by the chosen backend (progress lines to say, stderr by default)."""
    say = say or (lambda line: print(line, file=sys.stderr, flush=True))
    if backend == "ray":
        return run_ray(cells, settings, out, say, cpus, address)
    return run_local(cells, settings, out, say)
