"""The training config (training/config.py): presets, round trip, errors naming the field."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from flightstack.core.errors import ConfigError
from groundstation.conditions import conditions
from training.config import (
    TrainConfig,
    config_from_toml,
    load_config,
    to_toml,
    training_scenario,
)
from training.demo import demo_config

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def trained(config: TrainConfig) -> tuple[int, ...]:
    """The conditions a run of config trains on, of its task's."""
    return config.condition_indices(len(conditions(training_scenario(config).task)))


def test_presets_have_the_papers_settings():
    cylinder = load_config(CONFIGS / "cylinder.toml")
    hallway = load_config(CONFIGS / "hallway.toml")
    assert (len(trained(cylinder)), cylinder.samples, cylinder.steps,
            cylinder.iterations) == (18, 4, 150, 5)
    assert (len(trained(hallway)), hallway.samples, hallway.steps,
            hallway.iterations) == (6, 4, 150, 5)
    assert cylinder.policy.hidden == (40, 40)
    assert (cylinder.policy.batches, cylinder.policy.batch_size) == (20000, 50)
    assert cylinder.variant == "mpc-surrogate"
    smoke = load_config(CONFIGS / "smoke.toml")
    assert trained(smoke) == (0, 8, 17)



def flat(config: TrainConfig) -> dict:
    """Every value of a config by its key, a table's as ``table.key``."""
    out = {}
    for key, value in dataclasses.asdict(config).items():
        if isinstance(value, dict):
            out.update({f"{key}.{inner}": v for inner, v in value.items()})
        else:
            out[key] = value
    return out


def test_the_demo_trains_with_cylinder_robust_at_a_reduced_size_only():
    demo, design = demo_config(), load_config(CONFIGS / "cylinder-robust.toml")
    ours, theirs = flat(demo), flat(design)
    differ = {key for key in theirs if ours[key] != theirs[key]}
    size = {"conditions", "samples", "steps", "iterations", "policy.batches"}
    assert differ <= size, {key: (ours[key], theirs[key]) for key in differ - size}
    assert demo.d_safe_m == design.d_safe_m == 1.0
    # What the README says it runs: 6 conditions, 2 rollouts each, 3 iterations.
    assert (len(trained(demo)), demo.samples, demo.iterations) == (6, 2, 3)

def test_to_toml_round_trips():
    config = load_config(CONFIGS / "smoke.toml")
    assert config_from_toml(to_toml(config)) == config
    assert config_from_toml(to_toml(TrainConfig())) == TrainConfig()


@pytest.mark.parametrize("text, message", [
    ("iterationz = 3", "unknown key 'iterationz'"),
    ("[policy]\nbatchez = 3", "unknown key 'batchez' in \\[policy\\]"),
    ("[gmm]\nx = 1", "unknown key 'gmm'"),
    ("variant = 'mpc'", "variant: must be one of offline, mpc-true-cost, mpc-surrogate"),
    ("model_error = 'wind'", "model_error: must be one of"),
    ("samples = 0", "samples: must be > 0"),
    ("samples = 2.5", "samples: expected an integer"),
    ("[policy]\nlearning_rate = -1.0", "\\[policy\\] learning_rate: must be > 0"),
    ("[policy]\nhidden = []", "hidden: expected a non-empty array"),
    ("[mpc]\nnoise_scale = nan", "noise_scale: must be finite"),
    ("steps = 10\n[mpc]\nhorizon = 20", "horizon \\(20\\) exceeds steps \\(10\\)"),
    ("policy = 3", "\\[policy\\] must be a table"),
    ("task = ", "not valid TOML"),
])
def test_errors_name_the_file_and_field(text, message):
    with pytest.raises(ConfigError, match=message):
        config_from_toml(text, "my.toml")


@pytest.mark.parametrize("text, message", [
    ("[policy]\nbatchez = 3", "unknown key 'batchez' in [policy]; did you mean 'batches'?"),
    ("iterationz = 3", "unknown key 'iterationz'; did you mean 'iterations'?"),
    ("[polcy]\nbatches = 3", "unknown key 'polcy'; did you mean 'policy'?"),
    ("[start]\nspeed_m_s = [1.0]", "unknown key 'speed_m_s' in [start]; did you mean "
                                    "'speeds_m_s'?"),
    ("[gmm]\nx = 1", "unknown key 'gmm'"),  # nothing close: no guess
])
def test_an_unknown_key_names_the_near_match(text, message):
    with pytest.raises(ConfigError) as error:
        config_from_toml(text, "my.toml")
    assert str(error.value) == f"my.toml: {message}"


def test_missing_file_is_named(tmp_path):
    with pytest.raises(ConfigError, match="nope.toml: cannot read"):
        load_config(tmp_path / "nope.toml")


def test_fewer_conditions_are_spread_over_the_set():
    assert trained(config_from_toml("conditions = 2")) == (0, 17)
    assert trained(config_from_toml("task = 'hallway'\nconditions = 0")) == tuple(
        range(6))


def test_the_cost_table_sets_the_task_costs_weights():
    config = config_from_toml("[cost]\nw_vertical_velocity = 2e4\n")
    assert config.cost.w_vertical_velocity == 2e4 and config.cost.w_velocity == 1e3
    assert config_from_toml(to_toml(config)) == config
    with pytest.raises(ConfigError, match="w_control"):
        config_from_toml("[cost]\nw_control = -1.0\n")


def test_the_input_std_floor_takes_one_number_per_sensor():
    config = config_from_toml("[policy]\ninput_std_floor = [1.0, 0.5, 0.05, 0.5]\n")
    assert config.policy.input_std_floor == (1.0, 0.5, 0.05, 0.5)
    with pytest.raises(ConfigError, match="input_std_floor must be"):
        config_from_toml("[policy]\ninput_std_floor = [1.0]\n")


def test_a_boolean_key_takes_true_or_false_and_round_trips():
    config = config_from_toml("[policy]\ntargets_at_observed_velocity = true\n")
    assert config.policy.targets_at_observed_velocity is True
    assert config_from_toml(to_toml(config)) == config
    with pytest.raises(ConfigError, match="expected true or false"):
        config_from_toml("[policy]\ntargets_at_observed_velocity = 1\n")


def test_yaw_copies_is_a_count():
    assert config_from_toml("[policy]\nyaw_copies = 16\n").policy.yaw_copies == 16
    assert config_from_toml("").policy.yaw_copies == 0
    with pytest.raises(ConfigError, match="yaw_copies"):
        config_from_toml("[policy]\nyaw_copies = -1\n")
    with pytest.raises(ConfigError, match="yaw_copies"):
        config_from_toml("[policy]\nyaw_copies = 1.5\n")


def test_d_safe_sets_the_training_hinge_and_zero_keeps_the_worlds(tmp_path):
    from training.gps import Trainer
    from training.runfolder import RunFolder

    def hinge_d_safe(text):
        config = config_from_toml(text)
        trainer = Trainer(config, RunFolder(tmp_path, config))
        return {cost.targets.d_safe_m for cost in trainer.task_costs}

    assert hinge_d_safe("d_safe_m = 1.0") == {1.0}
    assert hinge_d_safe("") == {0.7}, "the cylinder world's task.d_safe_m"
    assert config_from_toml(to_toml(config_from_toml("d_safe_m = 1.0"))).d_safe_m == 1.0
    with pytest.raises(ConfigError, match="d_safe_m: must be >= 0"):
        config_from_toml("d_safe_m = -0.1")
