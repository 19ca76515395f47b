"""Run folder files (training/runfolder.py): atomic, named, and corrupt ones named."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flightstack.core.errors import ConfigError
from training.config import TrainConfig
from training.runfolder import RunFolder, load_checkpoint, require, save_checkpoint


def test_create_names_the_run_and_reopens_its_config(tmp_path):
    run = RunFolder.create(TrainConfig(seed=3), tmp_path)
    assert run.path.name.startswith("cylinder__none__mpc-surrogate__3__")
    assert RunFolder.open(run.path).config == TrainConfig(seed=3)
    second = RunFolder.create(TrainConfig(seed=3), tmp_path)
    assert second.path != run.path
    with pytest.raises(ConfigError, match="not a run folder"):
        RunFolder.open(tmp_path)


def test_last_complete_iteration_needs_the_checkpoint(tmp_path):
    run = RunFolder.create(TrainConfig(), tmp_path)
    assert run.last_complete_iteration() == 0
    save_checkpoint(run.checkpoint_path(1), {"a": np.zeros(2)}, {})
    run.rollout_path(2, 0, 0).parent.mkdir(parents=True)  # iteration 2 started, not done
    assert run.last_complete_iteration() == 1
    run.clear_iteration(2)
    assert not run.iteration_dir(2).exists()


def test_metrics_are_rewritten_whole(tmp_path):
    run = RunFolder.create(TrainConfig(), tmp_path)
    run.write_metrics([{"iteration": 1}, {"iteration": 2}])
    run.write_metrics([{"iteration": 1}])
    lines = (run.path / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(line) for line in lines] == [{"iteration": 1}]
    assert not list(run.path.glob(".*.tmp"))


def test_checkpoint_round_trip(tmp_path):
    path = tmp_path / "c.npz"
    save_checkpoint(path, {"x": np.arange(3.0)}, {"iteration": 2})
    arrays, meta = load_checkpoint(path)
    assert meta == {"iteration": 2} and np.array_equal(arrays["x"], [0.0, 1.0, 2.0])


def test_corrupt_checkpoints_are_named_with_the_field(tmp_path):
    path = tmp_path / "c.npz"
    path.write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(ConfigError, match="c.npz: corrupt checkpoint"):
        load_checkpoint(path)
    np.savez(path, x=np.zeros(2))
    with pytest.raises(ConfigError, match="field 'format'"):
        load_checkpoint(path)
    save_checkpoint(path, {"x": np.array([1.0, np.nan])}, {})
    with pytest.raises(ConfigError, match="field 'x' has non-finite values"):
        load_checkpoint(path)
    save_checkpoint(path, {"x": np.zeros((2, 3))}, {})
    arrays, _ = load_checkpoint(path)
    with pytest.raises(ConfigError, match="field 'x' has shape \\(2, 3\\), expected \\(2, 4\\)"):
        require(arrays, path, "x", (2, 4))
    with pytest.raises(ConfigError, match="missing field 'y'"):
        require(arrays, path, "y", (2,))
    with pytest.raises(ConfigError, match="no such checkpoint"):
        load_checkpoint(tmp_path / "none.npz")
