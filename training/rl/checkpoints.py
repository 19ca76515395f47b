"""A run's checkpoints: ``DIR/checkpoints/step_NNNNNNNNN/``, each complete once its
``checkpoint.json`` (the step count, written last and atomically) is there.

A run killed at any moment leaves its newest complete checkpoint and at most one partial one;
``newest`` finds the complete one a restart loads (reading only: a run may be writing the
next), and ``commit`` removes every other once a newer one is complete, the partial ones of
earlier runs among them, so the folder holds one;
``seed_at`` seeds a restart.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from flightstack.core.files import atomic_write

MARKER = "checkpoint.json"
"""Written last: its presence makes a checkpoint complete."""


def folder_of(out: Path, steps: int) -> Path:
    """The folder of the checkpoint at steps (created empty, any partial one removed)."""
    folder = out / "checkpoints" / f"step_{steps:09d}"
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    return folder


def commit(folder: Path, steps: int) -> None:
    """Mark folder complete at steps, then remove every other checkpoint."""
    text = json.dumps({"steps": steps}).encode()
    atomic_write(folder / MARKER, lambda f: f.write(text))
    for other in folder.parent.iterdir():
        if other != folder:
            shutil.rmtree(other, ignore_errors=True)


def newest(out: Path) -> tuple[Path, int] | None:
    """The newest complete checkpoint and its step count (None if there is none)."""
    root = out / "checkpoints"
    complete = [(folder, json.loads((folder / MARKER).read_text())["steps"])
                for folder in (root.iterdir() if root.is_dir() else ())
                if (folder / MARKER).is_file()]
    return max(complete, key=lambda c: c[1]) if complete else None


def seed_at(seed: int, steps: int) -> int:
    """The seed of the environments and generators of a run started (steps 0: the run's
    seed) or restarted at steps (one derived from both, so that a restart does not fly again
    the episodes the run began with)."""
    if steps == 0:
        return seed
    return int(np.random.SeedSequence([seed, steps]).generate_state(1)[0] >> 1)
