"""The dual variables of guided policy search, λ_t and ν_t per condition: docs/algorithm.md §1.3–4.

λ_t (4,) prices the mismatch between the policy's and the controllers' mean actions; ν_t ≥ 0
weighs the KL between them. Both enter the trajectory cost (eq. (3), (5): −uᵀλ − ν log π̂)
and the policy's targets (eq. (2): μ* = μ_p − (ν P)⁻¹ λ, docs/decisions.md §8). Updates follow
docs/decisions.md §8 and §9: λ by a precision-weighted step every iteration, ν by mode 3 (the
"matlab reference") from the KL of each step.

Samples are arrays (M, T, ...) with a mask valid (M, T): a rollout that crashed at step c
has valid[j, c:] = False, and its missing steps are left out of every mean.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from training.config import DualSettings


@dataclass(frozen=True, eq=False)
class Duals:
    """λ (T, 4) and ν (T,) of one condition."""

    lam: np.ndarray
    nu: np.ndarray

    @classmethod
    def initial(cls, steps: int, settings: DualSettings) -> Duals:
        """λ = 0, ν = initial_nu (docs/algorithm.md §1.3, §1.4)."""
        return cls(np.zeros((steps, 4)), np.full(steps, settings.initial_nu))


def masked_mean(values: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Mean over samples (axis 0) of values (M, T, ...) where valid (M, T); 0 where none is."""
    weights = valid.astype(np.float64).reshape(valid.shape + (1,) * (values.ndim - 2))
    count = weights.sum(axis=0)
    return (values * weights).sum(axis=0) / np.maximum(count, 1.0)


def policy_target(mu_p: np.ndarray, precision: np.ndarray, nu: np.ndarray,
                  lam: np.ndarray) -> np.ndarray:
    """μ* = μ_p − (ν_t P)⁻¹ λ_t per sample (docs/algorithm.md §1.2, the derived form;
    docs/decisions.md §8).

    mu_p (..., T, 4), precision (..., T, 4, 4), nu (T,) > 0, lam (T, 4).
    """
    shift = np.linalg.solve(precision, np.broadcast_to(lam, mu_p.shape)[..., None])[..., 0]
    return mu_p - shift / nu[:, None]


def lambda_step(duals: Duals, mu_pi: np.ndarray, mu_p: np.ndarray, precision: np.ndarray,
                valid: np.ndarray, rate: float) -> np.ndarray:
    """λ_t + α ν_t mean_j P_jt (μ_π(o_jt) − μ_p(x_jt)) (docs/algorithm.md §1.3 with precision;
    docs/decisions.md §8).

    mu_pi, mu_p (M, T, 4); precision (M, T, 4, 4) the controllers' Q̃uu. Where the policy's
    mean exceeds the controllers', λ grows, which lowers the policy's next target
    μ* = μ_p − (ν P)⁻¹ λ and raises the controllers' actions (the −uᵀλ term): at the fixed
    point the two means agree.
    """
    step = np.einsum("mtij,mtj->mti", precision, mu_pi - mu_p)
    return duals.lam + rate * duals.nu[:, None] * masked_mean(step, valid)


def kl_controller_to_policy(mu_p: np.ndarray, quu: np.ndarray, mu_pi: np.ndarray,
                            sigma_pi: np.ndarray) -> np.ndarray:
    """KL(p(u|x) ‖ π(u|o)) per sample (M, T) (docs/algorithm.md §1.4).

    p = N(μ_p, Q̃uu⁻¹), π = N(μ_π, Σ_π) with Σ_π (4, 4), or (T, 4, 4) for the linearized
    policy π̂ (its S̄_t): ½[tr(Σ_π⁻¹ Σ_p) + dᵀ Σ_π⁻¹ d − 4 + log|Σ_π| − log|Σ_p|], d = μ_π − μ_p.
    """
    sigma_pi = np.broadcast_to(sigma_pi, quu.shape)
    p_pi = np.linalg.inv(sigma_pi)
    sigma_p = np.linalg.inv(quu)
    d = mu_pi - mu_p
    trace = np.einsum("mtij,mtji->mt", p_pi, sigma_p)
    mahalanobis = np.einsum("mti,mtij,mtj->mt", d, p_pi, d)
    logdet_pi = np.linalg.slogdet(sigma_pi)[1]
    logdet_p = -np.linalg.slogdet(quu)[1]
    return 0.5 * (trace + mahalanobis - mu_p.shape[-1] + logdet_pi - logdet_p)


def nu_step(nu: np.ndarray, kl_t: np.ndarray, settings: DualSettings) -> np.ndarray:
    """Mode 3 of docs/algorithm.md §1.4: with m, σ the mean and std of KL_t over t, halve ν_t where
    KL_t < m − 1.0σ and double it where KL_t ≥ m + 0.5σ (defaults); other steps keep ν_t."""
    m, s = float(np.mean(kl_t)), float(np.std(kl_t))
    nu = nu.copy()
    nu[kl_t < m - settings.nu_lower_sigmas * s] *= settings.nu_decrease
    nu[kl_t >= m + settings.nu_upper_sigmas * s] *= settings.nu_increase
    return nu


def update_duals(duals: Duals, mu_pi: np.ndarray, mu_p: np.ndarray, quu: np.ndarray,
                 valid: np.ndarray, sigma_pi: np.ndarray,
                 settings: DualSettings) -> tuple[Duals, np.ndarray]:
    """One dual update of a condition after the policy step: (new duals, KL_t (T,)).

    λ first (with the current ν), then ν from the mean KL of each step (docs/algorithm.md §1.5: the
    dual step, ν on the last inner iteration; Algorithm 2 has one).
    """
    lam = lambda_step(duals, mu_pi, mu_p, quu, valid, settings.dual_rate)
    kl = masked_mean(kl_controller_to_policy(mu_p, quu, mu_pi, sigma_pi)[..., None],
                     valid)[:, 0]
    nu = duals.nu.copy()
    flown = valid.any(axis=0)  # steps after every sample's crash keep their ν
    if flown.any():
        nu[flown] = nu_step(duals.nu[flown], kl[flown], settings)
    return Duals(lam, nu), kl
