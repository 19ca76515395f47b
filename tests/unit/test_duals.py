"""Dual updates (training/duals.py): the fixed point, the KL, mode 3 of ν."""

from __future__ import annotations

import numpy as np
import pytest

from training.config import DualSettings
from training.duals import (
    Duals,
    kl_controller_to_policy,
    lambda_step,
    masked_mean,
    nu_step,
    policy_target,
    update_duals,
)


def spd(rng, n, shape=()):
    A = rng.normal(size=shape + (n, n))
    return A @ np.swapaxes(A, -1, -2) + n * np.eye(n)


def test_dual_step_fixed_point_has_the_policy_mean_equal_to_the_controllers():
    """A policy that can only fit half of its target (a biased learner) is pulled to μ_p.

    Each round: the policy fits μ_π = 0.5 μ*, μ* = μ_p − (νP)⁻¹λ; then λ takes its step.
    Without λ the policy would stay at 0.5 μ_p; the duals move it to μ_π = μ_p, with
    λ = −ν P μ_p at the fixed point.
    """
    rng = np.random.default_rng(0)
    M, T = 3, 5
    mu_p = np.broadcast_to(rng.normal(size=(1, T, 4)), (M, T, 4)).copy()
    P = np.broadcast_to(spd(rng, 4, (1, T)) / 4.0, (M, T, 4, 4)).copy()
    nu = np.full(T, 0.5)
    duals = Duals(np.zeros((T, 4)), nu)
    valid = np.ones((M, T), bool)
    for _ in range(400):
        mu_pi = 0.5 * policy_target(mu_p, P, nu, duals.lam)
        duals = Duals(lambda_step(duals, mu_pi, mu_p, P, valid, rate=0.5), nu)
    mu_pi = 0.5 * policy_target(mu_p, P, nu, duals.lam)
    assert np.allclose(mu_pi, mu_p, atol=1e-8)
    assert np.allclose(duals.lam, -nu[:, None] * np.einsum("tij,tj->ti", P[0], mu_p[0]))


def test_policy_target_without_lambda_is_the_controller_mean():
    rng = np.random.default_rng(1)
    mu_p = rng.normal(size=(2, 4, 4))
    assert np.array_equal(policy_target(mu_p, spd(rng, 4, (2, 4)), np.ones(4), np.zeros((4, 4))),
                          mu_p)


def test_kl_matches_the_gaussian_formula_and_is_zero_for_equal_gaussians():
    rng = np.random.default_rng(2)
    quu = spd(rng, 4, (2, 3))
    mu_p = rng.normal(size=(2, 3, 4))
    sigma_pi = np.linalg.inv(quu[0, 0])
    kl = kl_controller_to_policy(mu_p, quu, mu_p, sigma_pi)
    assert kl[0, 0] == pytest.approx(0.0, abs=1e-10)
    assert np.all(kl > -1e-10)
    # against Monte Carlo of E_p[log p − log π] for one sample
    sp = np.linalg.inv(quu[1, 2])
    mu_pi = mu_p[1, 2] + 0.3
    z = rng.multivariate_normal(mu_p[1, 2], sp, size=200_000)

    def logpdf(u, m, s):
        d = u - m
        return -0.5 * np.einsum("ni,ij,nj->n", d, np.linalg.inv(s), d) - 0.5 * np.linalg.slogdet(
            2 * np.pi * s)[1]

    mc = np.mean(logpdf(z, mu_p[1, 2], sp) - logpdf(z, mu_pi, sigma_pi))
    exact = kl_controller_to_policy(mu_p[1:, 2:], quu[1:, 2:], mu_pi[None, None], sigma_pi)
    assert exact[0, 0] == pytest.approx(mc, rel=0.02, abs=0.01)


def test_nu_mode_3_halves_small_and_doubles_large_kl():
    settings = DualSettings()
    kl = np.array([0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 5.0])
    nu = nu_step(np.full(8, 0.01), kl, settings)
    m, s = kl.mean(), kl.std()
    assert np.allclose(nu[kl < m - s], 0.005)
    assert np.allclose(nu[kl >= m + 0.5 * s], 0.02)
    assert np.allclose(nu[(kl >= m - s) & (kl < m + 0.5 * s)], 0.01)


def test_masked_steps_are_left_out():
    values = np.array([[[1.0], [2.0]], [[3.0], [100.0]]])
    valid = np.array([[True, True], [True, False]])
    assert np.allclose(masked_mean(values, valid)[:, 0], [2.0, 2.0])
    rng = np.random.default_rng(3)
    T = 4
    quu = spd(rng, 4, (2, T))
    mu_p = rng.normal(size=(2, T, 4))
    valid = np.ones((2, T), bool)
    valid[:, 3] = False  # every sample crashed before step 3
    duals, kl = update_duals(Duals.initial(T, DualSettings()), mu_p + 1.0, mu_p, quu, valid,
                             np.eye(4), DualSettings())
    assert duals.nu[3] == 0.01 and np.all(duals.lam[3] == 0.0)
    expected = 0.1 * 0.01 * np.einsum("mtij,j->ti", quu[:, :3], np.ones(4)) / 2
    assert np.allclose(duals.lam[:3], expected)
    assert kl.shape == (T,)


def test_kl_with_a_covariance_per_step_uses_each_steps_own():
    """π̂'s S̄_t differ per step: each step's KL is the closed form with that step's Σ (a
    formula that took one Σ for every step gives other values at steps 1 and 2)."""
    rng = np.random.default_rng(5)
    steps = 3
    mu_p, mu_pi = rng.normal(size=(2, steps, 4)), rng.normal(size=(2, steps, 4))
    a = rng.normal(size=(2, steps, 4, 4))
    quu = a @ a.transpose(0, 1, 3, 2) + 4 * np.eye(4)
    b = rng.normal(size=(steps, 4, 4))
    sigma_t = b @ b.transpose(0, 2, 1) + np.eye(4) * np.array([0.5, 2.0, 8.0])[:, None, None]
    kl = kl_controller_to_policy(mu_p, quu, mu_pi, sigma_t)
    for m in range(2):
        for t in range(steps):
            sigma_p, inv_pi = np.linalg.inv(quu[m, t]), np.linalg.inv(sigma_t[t])
            d = mu_pi[m, t] - mu_p[m, t]
            closed = 0.5 * (np.trace(inv_pi @ sigma_p) + d @ inv_pi @ d - 4
                            + np.log(np.linalg.det(sigma_t[t]) / np.linalg.det(sigma_p)))
            assert kl[m, t] == pytest.approx(closed, rel=1e-10)
