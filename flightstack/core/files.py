"""Files written whole or not at all: rollouts, run folders, checkpoints, policies, plots."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def _process_umask() -> int:
    """The process's umask (read by setting it, so once, at import)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


FILE_MODE = 0o666 & ~_process_umask()
"""Mode of the files the project writes: what open() would give (mkstemp's is 0600)."""


def atomic_write(path: Path, write) -> Path:
    """Call write(file) on a temporary file beside path, fsync, then rename it to path: a
    reader (or a process killed meanwhile) sees the old file or the new one, never half. The
    file gets FILE_MODE, as one written by open()."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, FILE_MODE)
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
