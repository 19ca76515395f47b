"""Shared pieces of the training process tests: small configs, pgrep."""

from __future__ import annotations

import os
import random
import subprocess
from pathlib import Path

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def fresh_instances(count: int) -> int:
    """The first of ``count`` instance numbers (system ids 1 + i) that no running vehicle uses:
    the tests find their vehicles' pids by instance. Each pytest-xdist worker draws from its
    own part of 100-249, so that tests running at once never pick the same instance."""
    low, high = _worker_instances()
    rng = random.Random()
    while True:
        first = rng.randrange(low, high - count)
        if not any(vehicle_pids(i) for i in range(first, first + count)):
            return first


def _worker_instances() -> tuple[int, int]:
    """This test process's part [low, high) of the instances 100-249: all of it without
    pytest-xdist, else one part per worker (PYTEST_XDIST_WORKER gw<k> of
    PYTEST_XDIST_WORKER_COUNT)."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    span = 150 // workers
    low = 100 + int(worker.removeprefix("gw")) * span
    return low, low + span


def vehicle_pids(instance: int) -> list[int]:
    """Pids of running vehicle processes of a PX4 instance."""
    out = subprocess.run(["pgrep", "-f", f"flightstack --instance {instance} "],
                         capture_output=True, text=True)
    return [int(p) for p in out.stdout.split()]


def small_config(tmp_path: Path, first_instance: int, **overrides) -> Path:
    """configs/smoke.toml with overrides (top-level keys) written to tmp_path."""
    lines = [f"first_instance = {first_instance}"]
    lines += [f"{k} = {v!r}" for k, v in overrides.items()]
    text = (CONFIGS / "smoke.toml").read_text()
    kept = [line for line in text.splitlines()
            if line.split("=")[0].strip() not in overrides]
    head, _, tail = "\n".join(kept).partition("[policy]")
    path = tmp_path / "config.toml"
    path.write_text(head + "\n".join(lines) + "\n\n[policy]" + tail + "\n")
    return path
