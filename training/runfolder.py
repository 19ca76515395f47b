"""The run folder (docs/design.md §5) and its atomic files: config, checkpoints, metrics.

``runs/<task>__<model-error>__<variant>__<seed>__<utc>/``::

    config.toml                 complete and reloadable (training.config.to_toml)
    metrics.jsonl               one line per complete iteration
    iter_01/plans/c00.pkl       each condition's ConditionPlan (what the workers fly)
    iter_01/rollouts/c00_s0.npz the rollouts, each with its .tlog beside it
    iter_01/checkpoint.npz      everything the next iteration needs (written last)
    policy.onnx, *.png          after the run (export, plots)

An iteration is complete when its checkpoint exists: ``--resume`` loads the newest one and
re-flies the iteration after it from scratch (its partial files are removed first), so no
iteration's data is lost or duplicated. Every file is written to a temporary name in the same
folder and then renamed, so a SIGKILL leaves either the old file or the new one.
"""

from __future__ import annotations

import json
import re
import shutil
import zipfile
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from flightstack.core.errors import ConfigError
from flightstack.core.files import atomic_write
from training.config import TrainConfig, load_config, to_toml

CHECKPOINT_FORMAT = "mpcgps-checkpoint/1"
"""Stored under the key ``format`` of every checkpoint."""
_ITERATION_DIR = re.compile(r"^iter_(\d+)$")


def run_name(config: TrainConfig, utc: datetime | None = None) -> str:
    """<task>__<model-error>__<variant>__<seed>__<utc> (docs/style.md principle 12)."""
    utc = utc or datetime.now(UTC)
    return (f"{config.task}__{config.model_error}__{config.variant}__{config.seed}__"
            f"{utc:%Y%m%dT%H%M%SZ}")


class RunFolder:
    """Paths and atomic files of one run."""

    def __init__(self, path: Path, config: TrainConfig):
        self.path = path
        self.config = config

    @classmethod
    def create(cls, config: TrainConfig, root: Path) -> RunFolder:
        """A new run folder under root with its config.toml."""
        path = root / run_name(config)
        suffix = 1
        while path.exists():  # two runs started in the same second
            path = root / f"{run_name(config)}_{suffix}"
            suffix += 1
        path.mkdir(parents=True)
        atomic_write(path / "config.toml", lambda f: f.write(to_toml(config).encode()))
        return cls(path, config)

    @classmethod
    def at(cls, path: Path, config: TrainConfig) -> RunFolder:
        """The run of config at a fixed path: opened if it is there (ConfigError if it holds
        another config; where its vehicles ran, first_instance and workers, may differ), else
        created empty with its config.toml."""
        if (path / "config.toml").is_file():
            held = replace(cls.open(path).config, first_instance=config.first_instance,
                           workers=config.workers)
            if to_toml(held) != to_toml(config):
                raise ConfigError(f"{path}: holds a run of another config")
            return cls(path, config)
        path.mkdir(parents=True, exist_ok=True)
        atomic_write(path / "config.toml", lambda f: f.write(to_toml(config).encode()))
        return cls(path, config)

    @classmethod
    def open(cls, path: Path) -> RunFolder:
        """An existing run (for --resume and export); ConfigError if it is not one."""
        if not (path / "config.toml").is_file():
            raise ConfigError(f"{path}: not a run folder (no config.toml)")
        return cls(path, load_config(path / "config.toml"))

    def iteration_dir(self, k: int) -> Path:
        """iter_KK of GPS iteration k (from 1)."""
        return self.path / f"iter_{k:02d}"

    def plan_path(self, k: int, condition: int) -> Path:
        return self.iteration_dir(k) / "plans" / f"c{condition:02d}.pkl"

    def rollout_path(self, k: int, condition: int, sample: int) -> Path:
        return self.iteration_dir(k) / "rollouts" / f"c{condition:02d}_s{sample}.npz"

    def checkpoint_path(self, k: int) -> Path:
        return self.iteration_dir(k) / "checkpoint.npz"

    def last_complete_iteration(self) -> int:
        """The newest k whose checkpoint exists (0 if none)."""
        done = [int(m.group(1)) for p in self.path.iterdir()
                if (m := _ITERATION_DIR.match(p.name)) and (p / "checkpoint.npz").is_file()]
        return max(done, default=0)

    def clear_iteration(self, k: int) -> None:
        """Remove what an interrupted iteration k left behind."""
        shutil.rmtree(self.iteration_dir(k), ignore_errors=True)

    def write_metrics(self, metrics: list[dict]) -> Path:
        """metrics.jsonl with exactly these lines (rewritten whole, atomically)."""
        text = "".join(json.dumps(m, sort_keys=True) + "\n" for m in metrics)
        return atomic_write(self.path / "metrics.jsonl", lambda f: f.write(text.encode()))


def save_checkpoint(path: Path, arrays: dict[str, np.ndarray], meta: dict) -> Path:
    """A checkpoint .npz: the arrays, the JSON meta and the format tag, atomically."""
    stored = {name: np.asarray(value) for name, value in arrays.items()}
    stored["meta"] = np.asarray(json.dumps(meta, sort_keys=True))
    stored["format"] = np.asarray(CHECKPOINT_FORMAT)
    return atomic_write(path, lambda f: np.savez(f, **stored))


def load_checkpoint(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    """(arrays, meta) of a checkpoint; ConfigError naming the file and field if corrupt."""
    try:
        with np.load(path, allow_pickle=False) as data:
            stored = {name: data[name] for name in data.files}
    except FileNotFoundError as exc:
        raise ConfigError(f"{path}: no such checkpoint") from exc
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ConfigError(f"{path}: corrupt checkpoint, not a readable .npz ({exc})") from exc
    fmt = stored.pop("format", None)
    if fmt is None or fmt.shape != () or str(fmt) != CHECKPOINT_FORMAT:
        raise ConfigError(f"{path}: field 'format' must be {CHECKPOINT_FORMAT!r}")
    raw = stored.pop("meta", None)
    try:
        meta = json.loads(str(raw)) if raw is not None and raw.shape == () else None
    except json.JSONDecodeError:
        meta = None
    if not isinstance(meta, dict):
        raise ConfigError(f"{path}: field 'meta' must be a JSON object")
    for name, value in stored.items():
        if value.dtype.kind == "f" and not np.all(np.isfinite(value)):
            raise ConfigError(f"{path}: field '{name}' has non-finite values")
    return stored, meta


def require(arrays: dict[str, np.ndarray], path: Path, name: str,
            shape: tuple[int | None, ...]) -> np.ndarray:
    """arrays[name] with the given shape (None = any size); ConfigError naming it otherwise."""
    if name not in arrays:
        raise ConfigError(f"{path}: missing field '{name}'")
    value = arrays[name]
    if value.ndim != len(shape) or any(s is not None and s != n
                                       for s, n in zip(shape, value.shape, strict=True)):
        raise ConfigError(f"{path}: field '{name}' has shape {value.shape}, expected "
                          f"{tuple('*' if s is None else s for s in shape)}")
    return value
