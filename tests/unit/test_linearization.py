"""The linearized policy π̂ and its GMM prior (training/gmm.py, linearization.py, policyprior.py;
docs/algorithm.md §3).

Synthetic linear-Gaussian policies with known K, k, S stand in for the trained network:
y ~ N(m_t, C) with 12 features, u = K y + k + noise with 4 rotor speeds near 600 rad/s.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from flightstack.core.errors import ConfigError
from training.gmm import GaussianMixture
from training.linearization import PolicyLinearization, fit_linearization
from training.policyprior import PolicyPrior, PriorSettings, cluster_count

DX, DU = 12, 4
"""Feature and action sizes of the project's π̂ (error state, rotor speeds)."""
U_HOVER_RAD_S = 600.0
"""A rotor-speed offset of the size the vehicle hovers at: exercises the centered statistics."""


def spd(rng, n, scale):
    """A well-conditioned random covariance with eigenvalues of order ``scale``."""
    a = rng.normal(size=(n, n))
    return scale * (a @ a.T / n + 0.5 * np.eye(n))


def linear_policy(rng, noise_scale=0.01):
    """True gains (DU, DX), offsets (DU,) and noise covariance (DU, DU) of a policy."""
    gains = rng.normal(0.0, 1.0, (DU, DX))
    offsets = U_HOVER_RAD_S + rng.normal(0.0, 10.0, DU)
    return gains, offsets, spd(rng, DU, noise_scale)


def draw(rng, n, means, cov_y, gains, offsets, cov_u):
    """y (n, T, DX) ~ N(means[t], cov_y) and u = K y + k + N(0, cov_u), (n, T, DU)."""
    horizon = means.shape[0]
    y = means[None] + rng.multivariate_normal(np.zeros(DX), cov_y, (n, horizon))
    u = y @ gains.T + offsets + rng.multivariate_normal(np.zeros(DU), cov_u, (n, horizon))
    return y, u


def fitted_gmm(y, u, seed):
    """A GMM over the joint points [y; u] of all samples and steps, K per docs/algorithm.md §3.2."""
    points = np.concatenate([y, u], axis=2).reshape(-1, DX + DU)
    gmm = GaussianMixture(np.random.default_rng(seed))
    gmm.fit(points, cluster_count(points.shape[0], 20, 50))
    return gmm


# ---- the fit recovers a known policy ------------------------------------------------------

def test_fit_recovers_a_linear_gaussian_policy():
    rng = np.random.default_rng(3)
    n, horizon = 50, 5
    cov_y = spd(rng, DX, 1.0)
    means = rng.normal(0.0, 1.0, (horizon, DX))
    gains, offsets, cov_u = linear_policy(rng)
    y, u = draw(rng, n, means, cov_y, gains, offsets, cov_u)
    gmm = fitted_gmm(y, u, seed=3)

    lin = fit_linearization(y, u, np.zeros((DU, DU)), gmm)

    # Tolerances: 5 standard errors of least squares with N samples and DX + 1 regressors.
    # SE(K_ij) = sqrt(S_ii (C⁻¹)_jj / (N − DX − 1)); SE(k_i) adds the offset's leverage at the
    # mean m_t, sqrt(S_ii (1 + m_tᵀC⁻¹m_t) / (N − DX − 1)). The prior is worth one sample
    # (strength 1) and agrees with the data, so it does not bias them beyond that.
    dof = n - DX - 1
    precision_y = np.linalg.inv(cov_y)
    se_gain = np.sqrt(np.diag(cov_u)[:, None] * np.diag(precision_y)[None, :] / dof)
    leverage = 1.0 + np.einsum("ti,ij,tj->t", means, precision_y, means)
    se_offset = np.sqrt(np.diag(cov_u)[None, :] * leverage[:, None] / dof)
    assert lin.K.shape == (horizon, DU, DX)
    assert np.all(np.abs(lin.K - gains) < 5.0 * se_gain)
    assert np.all(np.abs(lin.k - offsets) < 5.0 * se_offset)

    # S: the weights 1/N make Σ the maximum-likelihood covariance, whose residual part is
    # biased low by (N − DX − 1)/N = 0.74 (the regression uses up DX + 1 dof). Averaged over
    # the 5 steps, its sampling error (Wishart, 5·37 dof) is about 10 %; 0.3 is 3 of those.
    expected = dof / n * cov_u
    error = np.linalg.norm(lin.S.mean(axis=0) - expected) / np.linalg.norm(expected)
    assert error < 0.3
    assert np.all(np.linalg.eigvalsh(lin.S) > 0.0)

    sigma_pi = np.diag([4.0, 3.0, 2.0, 1.0])
    with_policy_noise = fit_linearization(y, u, sigma_pi, gmm)
    assert np.allclose(with_policy_noise.S - lin.S, sigma_pi, atol=1e-9)
    assert np.allclose(with_policy_noise.K, lin.K)


# ---- with few samples the prior matters ----------------------------------------------------

def pool_and_gmm(seed):
    """A GMM fitted on 100 trajectories of one linear policy, and that policy."""
    rng = np.random.default_rng(seed)
    cov_y = spd(rng, DX, 1.0)
    gains, offsets, cov_u = linear_policy(rng, noise_scale=1e-4)
    means = np.zeros((5, DX))
    y, u = draw(rng, 100, means, cov_y, gains, offsets, cov_u)
    return rng, fitted_gmm(y, u, seed), means, cov_y, gains, offsets, cov_u


def test_prior_supplies_the_gains_four_samples_cannot():
    rng, gmm, means, cov_y, gains, offsets, cov_u = pool_and_gmm(seed=5)
    y, u = draw(rng, 4, means, cov_y, gains, offsets, cov_u)
    # Four samples span only 3 directions of the 12-D feature space: alone, they are singular.
    centered = y - y.mean(axis=0)
    assert max(np.linalg.matrix_rank(centered[:, t]) for t in range(5)) == 3

    lin = fit_linearization(y, u, np.zeros((DU, DU)), gmm)
    error = np.linalg.norm(lin.K - gains, axis=(1, 2)) / np.linalg.norm(gains)
    assert np.all(error < 0.02)


def test_prior_pulls_conflicting_samples_toward_the_pool_policy():
    rng, gmm, means, cov_y, gains, offsets, _ = pool_and_gmm(seed=6)
    y = means[None] + rng.multivariate_normal(np.zeros(DX), cov_y, (4, 5))
    u = np.broadcast_to(offsets + 5.0, (4, 5, DU)).copy()  # these samples say K = 0
    distance = {}
    for strength in (1e-3, 1.0, 1e3):
        lin = fit_linearization(y, u, np.zeros((DU, DU)), gmm, strength=strength)
        distance[strength] = np.max(np.linalg.norm(lin.K - gains, axis=(1, 2)))
        assert np.allclose(lin.mean(2, y[:, 2].mean(axis=0)), u[0, 2])  # the mean stays μ̂
    assert distance[1e3] < distance[1.0] < distance[1e-3]
    assert distance[1e3] < 0.3 * np.linalg.norm(gains)


# ---- errors --------------------------------------------------------------------------------

def small_problem(seed=0, n=4):
    rng, gmm, means, cov_y, gains, offsets, cov_u = pool_and_gmm(seed)
    y, u = draw(rng, n, means, cov_y, gains, offsets, cov_u)
    return y, u, gmm


def test_one_sample_is_an_error():
    y, u, gmm = small_problem()
    with pytest.raises(ValueError, match="at least 2 samples.*N = 1"):
        fit_linearization(y[:1], u[:1], np.zeros((DU, DU)), gmm)


@pytest.mark.parametrize("name", ["y", "mu_pi", "sigma_pi"])
def test_non_finite_input_is_an_error_naming_the_array(name):
    y, u, gmm = small_problem()
    arrays = {"y": y, "mu_pi": u, "sigma_pi": np.eye(DU)}
    arrays[name] = arrays[name].copy()
    arrays[name].flat[3] = np.nan
    with pytest.raises(ValueError, match=f"^{name} has non-finite"):
        fit_linearization(arrays["y"], arrays["mu_pi"], arrays["sigma_pi"], gmm)


def test_prior_update_rejects_nan():
    y, u, _ = small_problem()
    u[1, 2, 3] = np.inf
    prior = PolicyPrior(PriorSettings(), np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"^mu_pi has non-finite.*\(1, 2, 3\)"):
        prior.update(y, u)


def test_settings_are_validated():
    with pytest.raises(ConfigError, match="max_samples"):
        PriorSettings(max_samples=0)
    with pytest.raises(ConfigError, match="strength"):
        PriorSettings(strength=-1.0)


# ---- the GMM -------------------------------------------------------------------------------

def two_blobs(rng, n_each=300):
    """Two well-separated 2-D clusters: means (±5, 1), different covariances."""
    a = rng.multivariate_normal([-5.0, 1.0], [[1.0, 0.3], [0.3, 0.5]], n_each)
    b = rng.multivariate_normal([5.0, 1.0], [[0.4, -0.1], [-0.1, 1.5]], n_each)
    return a, b


def test_em_log_likelihood_never_decreases_and_is_the_true_one():
    rng = np.random.default_rng(11)
    a, b = two_blobs(rng)
    points = np.concatenate([a, b, rng.normal(0.0, 3.0, (200, 2))])
    gmm = GaussianMixture(np.random.default_rng(1))
    gmm.fit(points, 5)
    history = np.array(gmm.log_likelihoods)
    assert len(history) > 3  # EM ran several M-steps from the random initialization
    assert np.all(np.diff(history) >= 0.0)
    density = sum(w * multivariate_normal(mu, cov).pdf(points)
                  for w, mu, cov in zip(gmm.weights, gmm.means, gmm.covariances, strict=True))
    assert history[-1] == pytest.approx(np.log(density).sum(), rel=1e-10)


def test_em_finds_two_separated_clusters():
    a, b = two_blobs(np.random.default_rng(12))
    gmm = GaussianMixture(np.random.default_rng(2))
    gmm.fit(np.concatenate([a, b]), 2)
    order = np.argsort(gmm.means[:, 0])
    # Sampling error of a mean of 300 points with σ ≤ 1.3 is < 0.08; 0.25 is 3 of those.
    assert np.allclose(gmm.means[order], [a.mean(axis=0), b.mean(axis=0)], atol=1e-3)
    assert np.allclose(gmm.means[order], [[-5.0, 1.0], [5.0, 1.0]], atol=0.25)
    assert np.allclose(gmm.weights, 0.5, atol=1e-3)
    assert np.allclose(gmm.covariances[order[0]], np.cov(a.T, bias=True) + 1e-6 * np.eye(2),
                       atol=1e-3)

    resp = gmm.mean_responsibilities(np.stack([a[:50], np.concatenate([a[:25], b[:25]])]))
    assert resp.shape == (2, 2)
    assert np.allclose(resp[0][order], [1.0, 0.0], atol=1e-6)
    assert np.allclose(resp[1][order], [0.5, 0.5], atol=1e-6)


def test_prior_moments_and_weights_follow_reference_3_4():
    a, b = two_blobs(np.random.default_rng(13))
    gmm = GaussianMixture(np.random.default_rng(3))
    gmm.fit(np.concatenate([a, b]), 2)
    query = np.concatenate([a[:10], b[:30]])  # responsibilities ≈ (1/4, 3/4)
    mu0, phi, m, n0 = gmm.prior(query, strength=2.0)
    w = gmm.mean_responsibilities(query)
    spread = gmm.means - mu0
    phi_hat = np.einsum("k,kde->de", w, gmm.covariances + spread[:, :, None] * spread[:, None])
    assert np.allclose(mu0, w @ gmm.means)
    assert np.allclose(phi, 2.0 * phi_hat)
    assert m == 2.0
    assert n0 == pytest.approx(2.0 * (600 - 2 - 2) / 600)


def test_em_warm_starts_when_the_cluster_count_is_unchanged():
    a, b = two_blobs(np.random.default_rng(14))
    points = np.concatenate([a, b])
    gmm = GaussianMixture(np.random.default_rng(4))
    gmm.fit(points, 3)
    converged = gmm.log_likelihoods[-1]
    gmm.fit(points, 3)
    assert gmm.log_likelihoods[0] == pytest.approx(converged, rel=1e-12)
    gmm.fit(points, 4)  # a new K re-initializes from a random assignment
    assert gmm.log_likelihoods[0] < converged - 100.0


@pytest.mark.parametrize(("n_points", "min_samples", "max_clusters", "expected"), [
    (4 * 150, 20, 50, 30),    # one condition of the paper: N = 4, T = 150
    (20 * 150, 20, 50, 50),   # a full pool of 20 trajectories: clipped at max_clusters
    (30, 20, 50, 2),          # too few points: never fewer than 2
    (59, 20, 50, 2),
    (60, 20, 50, 3),          # floor(60 / 20)
    (1000, 40, 20, 20),       # the examples' settings
])
def test_cluster_count_matches_reference_3_2(n_points, min_samples, max_clusters, expected):
    assert cluster_count(n_points, min_samples, max_clusters) == expected


# ---- the prior across iterations -----------------------------------------------------------

def test_pool_keeps_the_newest_max_samples_trajectories():
    rng, _, means, cov_y, gains, offsets, cov_u = pool_and_gmm(seed=7)
    prior = PolicyPrior(PriorSettings(max_samples=5), np.random.default_rng(0))
    y, u = draw(rng, 4, means, cov_y, gains, offsets, cov_u)
    prior.update(y, u)
    assert (prior.n_trajectories, prior.gmm.n_points) == (4, 20)
    prior.update(y[:3], u[:3])
    assert (prior.n_trajectories, prior.gmm.n_points) == (5, 25)
    # The pool is the newest 5: y[2:4] of the first update, then y[:3]. EM keeps the mixture
    # mean Σ mass_k μ_k equal to the mean of the points it was fitted on.
    pool = np.concatenate([np.concatenate([y[2:], y[:3]]), np.concatenate([u[2:], u[:3]])], 2)
    mixture_mean = prior.gmm.weights @ prior.gmm.means
    assert np.allclose(mixture_mean, pool.reshape(-1, DX + DU).mean(axis=0), atol=1e-8)
    prior.update(y[:4], u[:4], mode="replace")
    assert prior.n_trajectories == 4
    with pytest.raises(ValueError, match="mode"):
        prior.update(y, u, mode="append")


def test_prior_fit_is_reproducible_with_the_same_seed():
    rng, _, means, cov_y, gains, offsets, cov_u = pool_and_gmm(seed=8)
    y, u = draw(rng, 8, means, cov_y, gains, offsets, cov_u)
    sigma_pi = 0.1 * np.eye(DU)
    fits = []
    for _ in range(2):
        prior = PolicyPrior(PriorSettings(), np.random.default_rng(42))
        prior.update(y, u)
        prior.update(y + 0.01, u)
        fits.append(prior.fit(y[:4], u[:4], sigma_pi))
    for name in ("K", "k", "S"):
        assert np.array_equal(getattr(fits[0], name), getattr(fits[1], name))


def test_prior_fit_before_update_is_an_error():
    prior = PolicyPrior(PriorSettings(), np.random.default_rng(0))
    with pytest.raises(RuntimeError, match="update"):
        prior.fit(np.zeros((2, 5, DX)), np.zeros((2, 5, DU)), np.eye(DU))


# ---- the container -------------------------------------------------------------------------

def test_linearization_mean_and_cached_precision():
    rng = np.random.default_rng(9)
    gains = rng.normal(size=(3, DU, DX))
    offsets = rng.normal(size=(3, DU))
    covariances = np.stack([spd(rng, DU, 1.0) for _ in range(3)])
    lin = PolicyLinearization(K=gains, k=offsets, S=covariances)
    y = rng.normal(size=(7, DX))
    assert np.allclose(lin.mean(1, y), y @ gains[1].T + offsets[1])
    assert np.allclose(lin.mean(1, y[0]), gains[1] @ y[0] + offsets[1])
    precision = lin.precision()
    assert precision is lin.precision()
    assert np.allclose(precision @ covariances, np.eye(DU), atol=1e-10)
    with pytest.raises(ValueError):
        lin.K[0, 0, 0] = 1.0  # read-only
    with pytest.raises(ValueError, match="must be"):
        PolicyLinearization(K=gains, k=offsets[:2], S=covariances)
