"""``mpcgps evaluate`` (groundstation/testflights.py) without a vehicle: the worlds' seed
range, the output folder, and the bad input refused before any process starts."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from flightstack.core.errors import ConfigError
from flightstack.core.scenario import resolve_scenario
from flightstack.core.splits import TEST, VALIDATION
from flightstack.server import SitlConfig, SitlServer
from groundstation.evaluatecli import main
from groundstation.robustnesscli import main as robustness_main
from groundstation.testflights import (
    EvaluationConfig,
    clear_earlier,
    flight_world,
    policy_test_world,
)

POLICY = Path(__file__).resolve().parents[1] / "data" / "policy_cylinder.onnx"


def test_the_worlds_come_from_the_test_range_unless_told_otherwise():
    config = EvaluationConfig(POLICY, resolve_scenario(world="forest"), 20)
    assert [flight_world(config, i)[1] for i in (0, 19)] == [TEST.first, TEST.first + 19]
    assert config.seed_range() == {"split": "test", "first_seed": TEST.first,
                                   "last_seed": TEST.first + 19, "generated": True}
    screening = replace(config, scenario=resolve_scenario(world="forest", split="validation"))
    assert flight_world(screening, 3)[1] == VALIDATION.first + 3
    own = replace(config, seed=7)
    assert flight_world(own, 2)[1] == 9 and own.seed_range()["split"] == "training"
    assert "--split" in config.command() and "--seed" in own.command()


def test_a_policys_test_world_is_its_training_tasks():
    assert policy_test_world(POLICY) == "forest"
    assert policy_test_world(POLICY.with_name("policy_hallway.onnx")) == "winding-hallway"


def test_a_new_evaluation_clears_what_an_earlier_one_left_in_its_folder(tmp_path, capsys):
    for name in ("flight_01.json", "flight_02_forest_s3.png", "evaluation.json", "mine.txt"):
        (tmp_path / name).write_text("old")
    (tmp_path / "tlogs" / "flight_02").mkdir(parents=True)
    clear_earlier(tmp_path)
    assert [p.name for p in tmp_path.iterdir()] == ["mine.txt"]  # not an evaluation's file
    assert "replacing the earlier evaluation" in capsys.readouterr().err


def test_a_corrupt_policy_is_refused_with_exit_2_before_flying(tmp_path, capsys):
    bad = tmp_path / "policy.onnx"
    bad.write_bytes(b"not onnx")
    assert main(["--policy", str(bad), "--world", "forest", "--out", str(tmp_path)]) == 2
    assert "policy.onnx" in capsys.readouterr().err
    assert not (tmp_path / "tlogs").exists()


@pytest.mark.parametrize("args", [["--sensor-noise", "20"], ["--sensor-noise", "nan"],
                                  ["--instance", "300"]])
def test_out_of_range_arguments_exit_2_naming_the_flag(tmp_path, args, capsys):
    assert main(["--policy", str(POLICY), "--world", "forest", "--out", str(tmp_path),
                 *args]) == 2
    assert args[0] in capsys.readouterr().err
    assert not (tmp_path / "tlogs").exists()


def test_robustness_refuses_a_bad_policy_and_bad_axes_with_exit_2(tmp_path, capsys):
    bad = tmp_path / "policy.onnx"
    bad.write_bytes(b"not onnx")
    assert robustness_main(["--policy", str(bad), "--out", str(tmp_path)]) == 2
    assert "policy.onnx" in capsys.readouterr().err
    for axis in (["--speeds", "1,x"], ["--altitudes", "0"], ["--headings", "nan"]):
        with pytest.raises(SystemExit) as exit_:
            robustness_main(["--policy", str(bad), *axis])
        assert exit_.value.code == 2


def test_the_vehicle_refuses_a_sensor_noise_out_of_its_parameters_range():
    with pytest.raises(ConfigError, match="SIM_NOISE_SCALE must be in"):
        SitlServer(SitlConfig(noise_scale=20.0, log_dir=None))
