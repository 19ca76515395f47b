"""The README, followed as a user would: its first command (`mpcgps demo`, with PX4's and
QGroundControl's ports, the payload link's too, held by others) and its "A first hour" lines, in
order, as written, each checked for what its comment claims. In one file, so that the two never
run at once: the walkthrough's `mpcgps sitl` binds PX4's ports, which the demo's test holds."""

import contextlib
import json
import re
import shlex
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from flightstack.cli import main
from flightstack.core import ports
from flightstack.core.policyfile import check_policy_model

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_demo_trains_exports_and_deploys_beside_px4_and_qgc_holding_the_default_ports(
        tmp_path, capsys):
    held = []
    # As a PX4 SITL, a mavsdk_server and QGroundControl would, if they are free.
    for port in (ports.api_peer_port(0), ports.api_port(0), ports.gcs_port(0), ports.GCS_PEER_PORT,
                 ports.payload_port(0), ports.payload_peer_port(0)):
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        with contextlib.suppress(OSError):
            sock.bind(("127.0.0.1", port))
        held.append(sock)
    try:
        assert main(["demo", "--out", str(tmp_path), "--flights", "2", "--max-duration", "10",
                     "--workers", "2"]) == 0
    finally:
        for sock in held:
            sock.close()
    (run,) = list(tmp_path.iterdir())
    check_policy_model(run / "policy.onnx")
    evaluation = json.loads((run / "forest" / "evaluation.json").read_text())
    assert len(evaluation["flights"]) == 2
    assert all(f["duration_s"] > 0 for f in evaluation["flights"])
    assert len(list((run / "forest").glob("*.png"))) == 2
    out = capsys.readouterr().out
    assert "duration s, mean ± std [95 % interval]" in out and "run folder" in out
    assert f"report: {run / 'report.html'}" in out
    assert 'href="forest/report.html"' in (run / "report.html").read_text()
    assert (run / "forest" / "report.html").is_file()


def test_unknown_command_is_an_error(capsys):
    assert main(["fly-to-the-moon"]) == 2
    assert "unknown command" in capsys.readouterr().err


def test_version_names_the_installed_package(capsys):
    assert main(["--version"]) == 0
    out = capsys.readouterr().out.strip()
    assert out.startswith("mpcgps ") and out.split()[1][0].isdigit()


README = ROOT / "README.md"
STEP_TIMEOUT_S = 1500.0
"""Wall-time limit of one README line (the paper-size training run is the longest)."""


def readme_lines() -> list[str]:
    """The commands of the README's "A first hour" block, in order, comments stripped."""
    text = README.read_text()
    block = text[text.index("## A first hour"):]
    block = block[block.index("```bash\n") + 8:]
    block = block[:block.index("```")]
    return [line.split("  #")[0].strip() for line in block.splitlines() if line.strip()]


def mpcgps(line: str, cwd: Path, run: Path | None) -> list[str]:
    """The README line as this Python's ``mpcgps``, runs/<run> replaced by the run folder."""
    words = shlex.split(line.replace("runs/<run>", str(run)) if run else line)
    assert words[0] == "mpcgps", line
    return [sys.executable, "-m", "flightstack.cli", *words[1:]]


def check(line: str, result: subprocess.CompletedProcess, cwd: Path) -> None:
    """What the line's comment claims, from its output and files."""
    out = result.stdout + result.stderr
    words = shlex.split(line)
    command = words[1]
    assert result.returncode == 0, f"{line}\n{out[-3000:]}"
    if command == "world":
        world = json.loads((cwd / "forest.json").read_text())
        assert world["format"] == "mpcgps-world/1" and world["seed"] == 100000
    elif command == "deploy":
        first = result.stdout.splitlines()[0]
        assert first.startswith("deploy: max-duration; flew 15.00 s"), first
        assert "after taking off" in first, first
        low, high = map(float, re.search(r"altitude ([0-9.]+)-([0-9.]+) m", first).groups())
        assert high > 1.2 and float(re.search(r"s, ([0-9.]+) m,", first).group(1)) > 5.0
    elif command == "fly":
        assert "crashed=False complete=True" in out and "rollout:" in out
    elif command == "train":
        (run,) = list((cwd / "runs").glob("cylinder__*"))
        config = run / "config.toml"
        text = config.read_text()
        for key in ("conditions = 18", "samples = 4", "steps = 150", "iterations = 5"):
            assert key in text, key  # the paper's size
        check_policy_model(run / "policy.onnx")
    elif command == "rl":
        record = check_policy_model(cwd / "runs" / "ppo" / "policy.onnx")
        assert record["variant"] == "sb3-ppo" and record["iterations"] >= 20000  # whole rollouts
    elif command == "evaluate":
        summary = json.loads((cwd / "runs" / "evaluation" / "evaluation.json").read_text())
        assert len(summary["flights"]) == 4 and summary["worlds"]["split"] == "test"
        assert {f["world"] for f in summary["flights"]} == {"forest"}  # the policy's test world
        assert (cwd / "runs" / "evaluation" / "report.html").is_file() and "report: " in out
    elif command == "robustness":
        summary = json.loads((cwd / "runs" / "robustness" / "robustness.json").read_text())
        assert {f["speed_m_s"] for f in summary["flights"]} == {0.0, 1.5}
        assert {f["heading_deg"] for f in summary["flights"]} == {0.0}
        assert "all starts" in result.stdout
    elif command == "report":
        (run,) = list((cwd / "runs").glob("cylinder__*"))
        page = (run / "report.html").read_text()
        assert result.stdout.strip() == f"report: {run.relative_to(cwd) / 'report.html'}"
        assert "KL(p || pi)" in page and page.count("rollouts</option>") == 5  # 5 iterations
    elif command == "table":
        assert (cwd / "runs" / "table-smoke" / "table.md").is_file()
    elif command == "bench":
        assert "rows in" in result.stdout and "JSON:" in result.stdout
    elif command == "results":
        assert "every block is what its files render" in result.stdout
    else:
        raise AssertionError(f"no check for the README's line {line!r}")


@pytest.mark.slow
def test_the_readmes_first_hour_runs_line_by_line_and_does_what_each_line_says(tmp_path):
    for name in ("configs", "tests"):  # the clone's files the lines name, by relative path
        (tmp_path / name).symlink_to(ROOT / name)
    background: list[subprocess.Popen] = []
    run = None
    try:
        for line in readme_lines():
            if line == "kill %1":
                vehicle = background.pop(0)
                vehicle.send_signal(signal.SIGINT)
                assert vehicle.wait(30) is not None
                continue
            if line.endswith("&"):
                background.append(subprocess.Popen(mpcgps(line[:-1], tmp_path, run),
                                                   cwd=tmp_path, stdout=subprocess.DEVNULL,
                                                   stderr=subprocess.DEVNULL))
                continue
            result = subprocess.run(mpcgps(line, tmp_path, run), cwd=tmp_path,
                                    capture_output=True, text=True, timeout=STEP_TIMEOUT_S)
            check(line, result, tmp_path)
            if shlex.split(line)[1] == "train":
                (run,) = [p.relative_to(tmp_path) for p in (tmp_path / "runs").glob("cylinder__*")]
    finally:
        for process in background:
            process.kill()
            process.wait()
