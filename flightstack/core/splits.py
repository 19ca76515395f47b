"""The project's three disjoint seed ranges: training, validation, test (docs/design.md §8).

A figure can be trusted only if no choice that shaped it consulted the seeds it was measured
on. Every seed the project draws from therefore belongs to exactly one range:

- ``training``: the seeds of training runs (a config's ``seed``: its conditions' spread, the
  MPC's action noise, the network's initial weights and minibatches).
- ``validation``: the world seeds of every screening flight and every design choice (the
  in-process screening of docs/decisions.md §15–§21, ``--split validation`` of ``evaluate``,
  ``robustness`` and ``table``). Every world seed screened before these ranges were named
  (forests and winding hallways 1000–1044, the start grid's 2000–2044) lies here.
- ``test``: the world seeds of the figures reported in docs/results.md, never consulted for a
  choice. ``evaluate``, ``robustness`` and ``table`` fly it by default.

Flight i of a test protocol flies world seed ``first + i`` of its range; the vehicle's sensor
noise is seeded by the same number, so a flight is one seed.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SeedRange:
    """Seeds first .. stop - 1, under one name."""

    name: str
    first: int
    stop: int

    def __contains__(self, seed: object) -> bool:
        return isinstance(seed, int) and self.first <= seed < self.stop

    def seed(self, index: int) -> int:
        """The index-th seed of the range; ValueError past its end."""
        seed = self.first + index
        if not (0 <= index and seed < self.stop):
            raise ValueError(f"seed {index} of the {self.name} range is outside "
                             f"{self.first}..{self.stop - 1}")
        return seed

    def describe(self, count: int) -> dict:
        """The JSON record of a protocol that flew seeds first .. first + count - 1."""
        return {"split": self.name, "first_seed": self.first, "last_seed": self.first + count - 1}


TRAINING = SeedRange("training", 0, 1_000)
"""Training runs' seeds."""
VALIDATION = SeedRange("validation", 1_000, 100_000)
"""World seeds of screening flights and design choices."""
TEST = SeedRange("test", 100_000, 1_000_000)
"""World seeds of reported figures only."""
RANGES = (TRAINING, VALIDATION, TEST)
FLIGHT_SPLITS = {r.name: r for r in (VALIDATION, TEST)}
"""The ranges a test protocol's worlds are drawn from, by ``--split`` name."""
REPORTED_TRAINING_SEED = 100
"""First training seed of the reported Table 1 runs (``mpcgps table --first-seed 100``): every
training run behind a design choice used seeds below it."""


def range_of(seed: int) -> SeedRange:
    """The range a seed belongs to; ValueError for one outside all three."""
    for r in RANGES:
        if seed in r:
            return r
    raise ValueError(f"seed {seed} is outside the project's seed ranges "
                     f"({', '.join(f'{r.name} {r.first}..{r.stop - 1}' for r in RANGES)})")
