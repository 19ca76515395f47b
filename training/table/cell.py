"""One cell of the table, run to the end from whatever its folder already holds.

``<out>/cells/<task>__<model-error>__<variant>__s<seed>/``::

    run/            the training run (training/runfolder.py) and its policy.onnx
    evaluation/     the test flights (groundstation/testflights.py), one record per flight
    cell.json       the cell's figures, written last: the cell is done when it is there
    cell.log        what its training and test flights printed

Each step picks up where a killed run stopped: training resumes after its last complete
iteration (``mpcgps train --resume``), the export is redone if the policy file is missing,
and the evaluation flies only the flights it has no record of (``mpcgps evaluate --resume``).
Training uses the cell's task config (the task's registered one, ``configs/<task>-robust.toml``
for the paper's, by default) with the cell's model error, variant and seed; the test flights
apply the same model error to the vehicle, so the policy meets the plant it was trained on, as
in the paper. The cell's names are resolved once into its Scenario
(flightstack/core/scenario.py), which training and the test flights receive.
"""

from __future__ import annotations

import contextlib
import json
import shlex
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from flightstack.core.errors import ConfigError
from flightstack.core.files import atomic_write
from flightstack.core.scenario import Scenario
from groundstation.testflights import PROTOCOL, EvaluationConfig
from groundstation.testflights import run as evaluate
from training.config import TrainConfig, to_toml, training_scenario
from training.exportcli import export_run
from training.runfolder import RunFolder
from training.table.grid import Cell

SMOKE = {"iterations": 2, "conditions": 2, "samples": 1, "steps": 40, "evaluate_steps": 40}
"""The smoke preset's training size (every phase of a run, in seconds)."""
SMOKE_BATCHES = 200
"""The smoke preset's SGD minibatches per iteration."""


@dataclass(frozen=True)
class TableSettings:
    """What every cell of one table shares."""

    configs: dict[str, TrainConfig]
    """Task -> its training config (the cell sets model error, variant and seed)."""
    smoke: bool = False
    """Train at the SMOKE size instead of the config's (for tests and a first look)."""
    flights: int = 20
    """Test flights per cell (paper: 20)."""
    max_duration_s: float = 120.0
    """Simulated seconds a test flight may last (paper: 120 s)."""
    sensor_noise: float = 1.0
    """The vehicle's SIM_NOISE_SCALE in the test flights."""
    split: str = "test"
    """The seed range the test flights' worlds come from (flightstack/core/splits.py): flight i
    flies world seed first + i of it."""
    workers: int = 0
    """Vehicle workers of a training run (0: one per core)."""
    jobs: int = 1
    """Test flights in the air at once."""
    commit: str = field(default="", compare=False)
    """Source commit, recorded in cell.json."""


def cell_config(cell: Cell, settings: TableSettings) -> TrainConfig:
    """The training config of a cell (its vehicles on ports the OS picks: any number of cells
    may run at once on one machine)."""
    base = settings.configs[cell.task]
    if base.task != cell.task:
        raise ConfigError(f"the {cell.task} cells' config is of task {base.task!r}")
    config = replace(base, model_error=cell.model_error, variant=cell.variant, seed=cell.seed,
                     workers=settings.workers)
    if settings.smoke:
        config = replace(config, **SMOKE, policy=replace(config.policy, batches=SMOKE_BATCHES))
    return config


def evaluation_config(scenario: Scenario, settings: TableSettings,
                      folder: Path) -> EvaluationConfig:
    """The test flights of the policy trained in a cell's scenario (its task's test world,
    its model error on the vehicle)."""
    return EvaluationConfig(folder / "run" / "policy.onnx",
                            scenario.tested(settings.sensor_noise, settings.split),
                            settings.flights, settings.max_duration_s,
                            out=folder / "evaluation", jobs=settings.jobs, resume=True)


def cell_key(cell: Cell, settings: TableSettings) -> dict:
    """What a cell's figures depend on: its training config (wherever its vehicles ran) and
    the test flights' settings. A cell.json of another key is recomputed."""
    config = cell_config(cell, settings)
    return {"config": to_toml(replace(config, workers=0)), "flights": settings.flights,
            "max_duration_s": settings.max_duration_s, "sensor_noise": settings.sensor_noise,
            "split": settings.split, "protocol": PROTOCOL}


def finished(cell: Cell, settings: TableSettings, folder: Path) -> dict | None:
    """The cell's figures if its cell.json is there and is this table's."""
    try:
        result = json.loads((folder / "cell.json").read_text())
    except (OSError, ValueError):
        return None
    return result if result.get("key") == cell_key(cell, settings) else None


def train(config: TrainConfig, scenario: Scenario, run: RunFolder) -> list[dict]:
    """Train the run to its last iteration (resuming), export its policy if missing; the
    per-iteration metrics."""
    from training.gps import Trainer  # torch: loaded by the cell that trains

    trainer = Trainer(config, run, scenario=scenario)
    done = run.last_complete_iteration()
    if done < config.iterations:
        trainer.train(trainer.load(done) if done else None)
        export_run(run.path)
    elif not (run.path / "policy.onnx").is_file():
        export_run(run.path)
    lines = (run.path / "metrics.jsonl").read_text().splitlines()
    return [json.loads(line) for line in lines]


def training_phases(metrics: list[dict]) -> dict[str, float]:
    """Wall seconds per training phase, summed over the iterations."""
    phases: dict[str, float] = {}
    for m in metrics:
        for phase, seconds in m["wall_s"].items():
            if phase != "total":
                phases[phase] = round(phases.get(phase, 0.0) + seconds, 3)
    return phases


def commands(cell: Cell, scenario: Scenario, settings: TableSettings) -> list[str]:
    """The mpcgps commands that redo this cell by hand, from the table's folder."""
    e = evaluation_config(scenario, settings, Path("cells") / cell.name)
    return [f"mpcgps train --resume {Path('cells') / cell.name / 'run'}",
            shlex.join(e.command())]


def run_cell(cell: Cell, settings: TableSettings, folder: Path) -> dict:
    """The cell's figures: read back if done, else trained, exported, flown and written to
    cell.json; what training and evaluation print goes to cell.log."""
    done = finished(cell, settings, folder)
    if done is not None:
        return done
    config = cell_config(cell, settings)
    scenario = training_scenario(config)
    evaluation = evaluation_config(scenario, settings, folder)
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / "cell.log", "a", buffering=1) as log, contextlib.redirect_stdout(log), \
            contextlib.redirect_stderr(log):
        t0 = time.monotonic()
        metrics = train(config, scenario, RunFolder.at(folder / "run", config))
        t1 = time.monotonic()
        summary = evaluate(evaluation)
        t2 = time.monotonic()
    flights = summary["flights"]
    result = {
        "key": cell_key(cell, settings), "cell": asdict(cell),
        "training_crashes": sum(m["crashes"] for m in metrics),
        "training_rollouts": sum(m["rollouts"] for m in metrics),
        "iterations": len(metrics),
        "worlds": summary["worlds"],
        "duration_mean_s": summary["duration_s"]["mean"],
        "duration_std_s": summary["duration_s"]["std"],
        "durations_s": [f["duration_s"] for f in flights],
        "progress_m": [f["progress_m"] for f in flights],
        "endings": summary["endings"],
        "wall_s": {"training": round(t1 - t0, 3), "test_flights": round(t2 - t1, 3),
                   "training_phases": training_phases(metrics)},
        "run": "run", "policy": "run/policy.onnx", "evaluation": "evaluation/evaluation.json",
        "commands": commands(cell, scenario, settings), "commit": settings.commit,
    }
    atomic_write(folder / "cell.json", lambda f: f.write(json.dumps(result, indent=2).encode()))
    return result

