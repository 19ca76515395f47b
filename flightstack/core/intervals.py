"""Means with their per-flight spread and 95 % bootstrap confidence intervals.

What a reviewer asks of a flight figure (docs/design.md §8): the mean, the per-flight standard
deviation, and an interval for the mean that says how far another set of flights (and, where a
cell has several training runs, another set of training seeds) could move it.

- Over flights: the percentile bootstrap, the flights resampled with replacement.
- Over training seeds and flights (a cell of several training runs): a two-stage bootstrap,
  the seeds resampled with replacement and then each chosen seed's flights; the statistic is
  the mean over seeds of each seed's flight mean, so every training run weighs the same.
- A ratio to the paper's mean: the paper gives only its mean and per-flight std over 20
  flights, so its mean is drawn from a normal with its standard error in each resample.

The resampling generator is seeded with a constant: a table regenerated from the same
flights gives the same intervals to the last digit. Durations are capped at the flight's
time limit, so a mean of capped durations understates the uncapped one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

LEVEL = 0.95
"""Coverage of every interval."""
RESAMPLES = 10_000
"""Bootstrap resamples of every interval."""
BOOTSTRAP_SEED = 20_160_516
"""Seed of the resampling generator (a constant: intervals regenerate identically)."""
PAPER_FLIGHTS = 20
"""Test flights behind each of the paper's Table 1 means."""


@dataclass(frozen=True)
class Estimate:
    """A mean, the per-flight standard deviation and a LEVEL confidence interval."""

    mean: float
    std: float
    """Standard deviation over the flights (all seeds' flights together)."""
    low: float
    high: float
    """The interval's bounds."""
    flights: int
    seeds: int = 1

    def text(self, digits: int = 1) -> str:
        """'95.3 ± 39.1 [78.1, 111.6]': mean ± per-flight std [95 % interval]."""
        f = f"{{:.{digits}f}}"
        return (f"{f.format(self.mean)} ± {f.format(self.std)} "
                f"[{f.format(self.low)}, {f.format(self.high)}]")

    def as_dict(self) -> dict:
        """JSON form, rounded to 4 decimals."""
        return {k: round(v, 4) if isinstance(v, float) else v for k, v in asdict(self).items()}


def _interval(samples: np.ndarray) -> tuple[float, float]:
    tail = (1.0 - LEVEL) / 2.0
    low, high = np.quantile(samples, [tail, 1.0 - tail])
    return float(low), float(high)


def _rng() -> np.random.Generator:
    return np.random.default_rng(BOOTSTRAP_SEED)


def _seed_means(groups: Sequence[Sequence[float]], rng: np.random.Generator) -> np.ndarray:
    """RESAMPLES bootstrap replicates of the mean over seeds of each seed's flight mean."""
    arrays = [np.asarray(g, dtype=np.float64) for g in groups]
    total = np.zeros(RESAMPLES)
    picks = rng.integers(0, len(arrays), size=(RESAMPLES, len(arrays)))
    for column in range(len(arrays)):
        chosen = picks[:, column]
        for s, values in enumerate(arrays):
            rows = np.flatnonzero(chosen == s)
            if len(rows):
                draws = rng.integers(0, len(values), size=(len(rows), len(values)))
                total[rows] += values[draws].mean(axis=1)
    return total / len(arrays)


def estimate(groups: Sequence[Sequence[float]]) -> Estimate:
    """The estimate of flights grouped by training seed (one group: over flights only)."""
    groups = [list(g) for g in groups if len(g)]
    if not groups:
        raise ValueError("no flights to estimate from")
    pooled = np.concatenate([np.asarray(g, dtype=np.float64) for g in groups])
    mean = float(np.mean([np.mean(g) for g in groups]))
    std = float(np.std(pooled, ddof=1)) if len(pooled) > 1 else 0.0
    low, high = _interval(_seed_means(groups, _rng()))
    return Estimate(mean, std, low, high, len(pooled), len(groups))


def flights_estimate(values: Sequence[float]) -> Estimate:
    """The estimate over one set of flights."""
    return estimate([values])


@dataclass(frozen=True)
class Ratio:
    """Ours over the paper's mean with a LEVEL confidence interval."""

    ratio: float
    low: float
    high: float

    def text(self) -> str:
        """'1.78x [1.42, 2.15]'."""
        return f"{self.ratio:.2f}x [{self.low:.2f}, {self.high:.2f}]"

    def as_dict(self) -> dict:
        return {k: round(v, 4) for k, v in asdict(self).items()}


def ratio_estimate(groups: Sequence[Sequence[float]], paper_mean: float,
                   paper_std: float) -> Ratio:
    """Ours over the paper's mean, with the paper's own sampling error (module docstring)."""
    groups = [list(g) for g in groups if len(g)]
    rng = _rng()
    ours = _seed_means(groups, rng)
    paper = rng.normal(paper_mean, paper_std / math.sqrt(PAPER_FLIGHTS), size=RESAMPLES)
    low, high = _interval(ours / np.maximum(paper, 1e-9))
    return Ratio(estimate(groups).mean / paper_mean, low, high)
