"""A toy task and variant registered by this test alone (tests/toyregistry.py), end to end at
the table's smoke size: trained on real vehicles by rollout workers in processes of their
own, exported, and tested in a toy seeded world by vehicle and deploy processes. None of
those children knows the toy entries: the workers get the run's Scenario (the variant's
controller named by its module), the vehicles get each world as a world file."""

from __future__ import annotations

import json

from flightstack.core.registry import registered
from flightstack.core.splits import TEST
from flightstack.core.worldfile import load_world, world_to_dict
from tests.toyregistry import TOY_TASK, TOY_VARIANT, TOY_WORLD, gate_world, slalom_world
from training.config import TrainConfig
from training.table import report
from training.table.backends import run_local
from training.table.cell import SMOKE, TableSettings
from training.table.grid import cells


def test_a_toy_task_trains_with_a_toy_variant_and_is_tested_in_a_toy_world(tmp_path):
    with registered(TOY_WORLD, TOY_TASK, TOY_VARIANT):
        settings = TableSettings({"toy-gate": TrainConfig(task="toy-gate")}, smoke=True,
                                 flights=2, max_duration_s=4.0, workers=1, jobs=1)
        (cell,) = cells(("toy-gate",), ("none",), ("toy-blend",))
        results = run_local([cell], settings, tmp_path, lambda line: None)
        paths = report.write(results, tmp_path, "toy", {})
    result = results[cell]
    assert "error" not in result, result
    assert result["training_rollouts"] == 2 * SMOKE["iterations"]  # 2 conditions, 1 sample
    assert result["worlds"] == {"split": "test", "first_seed": TEST.first,
                                "last_seed": TEST.first + 1, "generated": True}
    folder = tmp_path / "cells" / cell.name
    assert world_to_dict(load_world(folder / "run" / "world.json")) == \
        world_to_dict(gate_world(0))  # what the training vehicles flew
    for i, seed in enumerate((TEST.first, TEST.first + 1)):
        flown = folder / "evaluation" / "tlogs" / f"flight_{i:02d}_toy-slalom_s{seed}"
        assert world_to_dict(load_world(flown / "world.json")) == \
            world_to_dict(slalom_world(seed))
        assert list(flown.glob("*_gcs.tlog")), "the vehicle flew it"
    evaluation = json.loads((folder / "evaluation" / "evaluation.json").read_text())
    assert evaluation["config"]["world"] == "toy-slalom"
    assert [f["world"] for f in evaluation["flights"]] == ["toy-slalom"] * 2
    md = paths["md"].read_text()
    assert "(toy-gate → toy-slalom)" in md and "| test flight s, paper | N/A |" in md
