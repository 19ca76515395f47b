"""What an environment's episode flies: its world, start and noise seed, drawn at reset, and
what each step costs (docs/design.md §9).

Starts, by the reset option ``split`` (flightstack/core/splits.py):

- ``training`` (the default): a training task (cylinder, hallway) starts as its training
  conditions do (groundstation/conditions.py: at the world's start, the task's velocity,
  heading and altitude), its east offset drawn uniformly over the conditions' spread (the
  paper's N starts are an even grid of it); a seeded world (forest, winding hallway) is drawn
  from the training seed range 0–999 and started at its start.
- ``validation`` or ``test``: the test flights' worlds: a task's test world (the forest for
  the cylinder, the winding hallway for the hallway), a seeded world itself, its seed drawn
  from that range, started where ``mpcgps evaluate`` starts (the world's start, the training
  altitude, the task's velocity). ``world_seed`` fixes the seed instead.

The step's cost is the paper's task cost ℓ(x_t, u_t) (§V-A, docs/algorithm.md §5.3: velocity,
height, attitude, body-rate, control and obstacle-hinge terms; groundstation/cost.py) of the
motion-capture state the step started in and the rotor speeds it sent, with the nominal
model's hover speed, as the MPC minimises it; the reward is −ℓ. A crash ends the episode
(``terminated``) and adds the cost of the crashed vehicle standing still where it stopped,
at hover command, for every step left to the cap: the return is −Σℓ over the whole capped
duration either way, so that ending an episode early by crashing never pays.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from flightstack.core.errors import ConfigError
from flightstack.core.layout import CONTROL_PERIOD_S, STATE
from flightstack.core.params import QuadrotorParams
from flightstack.core.progress import Course
from flightstack.core.registry import WORLDS, WorldSpec
from flightstack.core.scenario import Scenario
from flightstack.core.splits import RANGES, TRAINING, SeedRange
from flightstack.core.world import World
from groundstation.conditions import START_ALTITUDE_M, Condition, check_clearance
from groundstation.cost import TaskCost
from groundstation.episode import StartState

SPLITS = {r.name: r for r in RANGES}
"""The reset option ``split``'s choices."""
WORLDS_KEPT = 1024
"""Built worlds kept per process: every seed of the training range and some."""
NOISE_SEEDS = 2 ** 31
"""Sensor-noise seeds are drawn from 0 .. NOISE_SEEDS - 1."""


@dataclass(frozen=True)
class EpisodeStart:
    """An episode's world and start, drawn at reset."""

    world: World
    """The world flown."""
    world_name: str
    """Its registered name."""
    world_seed: int
    """The seed it was built at (0 for an unseeded world)."""
    start: StartState
    """Where the vehicle is placed, level, and released."""
    noise_seed: int
    """The sensors' noise generator's seed for the episode."""
    split: str
    """The seed range the episode was drawn from."""


def steps_of(max_duration_s: float) -> int:
    """Control steps of an episode capped at max_duration_s; ConfigError below one step."""
    if not (isinstance(max_duration_s, int | float) and math.isfinite(max_duration_s)
            and max_duration_s >= CONTROL_PERIOD_S):
        raise ConfigError(f"max_duration_s must be a finite number >= {CONTROL_PERIOD_S} s, "
                          f"got {max_duration_s!r}")
    return int(round(max_duration_s / CONTROL_PERIOD_S))


def draw_start(scenario: Scenario, rng: np.random.Generator,
               options: dict | None = None) -> EpisodeStart:
    """The episode's world and start (module docstring), from the env's generator; options
    ``split`` and ``world_seed`` as Gymnasium's ``reset(options=…)`` passes them."""
    options = dict(options or {})
    split_name = options.pop("split", TRAINING.name)
    world_seed = options.pop("world_seed", None)
    if options:
        raise ConfigError(f"unknown reset option(s) {', '.join(map(repr, options))}: "
                          "expected 'split', 'world_seed'")
    if split_name not in SPLITS:
        raise ConfigError(f"split must be one of {', '.join(SPLITS)}, got {split_name!r}")
    split = SPLITS[split_name]
    spec = scenario.world
    training_task = spec.is_task and split is TRAINING
    if spec.is_task and not training_task:
        spec = WORLDS[spec.test_world]
    seed = _world_seed(spec.seeded, split, rng, world_seed)
    world = built_world(spec, seed)
    if training_task:
        start = _training_start(spec.name, world, spec.conditions.spread_m, rng)
    else:
        start = world_start(world)
    return EpisodeStart(world, spec.name, seed, start, int(rng.integers(NOISE_SEEDS)),
                        split.name)


@functools.lru_cache(maxsize=WORLDS_KEPT)
def built_world(spec: WorldSpec, seed: int) -> World:
    """The world of spec at seed, built once per process and kept (a forest's trees are
    generated as vehicles meet them; an episode in a seed met before finds them there). A
    world is only read by a flight, so episodes may share it."""
    return spec.build(seed)


def _world_seed(seeded: bool, split: SeedRange, rng: np.random.Generator,
                world_seed: int | None) -> int:
    """The world's seed: world_seed if given (in split's range), one drawn from the range for a
    seeded world, else 0."""
    if world_seed is not None:
        if world_seed not in split:
            raise ConfigError(f"world_seed {world_seed!r} is outside the {split.name} range "
                              f"{split.first}..{split.stop - 1}")
        return int(world_seed)
    return int(rng.integers(split.first, split.stop)) if seeded else 0


def _training_start(name: str, world: World, spread_m: float,
                    rng: np.random.Generator) -> StartState:
    """A start of the task's conditions' distribution: the world's start, east offset uniform
    over ±spread_m, the task's velocity and heading, checked clear of obstacles."""
    v_ned = tuple(float(v) for v in world.task.velocity_ned_m_s)
    yaw_rad = math.atan2(v_ned[1], v_ned[0])
    east_m = world.start.east_m + float(rng.uniform(-spread_m, spread_m))
    p_ned = (float(world.start.north_m), east_m, -START_ALTITUDE_M)
    check_clearance(Condition(name, 0, p_ned, yaw_rad, v_ned, v_ned,
                              float(world.task.altitude_m)), world)
    return StartState(p_ned, yaw_rad, v_ned)


def world_start(world: World) -> StartState:
    """The test flights' start (groundstation/testflights.py): the world's start at the
    training altitude, its heading, the task's velocity."""
    start = world.start
    return StartState((start.north_m, start.east_m, -START_ALTITUDE_M),
                      math.radians(start.yaw_deg), tuple(world.task.velocity_ned_m_s))


@functools.lru_cache(maxsize=WORLDS_KEPT)
def _laid_out(world: World, nominal: QuadrotorParams) -> tuple[TaskCost, Course]:
    """The task cost and course of a built world (``built_world``'s, kept as long) for the
    nominal model, made once: an episode only reads them."""
    return TaskCost.for_world(world, nominal), Course(world)


class StepCost:
    """The task cost of an episode's steps and of a crash (module docstring)."""

    def __init__(self, world: World, scenario: Scenario, steps: int):
        self._cost, self._course = _laid_out(world, scenario.nominal_params)
        self._hover = np.full(4, scenario.nominal_params.hover_speed_rad_s)
        self._x = np.empty((2, STATE.size))
        self._u = np.empty((1, 4))
        self.steps = steps
        """The episode's cap, in control steps."""

    def kernel_targets(self) -> tuple:
        """The task cost's targets and weights as its compiled kernel takes them
        (``TaskCost.kernel_targets``)."""
        return self._cost.kernel_targets()

    def step(self, x: np.ndarray, u_rad_s: np.ndarray) -> float:
        """ℓ(x, u) of one step."""
        self._x[:] = x
        self._u[0] = u_rad_s
        return float(self._cost.value(self._x, self._u)[0])

    def crash(self, x: np.ndarray, steps_flown: int) -> float:
        """The crashed vehicle's cost until the cap: standing still at x (no velocity, no
        rotation), hover command, for every step after steps_flown."""
        still = np.array(x, dtype=np.float64)
        still[STATE.v_ned] = 0.0
        still[STATE.w_frd] = 0.0
        return self.step(still, self._hover) * max(self.steps - steps_flown, 0)

    def progress_m(self, x: np.ndarray) -> float:
        """Distance made good along the task from the world's start, m."""
        return float(self._course.progress_m(x[None, 0:2])[0])
