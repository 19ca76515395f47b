"""``mpcgps train`` end to end on real vehicle processes (python -m training).

The smoke config trains and exports; a trainer killed with SIGKILL takes its workers and
vehicles with it, and ``--resume`` finishes the run with every iteration's rollouts and
metrics exactly once.
"""

from __future__ import annotations

import json
import pickle
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest

from flightstack.core.policyfile import check_policy, check_policy_model
from tests.process.training_harness import fresh_instances, small_config, vehicle_pids
from tests.reportpage import page_rows


def train(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "training", *args], capture_output=True,
                          text=True, timeout=timeout)


def only_run(runs: Path) -> Path:
    (run,) = list(runs.iterdir())
    return run


def test_smoke_config_trains_and_exports(tmp_path):
    first = fresh_instances(2)
    config = small_config(tmp_path, first)
    result = train(str(config), "--runs", str(tmp_path / "runs"), "--workers", "2")
    assert result.returncode == 0, result.stderr[-3000:]
    run = only_run(tmp_path / "runs")
    metrics = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert [m["iteration"] for m in metrics] == [1, 2]
    for m in metrics:
        assert m["rollouts"] == 6 and m["crashes"] == 0
        assert set(m["wall_s"]) >= {"offline", "rollouts", "sgd", "fit", "duals", "total"}
    for k in (1, 2):
        rollouts = sorted((run / f"iter_{k:02d}" / "rollouts").glob("*.npz"))
        assert len(rollouts) == 6
        assert all(r.with_suffix(".tlog").stat().st_size > 0 for r in rollouts)
    meta = check_policy_model(run / "policy.onnx")
    assert meta["task"] == "cylinder" and meta["iterations"] == 2
    session = ort.InferenceSession(str(run / "policy.onnx"))
    o = np.zeros((3, 40), np.float32)
    o[:, :30] = 5.0
    o[:, 30] = 1.5
    o[:, 33] = 1.0
    u = session.run(None, {"observation": o})[0]
    assert u.shape == (3, 4) and np.all((u >= 100) & (u <= 1100))
    assert np.all(np.abs(u - 794) < 100)  # near hover for a level flight in free space
    for png in ("progress.png", "rollouts.png", "policy_flights.png"):
        assert (run / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "training crashes: 0 in 12 rollouts" in result.stdout
    assert all(not vehicle_pids(i) for i in (first, first + 1))
    assert f"report: {run / 'report.html'}" in result.stdout
    rows, scenes = page_rows(run / "report.html")
    assert [(int(r["iteration"]), int(r["rollouts"]), int(r["crashes"])) for r in rows] == \
        [(m["iteration"], m["rollouts"], m["crashes"]) for m in metrics]
    assert [float(r["task_cost_mean"]) for r in rows] == pytest.approx(
        [m["task_cost_mean"] for m in metrics], abs=0.051)
    assert scenes == ["iter_01: 6 rollouts", "iter_02: 6 rollouts"]


@pytest.mark.slow
def test_the_same_config_and_seed_give_the_same_policy_file(tmp_path):
    # Each episode's sensor noise is seeded by the trainer (SIM_SEED before the reset), so
    # which worker flies it, and what that vehicle flew before, does not matter.
    first = fresh_instances(2)
    config = small_config(tmp_path, first, iterations=1, conditions=2, samples=2, steps=30,
                          evaluate_steps=30)
    files = []
    for name in ("a", "b"):
        result = train(str(config), "--runs", str(tmp_path / name), "--workers", "2")
        assert result.returncode == 0, result.stderr[-3000:]
        files.append((only_run(tmp_path / name) / "policy.onnx").read_bytes())
    assert files[0] == files[1]
    other = small_config(tmp_path, first, iterations=1, conditions=2, samples=2, steps=30,
                         evaluate_steps=30, seed=1)
    result = train(str(other), "--runs", str(tmp_path / "c"), "--workers", "2")
    assert result.returncode == 0, result.stderr[-3000:]
    assert (only_run(tmp_path / "c") / "policy.onnx").read_bytes() != files[0]


@pytest.mark.slow  # the layout is covered by unit tests; this is the whole run with it
def test_the_range_observation_trains_end_to_end_into_a_41_input_policy(tmp_path):
    first = fresh_instances(2)
    config = small_config(tmp_path, first, iterations=2, conditions=2, samples=2, steps=30,
                          evaluate_steps=30, observation="paper+range")
    result = train(str(config), "--runs", str(tmp_path / "runs"), "--workers", "2")
    assert result.returncode == 0, result.stderr[-3000:]
    run = only_run(tmp_path / "runs")
    _, layout = check_policy(run / "policy.onnx")
    assert layout.name == "paper+range" and layout.size == 41
    arrays = np.load(run / "iter_02" / "checkpoint.npz")
    assert arrays["net/body.0.weight"].shape[1] == 41
    assert arrays["c0/pool_o"].shape[-1] == 41


@pytest.mark.slow
def test_sigkill_then_resume_loses_and_duplicates_nothing(tmp_path):
    first = fresh_instances(2)
    config = small_config(tmp_path, first, iterations=3, conditions=2, steps=40,
                          evaluate_steps=40)
    proc = subprocess.Popen([sys.executable, "-m", "training", str(config), "--runs",
                             str(tmp_path / "runs"), "--workers", "2"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline:
            runs = list((tmp_path / "runs").glob("*"))
            if runs and list((runs[0] / "iter_02" / "rollouts").glob("*.npz")):
                break
            assert proc.poll() is None, "the trainer exited before iteration 2"
            time.sleep(0.05)
        else:
            raise AssertionError("iteration 2 never started")
        run = runs[0]
        first_checkpoint = (run / "iter_01" / "checkpoint.npz").read_bytes()
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    deadline = time.monotonic() + 20
    while any(vehicle_pids(i) for i in (first, first + 1)) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not any(vehicle_pids(i) for i in (first, first + 1)), "vehicles outlived the trainer"
    assert not (run / "iter_02" / "checkpoint.npz").exists()

    result = train("--resume", str(run), "--workers", "2")
    assert result.returncode == 0, result.stderr[-3000:]
    assert "resuming" in result.stderr and "after iteration 1" in result.stderr
    metrics = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert [m["iteration"] for m in metrics] == [1, 2, 3]
    assert (run / "iter_01" / "checkpoint.npz").read_bytes() == first_checkpoint
    for k in (1, 2, 3):
        names = sorted(p.name for p in (run / f"iter_{k:02d}" / "rollouts").glob("*.npz"))
        assert names == ["c00_s0.npz", "c00_s1.npz", "c17_s0.npz", "c17_s1.npz"]
        assert not list((run / f"iter_{k:02d}").rglob("*.tmp"))
    check_policy_model(run / "policy.onnx")


def test_bad_config_and_run_folder_exit_2_naming_the_problem(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("samplez = 3\n")
    result = train(str(bad), "--runs", str(tmp_path / "runs"))
    assert result.returncode == 2 and "bad.toml: unknown key 'samplez'" in result.stderr
    result = train("--resume", str(tmp_path))
    assert result.returncode == 2 and "not a run folder" in result.stderr


def test_training_flies_while_the_px4_ports_of_its_instances_are_taken(tmp_path):
    first = fresh_instances(2)
    taken = []
    for port in (14540 + first + 1, 14580 + first + 1, 18570 + first + 1):  # a PX4 + MAVSDK
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", port))
        taken.append(sock)
    try:
        result = train(str(small_config(tmp_path, first)), "--runs", str(tmp_path / "runs"),
                       "--workers", "2")
    finally:
        for sock in taken:
            sock.close()
    assert result.returncode == 0, result.stderr[-2000:]
    run = next((tmp_path / "runs").iterdir())
    assert (run / "policy.onnx").is_file()
    assert all(list((it / "rollouts").glob("*.npz")) for it in run.glob("iter_*"))


@pytest.mark.slow
@pytest.mark.parametrize("variant", ["offline", "mpc-true-cost"])
def test_the_other_variants_train_with_the_policy_terms(tmp_path, variant):
    """Table 1's other rollout controllers: iteration 2 plans and flies with −ν log π̂ − uᵀλ."""
    first = fresh_instances(2)
    config = small_config(tmp_path, first, variant=variant, conditions=2, steps=40,
                          evaluate_steps=40)
    result = train(str(config), "--runs", str(tmp_path / "runs"), "--workers", "2")
    assert result.returncode == 0, result.stderr[-3000:]
    run = only_run(tmp_path / "runs")
    assert run.name.startswith(f"cylinder__none__{variant}__0__")
    metrics = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert [m["rollouts"] for m in metrics] == [4, 4]
    assert metrics[1]["kl_linearized_mean"] > 0.0
    with open(run / "iter_02" / "plans" / "c00.pkl", "rb") as f:
        plan = pickle.load(f)
    assert plan.policy is not None and np.all(plan.policy.nu > 0)
    check_policy_model(run / "policy.onnx")
