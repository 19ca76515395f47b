"""The linearized policy π̂_t(u|y) = N(K_t y + k_t, S_t), fitted by regression with a GMM prior.

docs/algorithm.md §3 (cbfinn/gps policy_prior_gmm.py and algorithm_utils.gauss_fit_joint_prior).
A Gaussian mixture (training/gmm.py) over joint points [y; u] (y the 12-D error-state
features, u the policy's mean rotor speeds, rad/s) pooled from recent trajectories
(training/policyprior.py, §3.1–3.3) gives, at each step t, a normal-inverse-Wishart prior
from the responsibilities of that step's samples (§3.4). The posterior joint Gaussian of the
step's N samples (§3.5) is conditioned on y (§3.6); the policy's own covariance Σ_π is added
to the conditional covariance because the policy's noise does not depend on the state.

Everything is vectorized over samples and steps; no Python loop runs per point or per step.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from training.gmm import GaussianMixture, NormalWishartPrior, finite_array

FIRST_STEP_JITTER = 1e-8
"""Added to the diagonal of the state block of the posterior covariance at t = 0 only (§3.5)."""


def check_samples(y: np.ndarray, mu_pi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """y (N, T, dX) and mu_pi (N, T, dU) as finite float64 arrays with matching N and T."""
    y = finite_array("y", y, 3)
    mu_pi = finite_array("mu_pi", mu_pi, 3)
    if y.shape[:2] != mu_pi.shape[:2]:
        raise ValueError(f"y {y.shape} and mu_pi {mu_pi.shape} must share (N, T)")
    return y, mu_pi


def _readonly(array: np.ndarray) -> np.ndarray:
    """A read-only float64 copy of ``array``."""
    out = np.array(array, dtype=np.float64)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class PolicyLinearization:
    """π̂_t(u|y) = N(K_t y + k_t, S_t) per step t (docs/algorithm.md §3, used by §2.2 and §6.2).

    Shapes: K (T, dU, dX), k (T, dU), S (T, dU, dU); here dX = 12 error-state features and
    dU = 4 rotor speeds (rad/s). The arrays are stored as read-only copies.
    """

    K: np.ndarray
    """Feedback gains (T, dU, dX): rad/s per unit of each feature."""
    k: np.ndarray
    """Offsets (T, dU), rad/s."""
    S: np.ndarray
    """Covariances (T, dU, dU), (rad/s)²: the conditional covariance plus Σ_π."""

    def __post_init__(self) -> None:
        gains = finite_array("K", self.K, 3)
        horizon, n_u, _ = gains.shape
        offsets = finite_array("k", self.k, 2)
        covariances = finite_array("S", self.S, 3)
        if offsets.shape != (horizon, n_u) or covariances.shape != (horizon, n_u, n_u):
            raise ValueError(f"PolicyLinearization: K {gains.shape}, k {offsets.shape} and "
                             f"S {covariances.shape} must be (T, dU, dX), (T, dU), (T, dU, dU)")
        object.__setattr__(self, "K", _readonly(gains))
        object.__setattr__(self, "k", _readonly(offsets))
        object.__setattr__(self, "S", _readonly(covariances))

    def mean(self, t: int, y: np.ndarray) -> np.ndarray:
        """Mean action K_t y + k_t, rad/s: (dU,) for y (dX,), or (M, dU) for y (M, dX)."""
        return np.asarray(y, dtype=np.float64) @ self.K[t].T + self.k[t]

    @cached_property
    def _precision(self) -> np.ndarray:
        """S⁻¹, computed once (a frozen dataclass may still fill a cached_property)."""
        return _readonly(np.linalg.inv(self.S))

    def precision(self) -> np.ndarray:
        """S_t⁻¹ per step (T, dU, dU), (rad/s)⁻²; computed on the first call, then cached."""
        return self._precision


def _posterior(joint: np.ndarray, prior: NormalWishartPrior,
               n_x: int) -> tuple[np.ndarray, np.ndarray]:
    """Posterior mean (T, D) and covariance (T, D, D) of each step's joint points (T, N, D).

    docs/algorithm.md §3.5 with weights 1/N: the mean stays the sample mean μ̂, and
    Σ = [N Σ_e + Φ + (N m/(N + m))(μ̂ − μ₀)(μ̂ − μ₀)ᵀ] / (N + n₀), symmetrized, plus
    FIRST_STEP_JITTER·I on the state block at t = 0.
    """
    n = joint.shape[1]
    mean = joint.mean(axis=1)
    diff = joint - mean[:, None, :]
    empirical = diff.transpose(0, 2, 1) @ diff / n
    shift = mean - prior.mu0
    scale = n * prior.m / (n + prior.m)
    sigma = (n * empirical + prior.phi + scale * shift[:, :, None] * shift[:, None, :])
    sigma = sigma / (n + prior.n0)
    sigma = 0.5 * (sigma + sigma.transpose(0, 2, 1))
    sigma[0, :n_x, :n_x] += FIRST_STEP_JITTER * np.eye(n_x)
    return mean, sigma


def _condition(mean: np.ndarray, sigma: np.ndarray,
               n_x: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Condition N(mean, sigma) on its first n_x coordinates, docs/algorithm.md §3.6.

    K = Σ_uxΣ_xx⁻¹, k = μ_u − K μ_x, S_c = Σ_uu − K Σ_xx Kᵀ (= Σ_uu − K Σ_xu), symmetrized.
    """
    s_xx = sigma[:, :n_x, :n_x]
    s_xu = sigma[:, :n_x, n_x:]
    gains = np.linalg.solve(s_xx, s_xu).transpose(0, 2, 1)
    offsets = mean[:, n_x:] - np.einsum("tux,tx->tu", gains, mean[:, :n_x])
    s_c = sigma[:, n_x:, n_x:] - gains @ s_xu
    return gains, offsets, 0.5 * (s_c + s_c.transpose(0, 2, 1))


def fit_linearization(y: np.ndarray, mu_pi: np.ndarray, sigma_pi: np.ndarray,
                      gmm: GaussianMixture, strength: float = 1.0) -> PolicyLinearization:
    """Fit π̂ to the policy at N samples of T steps: docs/algorithm.md §3.4–3.6 (gps
    PolicyPriorGMM.fit).

    y (N, T, dX): the samples' state features; mu_pi (N, T, dU): the policy's mean action
    there, rad/s; sigma_pi (dU, dU): the policy's state-independent covariance, (rad/s)²;
    gmm: fitted on joint points [y; u] of dimension dX + dU. Each step's prior comes from the
    GMM responsibilities of that step's N points. N = 1 is a ValueError (§3.6): one sample
    has no spread to regress on.
    """
    y, mu_pi = check_samples(y, mu_pi)
    n_samples, _, n_x = y.shape
    n_u = mu_pi.shape[2]
    if n_samples < 2:
        raise ValueError(f"fit_linearization needs at least 2 samples per step, got N = "
                         f"{n_samples}: one sample has no covariance to regress on (§3.6)")
    sigma_pi = finite_array("sigma_pi", sigma_pi, 2)
    if sigma_pi.shape != (n_u, n_u) or not np.allclose(sigma_pi, sigma_pi.T):
        raise ValueError(f"sigma_pi must be a symmetric ({n_u}, {n_u}) covariance, "
                         f"got shape {sigma_pi.shape}")
    if gmm.dim != n_x + n_u:
        raise ValueError(f"the GMM is over {gmm.dim}-D points, but [y; u] is {n_x + n_u}-D")
    joint = np.concatenate([y, mu_pi], axis=2).transpose(1, 0, 2)
    mean, sigma = _posterior(joint, gmm.prior(joint, strength), n_x)
    gains, offsets, s_c = _condition(mean, sigma, n_x)
    return PolicyLinearization(K=gains, k=offsets, S=s_c + sigma_pi)
