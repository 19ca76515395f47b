"""The Scenario: what a run flies, resolved once from its config or command line, then handed down.

A command line or a training config names a world, a task, a model error, a variant and a
seed range; ``scenario`` resolves those names once, in the registries
(flightstack/core/registry.py), into one frozen record, and derives the model error's true
and nominal parameters once. Everything below the command line (the trainer and its
workers, the in-process flights, the evaluator, the vehicle) receives the Scenario and never
turns a name into a world or a parameter set again. A vehicle started as a child gets its
world as a world file and its model error by name on its own command line, where its
Scenario is resolved in turn (docs/design.md §1).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from flightstack.core.errors import ConfigError, WorldError
from flightstack.core.params import QuadrotorParams, airframe_params
from flightstack.core.registry import (
    MODEL_ERRORS,
    VARIANTS,
    WORLDS,
    ModelErrorSpec,
    VariantSpec,
    WorldSpec,
    task_names,
    world_file,
)
from flightstack.core.splits import FLIGHT_SPLITS, RANGES, SeedRange


@dataclass(frozen=True)
class Scenario:
    """A run's world, task, model error, variant, sensor noise and seed range, resolved."""

    world: WorldSpec
    """The world flown (training: the task's world; a test protocol: a fresh one per flight
    when it is seeded)."""
    model_error: ModelErrorSpec
    """What the vehicle's true parameters differ by from the nominal model."""
    true_params: QuadrotorParams
    """The parameters the vehicle flies (model_error's derivation of the base airframe's, the
    IRIS+ by default)."""
    nominal_params: QuadrotorParams
    """The parameters the controllers model."""
    task: WorldSpec | None = None
    """The training task whose conditions the flights start from: the task trained on, or
    ``evaluate --starts``'s; None: each world's own start."""
    variant: VariantSpec | None = None
    """Training's rollout controller (None outside training)."""
    sensor_noise: float = 1.0
    """The vehicles' SIM_NOISE_SCALE (0: exact sensors)."""
    split: SeedRange = FLIGHT_SPLITS["test"]
    """The seed range: of the training run's seed, or of the test flights' world seeds
    (flightstack/core/splits.py)."""
    airframe: str = "quad"
    """The airframe flown (flightstack/core/choices.py AIRFRAMES): the IRIS+ quad of the
    paper, or ``mpcgps sitl --airframe hex``'s hexarotor."""

    def tested(self, sensor_noise: float, split: str) -> Scenario:
        """The test flights of a policy trained in this scenario: its task's test world, the
        same model error, the vehicles' sensor noise and the worlds' seed range (a
        ConfigError for a range test flights do not fly)."""
        if self.task is None:
            raise ConfigError("a scenario without a training task has no test world")
        return dataclasses.replace(self, world=WORLDS[self.task.test_world], task=None,
                                   variant=None, sensor_noise=sensor_noise,
                                   split=flight_split(split))


def resolve_world(arg: str | WorldSpec) -> WorldSpec:
    """A registered world by name, else the world file at path arg; WorldError naming the
    registered worlds if it is neither."""
    if isinstance(arg, WorldSpec):
        return arg
    if arg in WORLDS:
        return WORLDS[arg]
    from pathlib import Path

    if not Path(arg).is_file():
        raise WorldError(f"unknown world {arg!r}: neither a built-in world "
                            f"({', '.join(WORLDS.names())}) nor a world file")
    return world_file(arg)


def resolve_task(arg: str | WorldSpec) -> WorldSpec:
    """A training task by name; ConfigError naming the tasks if arg is none."""
    spec = WORLDS[arg] if isinstance(arg, str) and arg in WORLDS else arg
    if not isinstance(spec, WorldSpec) or not spec.is_task:
        name = spec.name if isinstance(spec, WorldSpec) else spec
        raise ConfigError(f"no training conditions for world {name!r}: expected one of "
                          f"{', '.join(task_names())}")
    return spec


def flight_split(name: str) -> SeedRange:
    """The seed range test flights' worlds come from, by name; ConfigError otherwise."""
    if name not in FLIGHT_SPLITS:
        raise ConfigError(f"--split must be one of {', '.join(FLIGHT_SPLITS)}, got {name!r}")
    return FLIGHT_SPLITS[name]


def resolve_scenario(world: str | WorldSpec = "cylinder", model_error: str = "none",
                     task: str | WorldSpec | None = None, variant: str | None = None,
                     sensor_noise: float = 1.0, split: str = "test",
                     base: QuadrotorParams | None = None, airframe: str = "quad") -> Scenario:
    """The Scenario of names from a command line or config, each resolved once in its registry
    (the registry's error naming the choices for an unknown one); base: the parameters the
    model error derives from (None: the airframe's packaged ones)."""
    error = MODEL_ERRORS[model_error]
    true_params, nominal_params = error.pair(base or airframe_params(airframe))
    ranges = {r.name: r for r in RANGES}
    if split not in ranges:
        raise ConfigError(f"seed range must be one of {', '.join(ranges)}, got {split!r}")
    return Scenario(resolve_world(world), error, true_params, nominal_params,
                    None if task is None else resolve_task(task),
                    None if variant is None else VARIANTS[variant], sensor_noise, ranges[split],
                    airframe)
