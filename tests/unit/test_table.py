"""Table 1's grid, the cells' keys, the report's arithmetic, the Ray backend's packing."""

import csv
import io
import json
from dataclasses import replace
from pathlib import Path

import pytest

from flightstack.core.errors import ConfigError
from flightstack.core.registry import MODEL_ERRORS, VARIANTS, default_variant_names
from training.config import config_from_toml
from training.table import report
from training.table.backends import pack, unpack
from training.table.cell import SMOKE, TableSettings, cell_config, cell_key, finished
from training.table.grid import PAPER, Cell, cells

CYLINDER = config_from_toml('task = "cylinder"\n')
HALLWAY = config_from_toml('task = "hallway"\n')
SETTINGS = TableSettings({"cylinder": CYLINDER, "hallway": HALLWAY})


def test_the_grid_is_the_papers_24_cells_in_its_order():
    grid = cells()
    assert len(grid) == 24 == len(PAPER) and len(set(grid)) == 24
    assert [c.variant for c in grid[:3]] == list(default_variant_names()) == list(
        VARIANTS.names()[:3])
    assert [c.model_error for c in grid[:12:3]] == list(MODEL_ERRORS.names())
    assert {c.task for c in grid[:12]} == {"cylinder"}
    assert PAPER[("cylinder", "none", "mpc-surrogate")].duration_mean_s == 53.4
    assert PAPER[("hallway", "perturbed", "offline")].crashes is None  # N/A in the paper
    two = cells(("hallway",), ("mass",), ("offline", "mpc-surrogate"), seeds=2)
    assert [c.name for c in two] == ["hallway__mass__offline__s0", "hallway__mass__offline__s1",
                                     "hallway__mass__mpc-surrogate__s0",
                                     "hallway__mass__mpc-surrogate__s1"]


def test_a_cell_trains_its_tasks_config_with_its_error_variant_and_seed():
    cell = Cell("hallway", "rotor-bias", "offline", 2)
    config = cell_config(cell, SETTINGS)
    assert (config.task, config.model_error, config.variant, config.seed) == \
           ("hallway", "rotor-bias", "offline", 2)
    assert config.steps == HALLWAY.steps
    smoke = cell_config(cell, replace(SETTINGS, smoke=True))
    assert {k: getattr(smoke, k) for k in SMOKE} == SMOKE
    # Where the vehicles run does not change a cell; what it trains or flies does.
    assert cell_key(cell, SETTINGS) == cell_key(cell, replace(SETTINGS, workers=3, jobs=2))
    assert cell_key(cell, SETTINGS) != cell_key(cell, replace(SETTINGS, flights=5))
    assert cell_key(cell, SETTINGS) != cell_key(replace(cell, seed=1), SETTINGS)


def test_a_model_free_cell_trains_ppo_on_its_task_as_the_gps_cells_fly_it():
    from training.rl.cli import config_from_args, parser
    from training.rl.table import SMOKE_STEPS, PpoCell

    cell = Cell("cylinder", "mass", "ppo", 3)
    ppo = PpoCell(cell, replace(SETTINGS, rl_steps=50_000))
    c = ppo.config
    assert (c.algo, c.world, c.model_error, c.seed, c.steps) == ("ppo", "cylinder", "mass", 3,
                                                                 50_000)
    assert c.max_duration_s == CYLINDER.steps * 0.05 and c.observation == CYLINDER.observation
    assert (ppo.scenario.task.name, ppo.scenario.variant.name) == ("cylinder", "ppo")
    assert ppo.scenario.true_params != ppo.scenario.nominal_params  # the mass error applied
    assert PpoCell(cell, replace(SETTINGS, smoke=True)).config.steps == SMOKE_STEPS
    # The cell's command is mpcgps rl train's, and it trains the same run.
    argv = ppo.command(Path("cells") / cell.name).split()[3:]
    again = config_from_args(parser().parse_args(["train", *argv]))
    assert again.record() == c.record()
    assert cell_key(cell, SETTINGS) != cell_key(cell, replace(SETTINGS, rl_steps=7))
    assert "ppo" not in {c.variant for c in cells()}  # opt-in: --variants ppo
    with pytest.raises(ConfigError, match="variant: must be one of"):
        config_from_toml('task = "cylinder"\nvariant = "ppo"\n')  # not a GPS variant


def fake(seed, crashes, durations, ground=0):
    return {"cell": {"seed": seed}, "training_crashes": crashes, "training_rollouts": 360,
            "duration_mean_s": sum(durations) / len(durations), "durations_s": durations,
            "progress_m": [1.4 * d for d in durations], "endings": {"ground": ground},
            "wall_s": {"training": 1.0, "test_flights": 2.0, "training_phases": {}}}


def test_seeds_pool_into_a_mean_with_its_interval_and_failures_are_marked(tmp_path):
    low, high = [70.0, 80.0, 90.0] * 4, [110.0, 100.0, 90.0] * 4
    results = {Cell("cylinder", "none", "mpc-surrogate", 0): fake(0, 0, low),
               Cell("cylinder", "none", "mpc-surrogate", 1): fake(1, 1, high, ground=2),
               Cell("cylinder", "none", "offline", 0): {"error": "RuntimeError: boom"}}
    groups = report.groups(results)
    full = groups[("cylinder", "none", "mpc-surrogate")]
    assert full["duration_s"]["mean"] == 90.0  # the mean of the seeds' means
    # two seeds resampled: the interval reaches down and up towards one seed alone
    assert 70.0 < full["duration_s"]["low"] < 85.0 and 95.0 < full["duration_s"]["high"] < 110.0
    assert full["crashes"] == [0, 1] and full["ground"] == [0, 2]
    assert full["seed_means_s"] == [80.0, 100.0]
    # 90 s against the paper's 53.4 ± 22.5 s: an interval wholly above 1
    assert full["ratio_to_paper"]["low"] > 1.0 and full["versus_paper"] == "above"
    assert groups[("cylinder", "none", "offline")] is None
    near = report.pooled([fake(0, 0, [50.0, 56.0] * 10)], PAPER[("cylinder", "none",
                                                                    "mpc-surrogate")])
    assert near["versus_paper"] == "not distinguished"  # 53 s against 53.4 ± 22.5 s
    md = report.markdown(results, "header")
    assert "| training crashes, paper | 1 | 0 |" in md and "hallway" not in md
    assert "| test flight s, ours | failed | **90.0 ± " in md
    assert "| per training seed, s | failed | 80.0 / 100.0 |" in md
    rows = list(csv.DictReader(io.StringIO(report.csv_text(results))))
    assert [r["seed"] for r in rows] == ["0", "0", "1"]
    assert rows[0]["error"] == "RuntimeError: boom" and rows[1]["paper_duration_mean_s"] == "53.4"
    paths = report.write(results, tmp_path, "header", {"backend": "local"})
    saved = json.loads(paths["json"].read_text())
    assert saved["backend"] == "local" and len(saved["cells"]) == 3
    assert paths["png"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_cell_json_counts_only_for_the_same_key(tmp_path):
    cell = Cell("cylinder", "mass", "mpc-true-cost", 0)
    (tmp_path / "cell.json").write_text(json.dumps({"key": cell_key(cell, SETTINGS), "x": 1}))
    assert finished(cell, SETTINGS, tmp_path)["x"] == 1
    assert finished(cell, replace(SETTINGS, max_duration_s=60.0), tmp_path) is None
    (tmp_path / "cell.json").write_text("{not json")
    assert finished(cell, SETTINGS, tmp_path) is None


def test_packing_a_cell_leaves_the_training_rollouts_tlogs_behind(tmp_path):
    folder = tmp_path / "cell"
    (folder / "run" / "iter_01" / "rollouts").mkdir(parents=True)
    (folder / "run" / "iter_01" / "rollouts" / "c00_s0.npz").write_bytes(b"npz")
    (folder / "run" / "iter_01" / "rollouts" / "c00_s0.tlog").write_bytes(b"x" * 1000)
    (folder / "evaluation" / "tlogs").mkdir(parents=True)
    (folder / "evaluation" / "tlogs" / "f_gcs.tlog").write_bytes(b"gcs")
    (folder / "cell.json").write_text("{}")
    back = tmp_path / "back"
    unpack(pack(folder), back)
    assert (back / "run" / "iter_01" / "rollouts" / "c00_s0.npz").read_bytes() == b"npz"
    assert not (back / "run" / "iter_01" / "rollouts" / "c00_s0.tlog").exists()
    assert (back / "evaluation" / "tlogs" / "f_gcs.tlog").read_bytes() == b"gcs"
    assert (back / "cell.json").read_text() == "{}"
    assert pack(tmp_path / "absent") == b""
    unpack(b"", tmp_path / "empty")
    assert (tmp_path / "empty").is_dir()
