"""Flights over signed links (issue I): the ground station, the trainer's workers, deploy and
evaluate take the vehicle's MAVLink 2 signing key and fly as they do unsigned."""

from __future__ import annotations

import json
from pathlib import Path

from flightstack.cli import main
from groundstation.rollout import Rollout
from tests.process.test_workers import STEPS, pool_setup
from training.config import training_scenario
from training.workers import WorkerPool

POLICY = Path(__file__).resolve().parents[1] / "data" / "policy_cylinder.onnx"


def key_file(tmp_path) -> Path:
    path = tmp_path / "signing.key"
    path.write_text(bytes(range(7, 39)).hex())
    return path


def test_fly_signs_its_commands_and_flies(tmp_path, capsys):
    code = main(["fly", "--spawn", "--condition", "9", "--steps", "40", "--out",
                 str(tmp_path), "--signing-key", str(key_file(tmp_path))])
    assert code == 0, capsys.readouterr()
    (rollout_path,) = tmp_path.glob("*.npz")
    assert Rollout.load(rollout_path).steps == 40


def test_evaluate_flies_deploy_on_a_signed_vehicle(tmp_path):
    out = tmp_path / "evaluation"
    code = main(["evaluate", "--policy", str(POLICY), "--world", "forest", "--flights", "1",
                 "--max-duration", "3", "--out", str(out), "--signing-key",
                 str(key_file(tmp_path))])
    assert code == 0
    flights = json.loads((out / "evaluation.json").read_text())["flights"]
    assert len(flights) == 1 and flights[0]["duration_s"] > 2.0, flights


def test_rollout_workers_fly_signed(tmp_path):
    first, config, (task,), world_path = pool_setup(tmp_path, 1, 1)
    with WorkerPool(config, training_scenario(config), tmp_path / "logs", 1, world_path,
                    key_file(tmp_path)) as pool:
        (result,) = pool.run([task])
    assert result.ok and result.steps == STEPS, result.error
    log = (tmp_path / "logs" / f"vehicle_{first}.log").read_text()
    assert "Signing: refused" not in log
