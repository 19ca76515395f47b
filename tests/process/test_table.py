"""``mpcgps table`` end to end: the smoke grid of two cells, locally and on a Ray cluster.

Every cell is a real training run (vehicle processes over MAVLink) and real test flights
(vehicle + deploy processes). The Ray cluster is a head and one worker node on this machine,
one CPU each, started and stopped by the test. The table does not depend on where it ran or
on being killed halfway: a driver killed with SIGKILL at a random moment leaves no process
behind, and the same command then completes the grid (there: the full method's cell) with the
uninterrupted run's figures.
"""

from __future__ import annotations

import csv
import json
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.reportpage import page_rows

GRID = ["--smoke", "--tasks", "cylinder", "--model-errors", "none",
        "--variants", "offline,mpc-surrogate", "--cpus-per-cell", "1"]
"""Two smoke cells: a baseline and the full method."""
FIGURES = ("task", "model_error", "variant", "seed", "training_crashes", "training_rollouts",
           "duration_mean_s", "duration_std_s", "ground")
"""What must not depend on the backend or on a kill: everything but wall times."""


ONE_CELL = ("--variants", "mpc-surrogate")
"""The kill tests' grid: the full method's cell alone (a later --variants overrides GRID's)."""


def table_command(out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "flightstack.cli", "table", *GRID, "--out", str(out), *extra]


def table(out: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run(table_command(out, *extra), capture_output=True, text=True,
                          timeout=600)


def figures(out: Path) -> list[dict]:
    with open(out / "table.csv") as f:
        return [{k: row[k] for k in FIGURES} for row in csv.DictReader(f)]


def leftovers(out: Path) -> list[str]:
    """Processes whose command line names the table's folder (vehicles, deploys, workers)."""
    found = subprocess.run(["pgrep", "-af", str(out)], capture_output=True, text=True)
    return [line for line in found.stdout.splitlines() if "pgrep" not in line]


def kill_at_random_then_resume(out: Path, extra: tuple[str, ...], within_s: float) -> str:
    """Start the table, SIGKILL it at a random moment, check nothing survives it, rerun."""
    driver = subprocess.Popen(table_command(out, *extra), stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    time.sleep(random.uniform(0.2, 1.0) * within_s)
    driver.send_signal(signal.SIGKILL)
    driver.wait()
    deadline = time.monotonic() + 15.0
    while leftovers(out) and time.monotonic() < deadline:
        time.sleep(0.5)
    assert leftovers(out) == []
    result = table(out, *extra)
    assert result.returncode == 0, result.stderr[-3000:]
    return result.stderr


@pytest.fixture(scope="module")
def local_table(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("local") / "table"
    result = table(out)
    assert result.returncode == 0, result.stderr[-3000:]
    return out


def test_the_smoke_grid_trains_flies_and_writes_the_table(local_table):
    rows = figures(local_table)
    assert [(r["variant"], r["seed"]) for r in rows] == [("offline", "0"), ("mpc-surrogate", "0")]
    for row in rows:
        assert int(row["training_rollouts"]) == 4  # smoke: 2 iterations x 2 conditions x 1
        assert 0.0 < float(row["duration_mean_s"]) <= 4.0
    md = (local_table / "table.md").read_text()
    assert "| test flight s, paper | 56.9 ± 27.3 | 53.4 ± 22.5 |" in md
    saved = json.loads((local_table / "table.json").read_text())
    for cell in saved["cells"]:
        folder = local_table / cell["folder"]
        assert (folder / "run" / "policy.onnx").is_file()
        assert len(list((folder / "evaluation").glob("flight_??.json"))) == 2
        assert cell["result"]["commands"][0].startswith("mpcgps train --resume cells/")
        assert (folder / "evaluation" / "report.html").is_file()
    rows, _ = page_rows(local_table / "report.html")
    assert [(r["variant"], r["duration_text"], r["paper_duration_text"], r["ratio_text"])
            for r in rows] == [(g["variant"], g["duration_text"], g["paper_duration_text"],
                                g["ratio_text"]) for g in saved["groups"]]
    assert [r["variant"] for r in rows] == ["offline", "mpc-surrogate"]
    # Rerun: nothing is recomputed.
    stamps = {p: p.stat().st_mtime_ns for p in local_table.glob("cells/*/cell.json")}
    again = table(local_table)
    assert again.returncode == 0 and "(done before)" in again.stderr
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps


def full_method_rows(out: Path) -> list[dict]:
    return [row for row in figures(out) if row["variant"] == "mpc-surrogate"]


def test_a_table_killed_at_a_random_moment_completes_with_the_same_figures(local_table,
                                                                           tmp_path):
    out = tmp_path / "table"
    kill_at_random_then_resume(out, ONE_CELL, within_s=25.0)
    assert figures(out) == full_method_rows(local_table)
    for metrics in out.glob("cells/*/run/metrics.jsonl"):
        assert [json.loads(line)["iteration"] for line in metrics.read_text().splitlines()] \
               == [1, 2]


RAY_TIMEOUT_S = 900
"""A hang's limit for a test that starts a Ray cluster beside a table: two smoke cells on one
CPU each, and Ray's own start, take several minutes on a loaded 2-core machine."""


@pytest.mark.timeout(RAY_TIMEOUT_S)
@pytest.mark.slow
def test_the_ray_backend_gives_the_local_table(local_table, ray_cluster, tmp_path):
    out = tmp_path / "table"
    result = table(out, "--backend", "ray", "--address", ray_cluster)
    assert result.returncode == 0, result.stderr[-3000:]
    assert figures(out) == figures(local_table)
    for folder in out.glob("cells/*"):  # came back to the driver, rollout tlogs left behind
        assert (folder / "run" / "policy.onnx").is_file() and (folder / "cell.json").is_file()
        assert not list(folder.glob("run/iter_*/rollouts/*.tlog"))


@pytest.mark.timeout(RAY_TIMEOUT_S)
@pytest.mark.slow
def test_a_ray_driver_killed_midway_completes_the_grid_on_rerun(local_table, ray_cluster,
                                                                tmp_path):
    out = tmp_path / "table"
    kill_at_random_then_resume(out, (*ONE_CELL, "--backend", "ray", "--address", ray_cluster),
                               within_s=25.0)
    assert figures(out) == full_method_rows(local_table)


@pytest.mark.slow
def test_the_model_free_row_trains_ppo_counts_its_crashes_and_flies_it(tmp_path):
    out = tmp_path / "table"
    result = table(out, "--variants", "ppo")
    assert result.returncode == 0, result.stderr[-3000:]
    cell = json.loads((out / "cells" / "cylinder__none__ppo__s0" / "cell.json").read_text())
    assert cell["training_env_steps"] == 1024  # smoke: one PPO update of 8 x 128 steps
    # An untrained PPO policy crashes in training: the paper's case for guided policy search.
    assert 0 < cell["training_crashes"] <= cell["training_rollouts"]
    assert len(cell["durations_s"]) == 2 and cell["worlds"]
    assert cell["commands"][0].startswith("mpcgps rl train --algo ppo --world cylinder")
    md = (out / "table.md").read_text()
    assert "no model error: (model-free) PPO" in md and "| training crashes, paper | N/A |" in md
    assert "| training rollouts (steps, wall), ours | " in md and "1,024 steps" in md
