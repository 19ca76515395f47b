"""Shared pieces of the training process tests: small configs, pgrep."""

from __future__ import annotations

import random
import subprocess
from pathlib import Path

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def fresh_instances(count: int) -> int:
    """The first of ``count`` instance numbers (system ids 1 + i) that no running vehicle uses:
    the tests find their vehicles' pids by instance."""
    rng = random.Random()
    while True:
        first = rng.randrange(100, 250 - count)
        if not any(vehicle_pids(i) for i in range(first, first + count)):
            return first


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
