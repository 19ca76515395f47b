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
from typing import Protocol

from flightstack.core.errors import ConfigError
from flightstack.core.files import atomic_write
from flightstack.core.registry import VARIANTS, resolve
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
    rl_steps: int = 1_000_000
    """Environment steps of a model-free cell's training (``--rl-steps``)."""
    commit: str = field(default="", compare=False)
    """Source commit, recorded in cell.json."""


def cell_config(cell: Cell, settings: TableSettings) -> TrainConfig:
    """The training config of a guided-policy-search cell (its vehicles on ports the OS picks:
    any number of cells may run at once on one machine)."""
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


@dataclass(frozen=True)
class Trained:
    """What a cell's training did, for its figures."""

    crashes: int
    """Training crashes: rollouts (episodes) that ended in a crash while learning."""
    rollouts: int
    """Rollouts (episodes) flown while learning."""
    iterations: int
    """Training iterations (guided policy search's; 1 for a model-free run)."""
    env_steps: int
    """Control steps flown while learning, over every rollout."""
    phases: dict[str, float]
    """Wall seconds per training phase."""


class CellTraining(Protocol):
    """How a cell of one variant trains (its ``VariantSpec.trainer``, built from the cell and
    the table's settings): into ``<folder>/run/policy.onnx``, resuming what is there."""

    scenario: Scenario
    """The cell's names resolved: task, model error, variant."""

    def record(self) -> str:
        """What the training's result depends on, as text (the cell key's)."""

    def command(self, folder: Path) -> str:
        """The mpcgps command that redoes the training by hand, from the table's folder."""

    def train(self, folder: Path) -> Trained:
        """Train (resuming) into folder/run, the policy exported."""


class GpsCell:
    """A cell of a guided-policy-search variant: ``mpcgps train`` with the cell's config."""

    def __init__(self, cell: Cell, settings: TableSettings):
        self.config = cell_config(cell, settings)
        self.scenario = training_scenario(self.config)

    def record(self) -> str:
        return to_toml(replace(self.config, workers=0))

    def command(self, folder: Path) -> str:
        return f"mpcgps train --resume {folder / 'run'}"

    def train(self, folder: Path) -> Trained:
        """Train the run to its last iteration (resuming), export its policy if missing."""
        from training.gps import Trainer  # torch: loaded by the cell that trains

        config, run = self.config, RunFolder.at(folder / "run", self.config)
        trainer = Trainer(config, run, scenario=self.scenario)
        done = run.last_complete_iteration()
        if done < config.iterations:
            trainer.train(trainer.load(done) if done else None)
            export_run(run.path)
        elif not (run.path / "policy.onnx").is_file():
            export_run(run.path)
        lines = (run.path / "metrics.jsonl").read_text().splitlines()
        metrics = [json.loads(line) for line in lines]
        rollouts = sum(m["rollouts"] for m in metrics)
        return Trained(sum(m["crashes"] for m in metrics), rollouts, len(metrics),
                       rollouts * config.steps, training_phases(metrics))


def training_phases(metrics: list[dict]) -> dict[str, float]:
    """Wall seconds per training phase, summed over the iterations."""
    phases: dict[str, float] = {}
    for m in metrics:
        for phase, seconds in m["wall_s"].items():
            if phase != "total":
                phases[phase] = round(phases.get(phase, 0.0) + seconds, 3)
    return phases


def cell_training(cell: Cell, settings: TableSettings) -> CellTraining:
    """The cell's training, by its variant's trainer (flightstack/core/registry.py)."""
    return resolve(VARIANTS[cell.variant].trainer)(cell, settings)


def cell_key(cell: Cell, settings: TableSettings) -> dict:
    """What a cell's figures depend on: its training (wherever its vehicles ran) and the test
    flights' settings. A cell.json of another key is recomputed."""
    return {"config": cell_training(cell, settings).record(), "flights": settings.flights,
            "max_duration_s": settings.max_duration_s, "sensor_noise": settings.sensor_noise,
            "split": settings.split, "protocol": PROTOCOL}


def finished(cell: Cell, settings: TableSettings, folder: Path) -> dict | None:
    """The cell's figures if its cell.json is there and is this table's."""
    try:
        result = json.loads((folder / "cell.json").read_text())
    except (OSError, ValueError):
        return None
    return result if result.get("key") == cell_key(cell, settings) else None


def run_cell(cell: Cell, settings: TableSettings, folder: Path) -> dict:
    """The cell's figures: read back if done, else trained, exported, flown and written to
    cell.json; what training and evaluation print goes to cell.log."""
    done = finished(cell, settings, folder)
    if done is not None:
        return done
    training = cell_training(cell, settings)
    evaluation = evaluation_config(training.scenario, settings, folder)
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / "cell.log", "a", buffering=1) as log, contextlib.redirect_stdout(log), \
            contextlib.redirect_stderr(log):
        t0 = time.monotonic()
        trained = training.train(folder)
        t1 = time.monotonic()
        summary = evaluate(evaluation)
        t2 = time.monotonic()
    flights = summary["flights"]
    result = {
        "key": cell_key(cell, settings), "cell": asdict(cell),
        "training_crashes": trained.crashes, "training_rollouts": trained.rollouts,
        "training_env_steps": trained.env_steps, "iterations": trained.iterations,
        "worlds": summary["worlds"],
        "duration_mean_s": summary["duration_s"]["mean"],
        "duration_std_s": summary["duration_s"]["std"],
        "durations_s": [f["duration_s"] for f in flights],
        "progress_m": [f["progress_m"] for f in flights],
        "endings": summary["endings"],
        "wall_s": {"training": round(t1 - t0, 3), "test_flights": round(t2 - t1, 3),
                   "training_phases": trained.phases},
        "run": "run", "policy": "run/policy.onnx", "evaluation": "evaluation/evaluation.json",
        "commands": [training.command(Path("cells") / cell.name),
                     shlex.join(evaluation_config(training.scenario, settings,
                                                  Path("cells") / cell.name).command())],
        "commit": settings.commit,
    }
    atomic_write(folder / "cell.json", lambda f: f.write(json.dumps(result, indent=2).encode()))
    return result

