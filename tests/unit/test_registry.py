"""The registries (flightstack/core/registry.py) and the Scenario (flightstack/core/scenario.py):
the paper's entries as the paper names them, and a toy world, task and variant registered by
this test alone (tests/toyregistry.py) appearing in every --help, the table's grid and
report, the training config and what evaluation accepts, then gone again."""

from __future__ import annotations

import dataclasses
import pickle

import pytest

from flightstack import cli
from flightstack.core.errors import ConfigError, WorldError
from flightstack.core.params import iris_plus, perturbed
from flightstack.core.registry import (
    MODEL_ERRORS,
    VARIANTS,
    WORLDS,
    Starts,
    VariantSpec,
    WorldSpec,
    default_variant_names,
    gps_variant_names,
    registered,
    task_names,
)
from flightstack.core.scenario import resolve_scenario
from flightstack.core.splits import TEST, TRAINING, VALIDATION
from groundstation.conditions import conditions
from groundstation.testflights import EvaluationConfig, flight_world
from tests.toyregistry import TOY_TASK, TOY_VARIANT, TOY_WORLD, BlendMpc
from training.config import config_from_toml, training_scenario
from training.table import report
from training.table.grid import NOT_IN_PAPER, PAPER, cells

TOYS = (TOY_WORLD, TOY_TASK, TOY_VARIANT)


def test_the_built_in_entries_are_the_papers_in_its_order():
    assert WORLDS.names() == ("cylinder", "hallway", "forest", "winding-hallway", "empty")
    assert task_names() == ("cylinder", "hallway")
    assert [w.name for w in WORLDS if w.seeded] == ["forest", "winding-hallway"]
    assert {t: WORLDS[t].test_world for t in task_names()} == {
        "cylinder": "forest", "hallway": "winding-hallway"}
    assert MODEL_ERRORS.names() == ("none", "mass", "rotor-bias", "perturbed")
    assert VARIANTS.names() == ("offline", "mpc-true-cost", "mpc-surrogate", "ppo")
    assert {k[2] for k in PAPER} == set(default_variant_names()) == set(gps_variant_names())


def test_each_model_error_derives_its_pair_from_the_base_once():
    base = iris_plus()
    pairs = {e.name: e.pair(base) for e in MODEL_ERRORS}
    assert pairs["none"] == (base, base)
    assert pairs["mass"][0].mass_kg == pytest.approx(base.mass_kg + 0.05)
    assert pairs["mass"][1] == base
    assert pairs["rotor-bias"][0].rotor_speed_scale == (1.08, 1.0, 1.0, 1.08)
    assert pairs["perturbed"] == (base, perturbed(base))
    flown = resolve_scenario(world="forest", model_error="rotor-bias")
    assert (flown.true_params, flown.nominal_params) == pairs["rotor-bias"]


def test_a_scenario_resolves_names_once_and_says_which_is_unknown():
    run = training_scenario(config_from_toml('task = "hallway"\nvariant = "offline"\n'))
    assert (run.task.name, run.world.name, run.variant.name, run.split) == (
        "hallway", "hallway", "offline", TRAINING)
    tested = run.tested(0.5, "validation")
    assert (tested.world.name, tested.task, tested.variant, tested.sensor_noise,
            tested.split) == ("winding-hallway", None, None, 0.5, VALIDATION)
    assert resolve_scenario().world.name == "cylinder" and resolve_scenario().split == TEST
    assert pickle.loads(pickle.dumps(run)) == run  # what the trainer hands its workers
    with pytest.raises(WorldError, match="unknown world 'maze': neither a built-in world"):
        resolve_scenario(world="maze")
    with pytest.raises(ConfigError, match="model error must be one of .*got 'wind'"):
        resolve_scenario(model_error="wind")
    with pytest.raises(ConfigError, match="variant must be one of .*got 'mpc'"):
        resolve_scenario(variant="mpc")
    with pytest.raises(ConfigError, match="no training conditions for world 'forest'"):
        resolve_scenario(task="forest")
    with pytest.raises(ValueError, match="names its test world"):
        WorldSpec("nowhere", "m:f", "a task without a test world", conditions=Starts(2, 1.0))
    with pytest.raises(ValueError, match="registered already"):
        WORLDS.register(dataclasses.replace(WORLDS["cylinder"]))


def help_of(name: str, capsys) -> str:
    """What ``mpcgps NAME --help`` prints."""
    with pytest.raises(SystemExit) as done:
        cli.main([name, "--help"])
    assert done.value.code == 0
    return capsys.readouterr().out


def test_a_toy_world_task_and_variant_appear_in_every_help_and_choice(capsys):
    with registered(*TOYS):
        for name in ("sitl", "fly", "world", "evaluate", "robustness"):
            out = help_of(name, capsys)
            assert "toy-slalom" in out and "toy-gate" in out, name
        assert "--starts {cylinder,hallway,toy-gate}" in help_of("evaluate", capsys)
        table = help_of("table", capsys)
        assert "cylinder,hallway,toy-gate" in table and "--toy-gate-config" in table
        assert "mpc-surrogate,toy-blend" in table
    assert "toy" not in help_of("sitl", capsys) + help_of("table", capsys)


def test_a_toy_task_and_variant_train_by_config_and_fill_the_table_with_na(tmp_path):
    text = 'task = "toy-gate"\nvariant = "toy-blend"\n'
    with registered(*TOYS):
        config = config_from_toml(text)
        run = training_scenario(config)
        assert run.variant.controller is BlendMpc and len(conditions(run.task)) == 2
        assert run.tested(1.0, "test").world is TOY_WORLD
        grid = cells()
        assert len(grid) == 3 * 4 * 4 and grid[-1].name == "toy-gate__perturbed__toy-blend__s0"
        toy = [c for c in grid if "toy" in c.name]
        assert len(toy) == 4 * 4 + 2 * 4 and all(c.paper == NOT_IN_PAPER for c in toy)
        assert [c.name for c in cells(("cylinder",), ("none",))][-1] == \
            "cylinder__none__toy-blend__s0"
        cell = cells(("toy-gate",), ("none",), ("toy-blend",))[0]
        result = {"cell": {"seed": 0}, "training_crashes": 0, "training_rollouts": 4,
                  "duration_mean_s": 4.0, "durations_s": [4.0, 4.0], "progress_m": [6.0, 6.0],
                  "endings": {"reached the cap": 2},
                  "wall_s": {"training": 1.0, "test_flights": 2.0, "training_phases": {}}}
        md = report.tables_markdown({cell: result})
        assert "**train: toy gate; test: toy slalom** (toy-gate → toy-slalom)" in md
        assert "no model error: toy: MPC c~(x,u) + c(x,u)" in md
        assert "| training crashes, paper | N/A |" in md and "| ours / paper | N/A |" in md
        report.plot({cell: result}, tmp_path / "table.png")
    with pytest.raises(ConfigError, match="task: must be one of cylinder, hallway, got"):
        config_from_toml(text)


def test_evaluation_flies_a_registered_seeded_world_a_fresh_one_per_flight(tmp_path):
    with registered(*TOYS):
        config = EvaluationConfig(tmp_path / "policy.onnx", resolve_scenario(world="toy-slalom"), 3)
        worlds = [flight_world(config, i) for i in range(3)]
        assert [seed for _, seed in worlds] == [TEST.first + i for i in range(3)]
        assert len({float(w.cylinders[0, 1]) for w, _ in worlds}) == 3
        assert config.seed_range()["generated"] and "toy-slalom" in config.command()
    with pytest.raises(WorldError, match="unknown world 'toy-slalom'"):
        resolve_scenario(world="toy-slalom")


def test_a_variant_is_its_controller_class_and_the_paper_keeps_its_names():
    assert [VARIANTS[v].controller.rpartition(":")[2] for v in gps_variant_names()] == [
        "OfflineController", "TrueCostMpc", "SurrogateMpc"]
    assert VARIANTS["ppo"].controller is None and not VARIANTS["ppo"].default
    assert isinstance(TOY_VARIANT, VariantSpec) and TOY_VARIANT.controller is BlendMpc
    assert PAPER[("cylinder", "none", "mpc-surrogate")].duration_mean_s == 53.4
