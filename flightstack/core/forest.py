"""The unbounded forest: trees at random positions about 5 m apart (paper §V-D), tile by tile.

The paper's test forest has "cylinders ... at random positions an average distance of 5 m
apart". Random in the sense that matters for a test of avoidance: no lane free of trees, no
alignment with the start or with any axis. The trees here are a Poisson-disc pattern, made
by random sequential adsorption (a Matérn type-III hard-core process):

1. Candidates form a Poisson process of CANDIDATE_DENSITY_PER_M2 over the plane, each with a
   uniform random mark in [0, 1). Tile (i, j) (north in [i, i+1) · TILE_M) draws its own
   candidates from a generator seeded by (seed, i, j) alone.
2. In the order of their marks, a candidate becomes a tree unless a tree already stands
   within MIN_SPACING_M of it.

A candidate's fate depends only on candidates with smaller marks within MIN_SPACING_M, and
theirs in turn, so it is decided by a finite search that follows those chains wherever they
lead (``PoissonDiscForest.accepted``): the forest is the same whatever order its tiles are
visited in, and has no seams at tile edges. MIN_SPACING_M = 4.6 m with candidates twenty
times as dense as the trees gives a nearest-neighbour distance of 5.0 m on average, 0.028
trees per m² and at least 3.6 m between trunk surfaces; a straight line from the start meets
a trunk after 19 m (median over seeds). tests/unit/test_forest.py measures these.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numba import njit

TILE_M = 10.0
"""Side of the square tiles whose candidates are drawn from (seed, i, j) alone."""
MIN_SPACING_M = 4.6
"""Least distance between two tree centres (the hard core of the Poisson-disc pattern)."""
CANDIDATE_DENSITY_PER_M2 = 0.6
"""Density of the candidate points that the hard core thins."""
_STREAM = 0x466F72  # "For": keeps forest tile streams apart from other seeded streams
_MAX_DECIDED = 2_000_000
"""Decided candidates kept in memory per forest (about 200 MB at most); past this the
memo starts over (the answers are the same, only recomputed)."""

Candidate = tuple[int, int, int]
"""(tile_i, tile_j, index in the tile's candidates)."""


def _zigzag(i: int) -> int:
    """Map a tile index to a distinct non-negative integer (0, -1, 1, -2 -> 0, 1, 2, 3)."""
    return 2 * i if i >= 0 else -2 * i - 1


class PoissonDiscForest:
    """The trees of one seeded forest (module docstring); tiles are computed on demand."""

    def __init__(self, seed: int):
        self.seed = int(seed)
        self._candidates: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
        self._rival_lists: dict[tuple[int, int], list[list[Candidate]]] = {}
        self._decided: dict[Candidate, bool] = {}
        self._trees: dict[tuple[int, int], np.ndarray] = {}

    def candidates(self, i: int, j: int) -> tuple[np.ndarray, np.ndarray]:
        """Positions (n, 2) north/east and marks (n,) of tile (i, j)'s candidates."""
        key = (i, j)
        if key not in self._candidates:
            rng = np.random.default_rng([_STREAM, self.seed, _zigzag(i), _zigzag(j)])
            n = rng.poisson(CANDIDATE_DENSITY_PER_M2 * TILE_M * TILE_M)
            corner = np.array([i, j], dtype=np.float64) * TILE_M
            positions = corner + rng.uniform(0.0, TILE_M, size=(n, 2))
            self._candidates[key] = (positions, rng.uniform(0.0, 1.0, size=n))
        return self._candidates[key]

    def _rivals(self, c: Candidate) -> list[Candidate]:
        """Candidates within MIN_SPACING_M of c with smaller marks, smallest mark first."""
        i, j, k = c
        if (i, j) not in self._rival_lists:
            self._rival_lists[(i, j)] = self._tile_rivals(i, j)
        return self._rival_lists[(i, j)][k]

    def _tile_rivals(self, i: int, j: int) -> list[list[Candidate]]:
        """_rivals of every candidate of tile (i, j), from one distance matrix against the 3 × 3
        tiles around it (MIN_SPACING_M < TILE_M, so no rival lies farther)."""
        positions, marks = self.candidates(i, j)
        near_p, near_m, keys = [], [], []
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                p, m = self.candidates(i + di, j + dj)
                near_p.append(p)
                near_m.append(m)
                keys.append((i + di, j + dj, len(p)))
        counts, cols = _rival_columns(positions, marks, np.concatenate(near_p),
                                      np.concatenate(near_m), MIN_SPACING_M ** 2)
        candidates = [(ti, tj, k) for ti, tj, n in keys for k in range(n)]
        rivals = [candidates[n] for n in cols.tolist()]
        bounds = np.concatenate(([0], np.cumsum(counts))).tolist()
        return [rivals[bounds[k]:bounds[k + 1]] for k in range(len(positions))]

    def accepted(self, c: Candidate) -> bool:
        """Whether candidate c is a tree: no rival (smaller mark, within the spacing) is one.

        Depth-first over the rivals with an explicit stack (chains can be long); every
        candidate met is decided once and remembered.
        """
        decided = self._decided
        if len(decided) > _MAX_DECIDED:
            decided.clear()
            self._rival_lists.clear()
            self._candidates.clear()
        stack = [c]
        while stack:
            top = stack[-1]
            if top in decided:
                stack.pop()
                continue
            verdict = True
            for rival in self._rivals(top):
                state = decided.get(rival)
                if state is None:
                    stack.append(rival)
                    verdict = None
                    break
                if state:
                    verdict = False
                    break
            if verdict is not None:
                decided[top] = verdict
                stack.pop()
        return decided[c]

    def trees(self, i: int, j: int) -> np.ndarray:
        """Centres (n, 2) north/east of the trees in tile (i, j) (decided once per tile)."""
        key = (i, j)
        if key not in self._trees:
            positions, _ = self.candidates(i, j)
            keep = [self.accepted((i, j, k)) for k in range(len(positions))]
            self._trees[key] = positions[np.array(keep, dtype=bool)] if keep else positions
        return self._trees[key]


@njit(cache=True)
def _rival_columns(positions, marks, near_p, near_m, spacing2):
    """Per candidate of positions (n, 2) / marks (n,), how many of near_p / near_m lie closer
    than sqrt(spacing2) with a smaller mark (counts (n,)), and their indices into near_p, row
    after row, each row's smallest mark first (cols)."""
    counts = np.zeros(positions.shape[0], np.int64)
    cols = np.empty(positions.shape[0] * near_p.shape[0], np.int64)
    used = 0
    for k in range(positions.shape[0]):
        start = used
        for n in range(near_p.shape[0]):
            d_n = positions[k, 0] - near_p[n, 0]
            d_e = positions[k, 1] - near_p[n, 1]
            if d_n * d_n + d_e * d_e < spacing2 and near_m[n] < marks[k]:
                cols[used] = n
                used += 1
        row = cols[start:used]
        row[:] = row[np.argsort(near_m[row])]
        counts[k] = used - start
    return counts, cols[:used]


@lru_cache(maxsize=1024)
def forest(seed: int) -> PoissonDiscForest:
    """The forest of a seed, shared by every world of that seed in the process; as many kept
    as the training range has seeds, so that a batch of vehicles drawing from it
    (training/envs/vector.py) finds the forests it met before."""
    return PoissonDiscForest(seed)


def tile_trees(seed: int, tile_i: int, tile_j: int) -> np.ndarray:
    """Tree centres (n, 2) north/east of tile (tile_i, tile_j) of the forest of seed."""
    return forest(seed).trees(tile_i, tile_j)


def tiles_touching(north_m: float, east_m: float, reach_m: float) -> list[tuple[int, int]]:
    """Indices of every tile that a disc of radius reach_m around the point touches."""
    rows = range(math.floor((north_m - reach_m) / TILE_M),
                 math.floor((north_m + reach_m) / TILE_M) + 1)
    cols = range(math.floor((east_m - reach_m) / TILE_M),
                 math.floor((east_m + reach_m) / TILE_M) + 1)
    return [(i, j) for i in rows for j in cols]
