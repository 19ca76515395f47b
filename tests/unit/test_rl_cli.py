"""``mpcgps rl train``'s bad input: a one-line error and exit 2 before anything trains, and a
folder holding another run refused (training/rl/config.py, training/rl/cli.py)."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("stable_baselines3")

from training.rl.cli import main  # noqa: E402
from training.rl.config import CONFIG_FILE, RlConfig  # noqa: E402


@pytest.mark.parametrize("args, words", [
    (["--seed", "1000"], "outside the training range"),
    (["--algo", "sac", "--backend", "rllib"], "not available with --backend rllib"),
    (["--steps", "0"], "steps must be an integer >= 1"),
    (["--envs", "0"], "envs must be an integer >= 1"),
    (["--param", "no_such_keyword=3"], "--param"),
])
def test_bad_options_are_one_line_errors_and_exit_2(tmp_path, capsys, args, words):
    out = tmp_path / "run"
    assert main(["train", "--steps", "64", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("mpcgps rl train: ") and words in err and "\n" not in err
    assert not (out / "policy.onnx").exists() and not (out / CONFIG_FILE).exists()


def test_a_folder_of_another_run_is_refused_naming_what_differs(tmp_path, capsys):
    out = tmp_path / "run"
    RlConfig(out=out, seed=3, steps=64).write_record()
    assert main(["train", "--steps", "128", "--seed", "4", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "seed=3" in err and "not 4" in err
    assert json.loads((out / CONFIG_FILE).read_text())["seed"] == 3  # nothing overwritten
