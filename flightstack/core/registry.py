"""The registries: every world, training task, model error and training variant, declared once.

Each is a frozen spec, registered by one line; the command lines' choices and help, the
training config's checks, Table 1's grid and report, the training conditions, the vehicle,
the evaluator and the trainer all read them from here. Pure: the specs name what builds a
world, derives a model error or flies a variant's rollouts as ``"module:function"``
references, resolved only on use (as flightstack/kernels.py's Stage names its kernels), so a
command's parser lists the choices at once without loading numba, pymavlink or torch
(docs/design.md §6), and a reference into a layer above the core is imported only by that
layer when it flies (the controllers by training/controllers.py): the imports still run one
way (tests/unit/test_layers.py).

- ``WORLDS``: a ``WorldSpec`` per world (name, builder, whether seeded). A world with
  ``conditions`` (``Starts``: how many, how far apart) is a training task, with its test world
  and its Table 1 title.
- ``MODEL_ERRORS``: a ``ModelErrorSpec`` per model error (the paper's §V-B): how the true
  and nominal parameters derive from the base IRIS+.
- ``VARIANTS``: a ``VariantSpec`` per training variant (Table 1's columns): guided policy
  search's rollout controller, or the trainer of a variant that learns otherwise (``ppo``:
  Stable-Baselines3's PPO on the environments, training/rl/table.py).

Adding one is a file holding its builder (derivation, controller) and one ``register_*``
line below (docs/design.md §7); a test registers its own for the time it runs
with ``registered(...)``. A vehicle or worker process started as a child knows only what is
registered at import: the project hands its children a world as a world file and a variant
as its spec (docs/design.md §1).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING, Generic, TypeVar

from flightstack.core.errors import ConfigError, WorldError

if TYPE_CHECKING:
    from flightstack.core.params import QuadrotorParams
    from flightstack.core.world import World

Ref = str | Callable
"""What builds or derives a registered thing: ``"module:function"``, imported on first use, or
the function itself (a test's own; a worker process finds it by its module, as pickle does)."""


def resolve(ref: Ref) -> Callable:
    """The function a Ref names (importing its module), or the function itself."""
    if callable(ref):
        return ref
    module, _, name = ref.partition(":")
    return getattr(importlib.import_module(module), name)


@dataclass(frozen=True)
class Starts:
    """A training task's conditions (paper §V-C): count starts at the world's start, their east
    offsets spread evenly over ±spread_m, each at the task's velocity, heading and altitude
    (groundstation/conditions.py makes and checks them, and says why the paper's are these)."""

    count: int
    """N, the conditions."""
    spread_m: float
    """The outermost starts' east offset from the world's start."""


@dataclass(frozen=True)
class WorldSpec:
    """A world: what makes it, from a seed; for a training task, also its conditions."""

    name: str
    """Its name on the command line (``--world NAME``), in world files and run names."""
    builder: Ref
    """(seed: int) -> World; flightstack/core/worlds.py holds the built-in ones."""
    help: str
    """What it is, in a few words (``mpcgps world --help``, docs/design.md §5)."""
    seeded: bool = False
    """Its seed draws another world: a test protocol's flight i flies seed first + i
    (groundstation/testflights.py); an unseeded world is the same whatever the seed."""
    conditions: Starts | None = None
    """A training task's start states (groundstation/conditions.py); None: not a task."""
    test_world: str = ""
    """A task's: the registered world its policies are tested in (paper §V-D)."""
    title: str = ""
    """A task's heading in Table 1 (training/table/report.py)."""
    config: str = ""
    """A task's training config for ``mpcgps table``, a file of configs/; '' = the config
    defaults (training/config.py) with this task."""
    file: str = ""
    """For a world file given on a command line (``world_file``): its path; '' otherwise."""

    def __post_init__(self) -> None:
        if self.conditions is not None and not self.test_world:
            raise ValueError(f"world {self.name!r}: a training task names its test world")

    @property
    def is_task(self) -> bool:
        """It has training conditions."""
        return self.conditions is not None

    def build(self, seed: int = 0) -> World:
        """The world at seed (a world file is read as it is, whatever the seed)."""
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise WorldError(f"world seed must be a non-negative integer, got {seed!r}")
        if self.file:
            from flightstack.core.worldfile import load_world  # numba: to fly, not for --help

            return load_world(self.file)
        return resolve(self.builder)(seed)


@dataclass(frozen=True)
class ModelErrorSpec:
    """A model error (paper §V-B): what the vehicle flies against what its controllers know."""

    name: str
    """Its name on the command line and in configs (``--model-error NAME``)."""
    title: str
    """Its Table 1 column heading."""
    derive: Ref
    """(base: QuadrotorParams) -> (true, nominal): the parameters the vehicle flies and those
    its controllers model (flightstack/core/params.py)."""

    def pair(self, base: QuadrotorParams | None = None) -> tuple[QuadrotorParams,
                                                                  QuadrotorParams]:
        """(true, nominal) from base (None: the packaged IRIS+)."""
        from flightstack.core.params import iris_plus

        return resolve(self.derive)(base or iris_plus())


@dataclass(frozen=True)
class VariantSpec:
    """A training variant (a column of Table 1): how its policy learns."""

    name: str
    """Its name in configs and on the command line (``variant = NAME``, ``--variants``)."""
    title: str
    """Its Table 1 column heading."""
    controller: Ref | None
    """Guided policy search's rollout controller: (plan, model, task_cost, settings, steps)
    -> the episode controller of one condition's plan (training/controllers.py); None for a
    variant that learns otherwise (its ``trainer``)."""
    trainer: Ref = "training.table.cell:GpsCell"
    """(cell, settings) -> how a Table 1 cell of this variant trains (training/table/cell.py's
    ``CellTraining``): guided policy search by default."""
    default: bool = True
    """In ``mpcgps table``'s cells unless ``--variants`` names others."""


S = TypeVar("S", WorldSpec, ModelErrorSpec, VariantSpec)


class Registry(Generic[S]):
    """Specs of one kind by name, in the order registered (the order of the tables)."""

    def __init__(self, kind: str, error: type[ConfigError], unknown: str):
        self.kind = kind
        """What the specs are, in messages."""
        self._error = error
        self._unknown = unknown
        self._specs: dict[str, S] = {}

    def register(self, spec: S) -> S:
        """Add spec; ValueError if its name is taken."""
        if spec.name in self._specs:
            raise ValueError(f"{self.kind} {spec.name!r} is registered already")
        self._specs[spec.name] = spec
        return spec

    def unregister(self, name: str) -> None:
        """Remove the spec of name (KeyError if none)."""
        del self._specs[name]

    def names(self) -> tuple[str, ...]:
        """Every name, in the order registered."""
        return tuple(self._specs)

    def __getitem__(self, name: str) -> S:
        """The spec of name; the registry's error (ConfigError or WorldError) naming the
        choices if there is none."""
        try:
            return self._specs[name]
        except (KeyError, TypeError):
            raise self._error(self._unknown.format(
                name=name, names=", ".join(self._specs))) from None

    def __contains__(self, name: object) -> bool:
        return name in self._specs

    def __iter__(self) -> Iterator[S]:
        return iter(tuple(self._specs.values()))

    def __len__(self) -> int:
        return len(self._specs)


WORLDS: Registry[WorldSpec] = Registry("world", WorldError,
                                       "unknown world {name!r}: expected one of {names}")
"""Every world, the training tasks among them (``tasks``)."""
MODEL_ERRORS: Registry[ModelErrorSpec] = Registry(
    "model error", ConfigError, "model error must be one of {names}, got {name!r}")
"""Every model error, in Table 1's order."""
VARIANTS: Registry[VariantSpec] = Registry("variant", ConfigError,
                                           "variant must be one of {names}, got {name!r}")
"""Every training variant, in Table 1's order."""


def register_world(spec: WorldSpec) -> WorldSpec:
    """Add a world (a task if it has conditions): in every --world, the table, evaluation."""
    return WORLDS.register(spec)


def register_model_error(spec: ModelErrorSpec) -> ModelErrorSpec:
    """Add a model error: in every --model-error, configs, the table."""
    return MODEL_ERRORS.register(spec)


def register_variant(spec: VariantSpec) -> VariantSpec:
    """Add a training variant: in configs, ``mpcgps table --variants``, the table."""
    return VARIANTS.register(spec)


_REGISTRIES = {WorldSpec: WORLDS, ModelErrorSpec: MODEL_ERRORS, VariantSpec: VARIANTS}


@contextmanager
def registered(*specs: WorldSpec | ModelErrorSpec | VariantSpec) -> Iterator[None]:
    """Register specs for the duration of a with block (a test's own), then remove them."""
    done: list[WorldSpec | ModelErrorSpec | VariantSpec] = []
    try:
        for spec in specs:
            _REGISTRIES[type(spec)].register(spec)
            done.append(spec)
        yield
    finally:
        for spec in reversed(done):
            _REGISTRIES[type(spec)].unregister(spec.name)


def gps_variant_names() -> tuple[str, ...]:
    """The variants guided policy search trains (a training config's ``variant``)."""
    return tuple(v.name for v in VARIANTS if v.controller is not None)


def default_variant_names() -> tuple[str, ...]:
    """The variants of ``mpcgps table`` when ``--variants`` names none."""
    return tuple(v.name for v in VARIANTS if v.default)


def tasks() -> tuple[WorldSpec, ...]:
    """The training tasks (worlds with conditions), in the order registered."""
    return tuple(w for w in WORLDS if w.is_task)


def task_names() -> tuple[str, ...]:
    """The training tasks' names."""
    return tuple(w.name for w in tasks())


def seeded_names() -> tuple[str, ...]:
    """The seeded worlds' names."""
    return tuple(w.name for w in WORLDS if w.seeded)


def world_file(path: str) -> WorldSpec:
    """A world file given on a command line as an unseeded world named by its path."""
    return WorldSpec(str(path), "flightstack.core.worldfile:load_world", "a world file",
                     file=str(path))


# ---- the built-in entries: one line each -------------------------------------------------------

register_world(WorldSpec(
    "cylinder", "flightstack.core.worlds:cylinder_world",
    "fly forward around one cylinder: the paper's first task, the embedded default",
    conditions=Starts(18, 1.7), test_world="forest",
    title="train: single cylinder; test: infinite forest", config="cylinder-robust.toml"))
register_world(WorldSpec(
    "hallway", "flightstack.core.worlds:hallway_world",
    "a straight hallway 5 m wide: the paper's second task",
    conditions=Starts(6, 1.25), test_world="winding-hallway",
    title="train: straight hallway; test: winding hallway", config="hallway-robust.toml"))
register_world(WorldSpec(
    "forest", "flightstack.core.worlds:forest_world",
    "an unbounded seeded forest of cylinders: the cylinder task's test", seeded=True))
register_world(WorldSpec(
    "winding-hallway", "flightstack.core.worlds:winding_hallway_world",
    "a seeded hallway turning up to 30 degrees every 5 m: the hallway task's test",
    seeded=True))
register_world(WorldSpec(
    "empty", "flightstack.core.worlds:empty_world",
    "ground only, no altitude limit: general flight, as against PX4 SITL"))

_PARAMS = "flightstack.core.params"
for _error in (ModelErrorSpec("none", "no model error", f"{_PARAMS}:no_error"),
               ModelErrorSpec("mass", "0.05 kg mass error", f"{_PARAMS}:mass_error"),
               ModelErrorSpec("rotor-bias", "8 % rotor bias", f"{_PARAMS}:rotor_bias_error"),
               ModelErrorSpec("perturbed", "perturbed model parameters",
                              f"{_PARAMS}:perturbed_error")):
    register_model_error(_error)

_CONTROLLERS = "training.controllers"
for _variant in (VariantSpec("offline", "(baseline) offline c(x,u)",
                             f"{_CONTROLLERS}:OfflineController"),
                 VariantSpec("mpc-true-cost", "(baseline) MPC c(x,u)",
                             f"{_CONTROLLERS}:TrueCostMpc"),
                 VariantSpec("mpc-surrogate", "full: MPC c~(x,u)",
                             f"{_CONTROLLERS}:SurrogateMpc"),
                 VariantSpec("ppo", "(model-free) PPO", None, "training.rl.table:PpoCell",
                             default=False)):
    register_variant(_variant)
