"""The policy prior across GPS iterations: the pool of recent trajectories' joint points, the
GMM fitted to it, and the fit of π̂ it regularizes (docs/algorithm.md §3.1, §3.2; cbfinn/gps
policy_prior_gmm.py).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, fields
from typing import Literal

import numpy as np

from flightstack.core.errors import ConfigError
from training.gmm import GaussianMixture
from training.linearization import PolicyLinearization, check_samples, fit_linearization

log = logging.getLogger(__name__)


def cluster_count(n_points_total: int, min_samples_per_cluster: int, max_clusters: int) -> int:
    """Number of GMM clusters (docs/algorithm.md §3.2): max(2, min(max_clusters, ⌊N·T / min⌋)).

    ``n_points_total`` is N·T, the number of joint points the GMM is fitted on.
    """
    for name, value in (("n_points_total", n_points_total),
                        ("min_samples_per_cluster", min_samples_per_cluster),
                        ("max_clusters", max_clusters)):
        if not isinstance(value, int | np.integer) or value < 1:
            raise ValueError(f"cluster_count: {name} must be an integer >= 1, got {value!r}")
    return int(max(2, min(max_clusters, n_points_total // min_samples_per_cluster)))


@dataclass(frozen=True)
class PriorSettings:
    """Settings of the GMM policy prior; defaults: gps POLICY_PRIOR_GMM (docs/algorithm.md §3.2)."""

    min_samples_per_cluster: int = 20
    """Joint points per GMM cluster: K = ⌊N·T / min_samples_per_cluster⌋, clipped (§3.2)."""
    max_clusters: int = 50
    """Upper bound on the number of GMM clusters K (§3.2)."""
    max_samples: int = 20
    """Trajectories kept in the GMM's pool, the newest ones (§3.1)."""
    strength: float = 1.0
    """Prior weight, in samples: m = strength, n₀ = strength·(N_g − 2 − D)/N_g (§3.4)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "strength":
                if (isinstance(value, bool) or not isinstance(value, int | float)
                        or not (math.isfinite(value) and value > 0)):
                    raise ConfigError(f"PriorSettings.strength must be finite and > 0, "
                                      f"got {value!r}")
            elif isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"PriorSettings.{f.name} must be an integer >= 1, "
                                  f"got {value!r}")


class PolicyPrior:
    """The GMM over [y; μ_π], and the fit of π̂ it regularizes.

    gps keeps one such prior per condition (pol_info.policy_prior), so ``max_samples`` counts
    that condition's trajectories. The trainer (training/gps.py) keeps each condition's pool
    of observations itself, in the checkpoint, and builds the prior afresh every iteration
    with ``update(..., mode="replace")`` on the current policy's μ_π there: what resume needs
    to be exact. ``mode="add"`` and the warm start serve a caller that keeps the prior.
    """

    def __init__(self, settings: PriorSettings, rng: np.random.Generator) -> None:
        self.settings = settings
        self.gmm = GaussianMixture(rng)
        self._y: np.ndarray | None = None
        self._u: np.ndarray | None = None

    @property
    def n_trajectories(self) -> int:
        """Trajectories in the pool the GMM was last fitted on."""
        return 0 if self._y is None else self._y.shape[0]

    def update(self, y: np.ndarray, mu_pi: np.ndarray,
               mode: Literal["add", "replace"] = "add") -> None:
        """Pool the newest trajectories and refit the GMM, docs/algorithm.md §3.1–3.3.

        y (N, T, dX), mu_pi (N, T, dU). 'add' appends them to the pool and keeps the newest
        ``max_samples``; 'replace' drops the old ones first (then keeps the newest
        ``max_samples`` of these). The GMM is fitted on [y; u] at every step of every pooled
        trajectory, warm-started when the cluster count is unchanged.
        """
        if mode not in ("add", "replace"):
            raise ValueError(f"mode must be 'add' or 'replace', got {mode!r}")
        y, mu_pi = check_samples(y, mu_pi)
        if mode == "add" and self._y is not None:
            if y.shape[1:] != self._y.shape[1:] or mu_pi.shape[1:] != self._u.shape[1:]:
                raise ValueError(f"new samples y {y.shape}, mu_pi {mu_pi.shape} do not match "
                                 f"the pool's (T, dX) = {self._y.shape[1:]} and "
                                 f"(T, dU) = {self._u.shape[1:]}")
            y = np.concatenate([self._y, y], axis=0)
            mu_pi = np.concatenate([self._u, mu_pi], axis=0)
        keep = self.settings.max_samples
        self._y, self._u = y[-keep:], mu_pi[-keep:]
        n_traj, horizon, _ = self._y.shape
        points = np.concatenate([self._y, self._u], axis=2).reshape(n_traj * horizon, -1)
        n_clusters = cluster_count(n_traj * horizon, self.settings.min_samples_per_cluster,
                                   self.settings.max_clusters)
        log.debug("policy prior: %d clusters on %d trajectories", n_clusters, n_traj)
        self.gmm.fit(points, n_clusters)

    def fit(self, y: np.ndarray, mu_pi: np.ndarray, sigma_pi: np.ndarray) -> PolicyLinearization:
        """π̂ at these samples with this prior (``fit_linearization``; docs/algorithm.md §3.4–6)."""
        if not self.gmm.is_fitted:
            raise RuntimeError("PolicyPrior.fit before any update(y, mu_pi)")
        return fit_linearization(y, mu_pi, sigma_pi, self.gmm, self.settings.strength)
