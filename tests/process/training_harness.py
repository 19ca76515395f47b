"""Shared pieces of the training process tests: free PX4 instances, small configs, pgrep."""

from __future__ import annotations

import random
import socket
import subprocess
from pathlib import Path

from training.workers import api_port

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def _udp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_instances(count: int) -> int:
    """First of ``count`` consecutive PX4 instances (100..250) whose three ports are free."""
    rng = random.Random()
    for _ in range(200):
        first = rng.randrange(100, 250 - count)
        ports = [p for i in range(first, first + count)
                 for p in (api_port(i), 14580 + i, 18570 + i)]
        if all(_udp_free(p) for p in ports):
            return first
    raise RuntimeError("no free block of PX4 instances")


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
