"""A toy world, a toy task and a toy variant, registered by the tests that use them and by no
other file (flightstack/core/registry.py): each is its builder (world, controller) here
and one spec below, as docs/design.md §7 shows adding one to the project.

- ``toy-slalom``: a seeded world, cylinders every 6 m ahead alternating left and right;
- ``toy-gate``: a training task, two cylinders a 2 m gate apart, two starts 1.2 m apart
  (each threads the gate off-centre); tested in the slalom;
- ``toy-blend``: a variant whose MPC minimizes the surrogate ℓ̃ plus the task cost ℓ: the
  surrogate variant's controller with one method more.

A rollout worker finds the functions by their module (this one), as pickle does, so the
variant registered in a test's process reaches the trainer's workers; the vehicles get the
worlds as world files.
"""

from __future__ import annotations

import numpy as np

from flightstack.core.registry import Starts, VariantSpec, WorldSpec
from flightstack.core.world import OBSTACLE_HEIGHT_M, OBSTACLE_RADIUS_M, Start, Task, World
from groundstation.expansion import CostSum
from training.controllers import SurrogateMpc

ALTITUDE_M = 1.5
"""Start and task altitude of both toy worlds."""
SLALOM_SPACING_M = 6.0
"""North distance between the slalom's cylinders."""
SLALOM_CYLINDERS = 10
"""Cylinders of the slalom."""
GATE_NORTH_M = 5.0
"""North of the gate's two cylinders."""
GATE_HALF_WIDTH_M = 1.5
"""East of each gate cylinder's centre: a 2 m gap between their surfaces."""


def _straight_north(cylinders: np.ndarray, name: str, seed: int | None) -> World:
    """A world of cylinders flown north at 1.5 m/s, 1.5 m up, from the origin."""
    return World(name, cylinders, np.empty((0, 6)), np.inf, Start(0.0, 0.0, -ALTITUDE_M, 0.0),
                 Task((1.5, 0.0, 0.0), ALTITUDE_M, 0.7), seed=seed)


def slalom_world(seed: int) -> World:
    """The slalom: cylinder k at north 6 (k + 1) m, east ±(1 + u_k) m, u_k ~ U(0, 1) seeded."""
    offsets_m = 1.0 + np.random.default_rng(seed).uniform(0.0, 1.0, SLALOM_CYLINDERS)
    sides = np.where(np.arange(SLALOM_CYLINDERS) % 2 == 0, 1.0, -1.0)
    north_m = SLALOM_SPACING_M * (1 + np.arange(SLALOM_CYLINDERS))
    cylinders = np.column_stack([north_m, sides * offsets_m,
                                 np.full(SLALOM_CYLINDERS, OBSTACLE_RADIUS_M),
                                 np.full(SLALOM_CYLINDERS, OBSTACLE_HEIGHT_M)])
    return _straight_north(cylinders, "toy-slalom", seed)


def gate_world(seed: int) -> World:
    """The gate: two cylinders at north 5 m, east ±1.5 m; seed unused."""
    del seed
    cylinders = [[GATE_NORTH_M, east_m, OBSTACLE_RADIUS_M, OBSTACLE_HEIGHT_M]
                 for east_m in (-GATE_HALF_WIDTH_M, GATE_HALF_WIDTH_M)]
    return _straight_north(np.array(cylinders), "toy-gate", None)


class BlendMpc(SurrogateMpc):
    """MPC on ℓ̃ + ℓ: the surrogate's tracking cost and the task cost, then the policy terms."""

    def window_cost(self, t: int, steps: int, x: np.ndarray):
        """The surrogate's window cost plus the task cost."""
        return CostSum([super().window_cost(t, steps, x), self.task_cost])


TOY_WORLD = WorldSpec("toy-slalom", slalom_world, "a toy seeded slalom of cylinders",
                      seeded=True)
TOY_TASK = WorldSpec("toy-gate", gate_world, "a toy gate between two cylinders",
                     conditions=Starts(2, 0.6), test_world="toy-slalom",
                     title="train: toy gate; test: toy slalom")
TOY_VARIANT = VariantSpec("toy-blend", "toy: MPC c~(x,u) + c(x,u)", BlendMpc)
