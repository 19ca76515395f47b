"""``mpcgps rl train``: Stable-Baselines3's PPO and SAC, and RLlib's PPO on a two-node Ray
cluster, train on the cylinder environment and write a policy file deploy flies.

The exported graph is checked against the library's own deterministic action (the
environment's Box clip, VecNormalize's statistics, predict, the action's rotor speeds) on
observations over and beyond the Box; a run SIGKILLed by pid continues, restarted with the
same command, from its checkpoint's step count and observation statistics; and
``mpcgps evaluate`` flies the exported policy over MAVLink.
"""

from __future__ import annotations

import json
import pickle
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import onnxruntime
import pytest
import torch

from flightstack.core.layout import OBSERVATION
from flightstack.core.policyfile import INPUT_NAME, OUTPUT_NAME, check_policy_model
from groundstation.evaluatecli import main as evaluate
from groundstation.outcome import ENDINGS
from training.envs.spaces import observation_bounds, rotor_speed_from_action
from training.rl import checkpoints
from training.rl.cli import main as rl
from training.rl.export import parity_observations
from training.rl.sb3 import CLASSES, MODEL, REPLAY, STATISTICS, TALLY

torch.set_num_threads(1)

RUNS = {
    "ppo": ["--algo", "ppo", "--steps", "1024", "--seed", "1", "--checkpoint-every", "512",
            "--param", "n_steps=256", "--param", "batch_size=64"],
    "sac": ["--algo", "sac", "--steps", "300", "--seed", "2", "--no-normalize",
            "--param", "learning_starts=100", "--param", "batch_size=64"],
}
"""Two small runs: PPO with VecNormalize, SAC without."""


def rl_command(*args: str) -> list[str]:
    return [sys.executable, "-m", "flightstack.cli", "rl", "train", *args]


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    folders = {}
    for algo, args in RUNS.items():
        folders[algo] = tmp_path_factory.mktemp(algo) / "run"
        assert rl(["train", *args, "--out", str(folders[algo])]) == 0
    return folders


def onnx_rotor_speeds(path: Path, o: np.ndarray) -> np.ndarray:
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return session.run([OUTPUT_NAME], {INPUT_NAME: o})[0]


@pytest.mark.parametrize("algo", sorted(RUNS))
def test_a_run_writes_a_policy_file_the_contract_accepts(runs, algo):
    folder = runs[algo]
    record = check_policy_model(folder / "policy.onnx")
    steps = int(RUNS[algo][RUNS[algo].index("--steps") + 1])
    assert record["task"] == "cylinder" and record["model_error"] == "none"
    assert record["variant"] == f"sb3-{algo}" and record["iterations"] == steps
    assert record["seed"] == int(RUNS[algo][RUNS[algo].index("--seed") + 1])
    (found, at) = checkpoints.newest(folder)
    assert at == steps and (found / MODEL).is_file()
    assert (found / STATISTICS).is_file() == (algo == "ppo")
    assert (found / REPLAY).is_file() == (algo == "sac")
    tally = json.loads((found / TALLY).read_text())
    # An untrained policy crashes: every episode of 150 steps or fewer, most ended by a crash.
    assert tally["episodes"] >= steps // 150 and 0 < tally["crashes"] <= tally["episodes"]


@pytest.mark.parametrize("algo", sorted(RUNS))
def test_the_graph_is_the_libraries_deterministic_action_in_rotor_speeds(runs, algo):
    folder, _ = checkpoints.newest(runs[algo])
    model = CLASSES[algo].load(folder / MODEL, device="cpu")
    statistics = None
    if (folder / STATISTICS).is_file():
        with open(folder / STATISTICS, "rb") as f:
            statistics = pickle.load(f)
    low, high = observation_bounds(OBSERVATION)
    o = parity_observations(OBSERVATION, 500, seed=7)
    inside = np.clip(o, low, high)
    assert np.any(inside != o)  # some observations lie beyond the Box: the graph clips them
    if statistics is not None:
        inside = statistics.normalize_obs(inside)
    action, _ = model.predict(inside.astype(np.float32), deterministic=True)
    expected = rotor_speed_from_action(action)
    got = onnx_rotor_speeds(runs[algo] / "policy.onnx", o)
    assert np.max(np.abs(got - expected)) < 1e-3
    assert np.ptp(got, axis=0).max() > 1.0  # the observations move the rotors


@pytest.mark.slow
def test_a_sigkilled_run_restarted_continues_from_its_checkpoint(tmp_path):
    out = tmp_path / "run"
    args = ["--algo", "ppo", "--steps", "2048", "--envs", "2", "--seed", "3",
            "--checkpoint-every", "128", "--param", "n_steps=64", "--param", "batch_size=64",
            "--out", str(out), "-v"]
    first = subprocess.Popen(rl_command(*args), stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120.0
    while (checkpoints.newest(out) or (None, 0))[1] < 512:
        assert first.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    first.send_signal(signal.SIGKILL)
    first.wait()
    killed_at = checkpoints.newest(out)[1]
    assert 512 <= killed_at < 2048 and not (out / "policy.onnx").exists()
    with zipfile.ZipFile(checkpoints.newest(out)[0] / MODEL) as z:
        assert json.loads(z.read("data"))["num_timesteps"] == killed_at
    second = subprocess.run(rl_command(*args), capture_output=True, text=True, timeout=180)
    assert second.returncode == 0, second.stderr[-3000:]
    assert f"at {killed_at} steps" in second.stderr and "trained 2048 steps" in second.stdout
    folder, steps = checkpoints.newest(out)
    assert steps == 2048 and check_policy_model(out / "policy.onnx")["iterations"] == 2048
    with open(folder / STATISTICS, "rb") as f:
        # Every step's two observations, the first run's among them: the statistics went on.
        assert pickle.load(f).obs_rms.count >= 2048


def test_evaluate_flies_the_exported_policy_over_mavlink(runs, tmp_path):
    code = evaluate(["--policy", str(runs["ppo"] / "policy.onnx"), "--world", "forest",
                     "--flights", "1", "--max-duration", "2", "--instance", "7",
                     "--out", str(tmp_path)])
    assert code == 0
    (flight,) = json.loads((tmp_path / "evaluation.json").read_text())["flights"]
    assert flight["ending"] in ENDINGS and 0.0 < flight["duration_s"] <= 2.0


RLLIB = ["--backend", "rllib", "--algo", "ppo", "--steps", "400", "--seed", "4",
         "--param", "train_batch_size_per_learner=200", "--param", "minibatch_size=100",
         "--param", "num_epochs=1"]
"""Two RLlib training iterations of 200 steps."""


@pytest.mark.slow
def test_rllib_trains_two_iterations_on_a_two_node_cluster(ray_cluster, tmp_path):
    out = tmp_path / "run"
    result = subprocess.run(rl_command(*RLLIB, "--address", ray_cluster, "--out", str(out)),
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    record = check_policy_model(out / "policy.onnx")
    assert record["variant"] == "rllib-ppo" and record["iterations"] == 400
    assert checkpoints.newest(out)[1] == 400
    got = onnx_rotor_speeds(out / "policy.onnx", parity_observations(OBSERVATION, 50))
    assert got.shape == (50, 4) and np.all((100.0 <= got) & (got <= 1100.0))
