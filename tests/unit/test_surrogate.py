"""The policy terms −ν log π̂(u|x) − uᵀλ of eq. (3) and (5) (training/surrogate.py).

Gradients, l_uu and l_ux are exact and checked by central differences in the error state
(x ⊕ δ as in tests/unit/test_cost.py); l_xx is Gauss–Newton, exact where the residual is zero
and with the attitude linear (checked at a level attitude).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.expansion import CostSum
from groundstation.trackingcost import TrackingCost
from tests.unit.test_cost import (
    fd_control_gradient,
    fd_state_gradient,
    fd_state_hessian,
    random_trajectory,
)
from training.surrogate import PolicyTerm, policy_features

STEPS = 6


def random_term(steps=STEPS, seed=1, nu_scale=1.0):
    """A π̂ with random gains, SPD covariances and duals."""
    rng = np.random.default_rng(seed)
    K = rng.normal(scale=5.0, size=(steps, 4, 12))
    k = 790.0 + rng.normal(scale=10.0, size=(steps, 4))
    A = rng.normal(size=(steps, 4, 4))
    S = A @ np.swapaxes(A, 1, 2) + 0.5 * np.eye(4)
    nu = nu_scale * rng.uniform(0.01, 2.0, steps)
    lam = rng.normal(size=(steps, 4))
    return PolicyTerm.from_policy(K, k, S, nu, lam), (K, k, S, nu, lam)


def test_value_is_nu_times_the_gaussian_negative_log_likelihood_minus_lambda_u():
    term, (K, k, S, nu, lam) = random_term()
    X, U = random_trajectory(STEPS, seed=3)
    y = policy_features(X[:-1])
    values = term.value(X, U)
    for t in range(STEPS):
        r = U[t] - K[t] @ y[t] - k[t]
        nll = 0.5 * r @ np.linalg.solve(S[t], r) + 0.5 * math.log(
            np.linalg.det(2 * math.pi * S[t]))
        assert values[t] == pytest.approx(nu[t] * nll - lam[t] @ U[t], rel=1e-9)
    assert values[-1] == 0.0


def test_features_are_position_velocity_rotation_vector_and_rates():
    X, _ = random_trajectory(2, seed=4)
    y = policy_features(X)
    assert np.array_equal(y[:, 0:6], X[:, 0:6])
    assert np.array_equal(y[:, 9:12], X[:, 10:13])
    for t in range(3):
        q = X[t, 6:10] * (1 if X[t, 6] >= 0 else -1)
        angle = 2 * math.atan2(np.linalg.norm(q[1:]), q[0])
        assert np.linalg.norm(y[t, 6:9]) == pytest.approx(angle, rel=1e-9)
        assert np.allclose(y[t, 6:9] / angle, q[1:] / np.linalg.norm(q[1:]))


@pytest.mark.parametrize("t", [0, 3, 5])
def test_gradients_match_finite_differences(t):
    term, _ = random_term()
    X, U = random_trajectory(STEPS, seed=5, attitude_scale=0.3)
    e = term.expand(X, U)
    assert np.allclose(e.l, term.value(X, U))
    assert np.allclose(e.lu[t], fd_control_gradient(term, X, U, t), rtol=1e-6, atol=1e-6)
    assert np.allclose(e.lx[t], fd_state_gradient(term, X, U, t), rtol=1e-5, atol=1e-4)


def test_control_hessians_are_exact():
    term, _ = random_term()
    X, U = random_trajectory(STEPS, seed=6)
    e = term.expand(X, U)
    t, h = 2, 1e-3
    for i in range(4):
        Up, Um = U.copy(), U.copy()
        Up[t, i] += h
        Um[t, i] -= h
        d_lu = (term.expand(X, Up).lu[t] - term.expand(X, Um).lu[t]) / (2 * h)
        assert np.allclose(e.luu[t][:, i], d_lu, rtol=1e-6, atol=1e-6)
        d_lx = (term.expand(X, Up).lx[t] - term.expand(X, Um).lx[t]) / (2 * h)
        assert np.allclose(e.lux[t][i], d_lx, rtol=1e-5, atol=1e-5)


def test_state_hessian_is_exact_at_zero_residual_and_level_attitude():
    term, (K, k, S, nu, lam) = random_term()
    X, U = random_trajectory(STEPS, seed=7)
    X[:, 6:10] = [1.0, 0.0, 0.0, 0.0]
    y = policy_features(X[:-1])
    U = np.einsum("tij,tj->ti", K, y) + k  # r = 0
    e = term.expand(X, U)
    H = fd_state_hessian(term, X, U, 1)
    assert np.allclose(e.lxx[1], H, rtol=1e-3, atol=1e-3 * np.abs(H).max())
    assert np.all(np.linalg.eigvalsh(e.lxx[1]) > -1e-9)


def test_zero_nu_leaves_only_the_dual_term():
    term, (K, k, S, nu, lam) = random_term(nu_scale=0.0)
    X, U = random_trajectory(STEPS, seed=8)
    e = term.expand(X, U)
    assert np.allclose(e.lu, -lam)
    assert np.all(e.luu == 0) and np.all(e.lxx == 0) and np.all(e.lux == 0)


def test_window_is_the_slice_and_adds_to_the_tracking_cost():
    term, _ = random_term(steps=10)
    X, U = random_trajectory(4, seed=9)
    window = term.window(3, 4)
    full_X = np.zeros((11, 13))
    full_X[:, 6] = 1.0
    full_X[3:8] = X
    full_U = np.full((10, 4), 790.0)
    full_U[3:7] = U
    assert np.allclose(window.value(X, U)[:-1], term.value(full_X, full_U)[3:7])
    tracking = TrackingCost(X, np.tile(0.01 * np.eye(12), (5, 1, 1)))
    total = CostSum([tracking, window])
    assert np.allclose(total.expand(X, U).lu, window.expand(X, U).lu)
    with pytest.raises(ValueError, match="no window"):
        term.window(8, 4)


def test_rejects_bad_input():
    _, (K, k, S, nu, lam) = random_term()
    with pytest.raises(ValueError, match="K has shape"):
        PolicyTerm.from_policy(K[:, :, :11], k, S, nu, lam)
    bad = lam.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="lam is not finite"):
        PolicyTerm.from_policy(K, k, S, nu, bad)
    with pytest.raises(ValueError, match="nu must be"):
        PolicyTerm.from_policy(K, k, S, -nu, lam)
    with pytest.raises(np.linalg.LinAlgError):
        PolicyTerm.from_policy(K, k, -S, nu, lam)
