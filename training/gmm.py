"""A Gaussian mixture fitted by EM, and the normal-inverse-Wishart prior it gives a set of
points (docs/algorithm.md §3.3, §3.4; cbfinn/gps utility/gmm.py).

Generic over the dimension: training/linearization.py fits it to joint points [y; u].
Everything is vectorized over points and clusters. Inputs are float64; the mixture is not
scale-normalized, so its regularizers (2e-6 and 1e-6 on the covariance diagonal) are
absolute, in units² of each coordinate.
"""

from __future__ import annotations

import logging
import math
from typing import NamedTuple

import numpy as np

log = logging.getLogger(__name__)

INIT_COVARIANCE_JITTER = 2e-6
"""Added to the diagonal of each cluster covariance at the random initialization (§3.3)."""
M_STEP_COVARIANCE_JITTER = 1e-6
"""Added to the diagonal of each cluster covariance after every M-step (§3.3)."""
SMALL_CLUSTER_MASS = 1e-4
"""A cluster whose mass falls below SMALL_CLUSTER_MASS / K is reset to uniform weights (§3.3)."""
CONVERGENCE_TOLERANCE = 1e-5
"""EM stops when |Δ log-likelihood| < CONVERGENCE_TOLERANCE · |log-likelihood|. gps intends
this test (gmm.py) but writes it without the absolute value, so it never fires for a negative
log-likelihood; here it does, which ends EM early once it has converged."""
LOG_UNDERFLOW = -700.0
"""exp(a) below exp(LOG_UNDERFLOW) ≈ 1e-304 is taken as 0. The responsibilities of far clusters
would otherwise be subnormal floats, which made each M-step about three times slower."""


def finite_array(name: str, array: np.ndarray, ndim: int) -> np.ndarray:
    """``array`` as float64 with ``ndim`` axes; ValueError naming it if not, or if not finite."""
    out = np.asarray(array, dtype=np.float64)
    if out.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} axes, got shape {out.shape}")
    if not np.all(np.isfinite(out)):
        first = tuple(int(i) for i in np.argwhere(~np.isfinite(out))[0])
        raise ValueError(f"{name} has non-finite entries (NaN or inf), the first at index {first}")
    return out


def _exp(a: np.ndarray) -> np.ndarray:
    """exp(a), with 0 where a < LOG_UNDERFLOW (no subnormal results)."""
    return np.exp(a, out=np.zeros_like(a), where=a >= LOG_UNDERFLOW)


def _responsibilities(log_joint: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Responsibilities (P, K) and log Σ_k exp(log_joint) (P,) of log_joint (P, K).

    Log-sum-exp shifted by each row's maximum, so nothing overflows; one exp serves both.
    """
    peak = np.max(log_joint, axis=1, keepdims=True)
    peak[~np.isfinite(peak)] = 0.0
    resp = _exp(log_joint - peak)
    total = resp.sum(axis=1, keepdims=True)
    resp /= total
    with np.errstate(divide="ignore"):
        return resp, (np.log(total) + peak)[:, 0]


class NormalWishartPrior(NamedTuple):
    """Normal-inverse-Wishart prior of docs/algorithm.md §3.4; leading axes follow the queries."""

    mu0: np.ndarray
    """Prior mean (..., D): the responsibility-weighted mean of the cluster means."""
    phi: np.ndarray
    """Prior scatter Φ = m·Φ̂ (..., D, D)."""
    m: float
    """Weight of the prior mean, in samples (= strength)."""
    n0: float
    """Weight of the prior covariance, in samples: strength·(N_g − 2 − D)/N_g."""


class _Centered(NamedTuple):
    """Points about their mean, with their quadratic features (the EM's sufficient statistics).

    Centering keeps the second moments small where the coordinates have large offsets (rotor
    speeds of hundreds of rad/s), so that E[xxᵀ] − μμᵀ and xᵀPx − 2xᵀPμ + μᵀPμ lose no
    precision; the quadratic features turn both into one matrix product each.
    """

    center: np.ndarray
    """Mean of the points (D,)."""
    x: np.ndarray
    """Points minus center (P, D)."""
    quad: np.ndarray
    """x_i x_j for i <= j (P, D(D+1)/2), in the order of np.triu_indices(D)."""


def _centered(points: np.ndarray) -> _Centered:
    """``points`` (P, D) about their mean, with their quadratic features."""
    center = points.mean(axis=0)
    x = points - center
    rows, cols = np.triu_indices(points.shape[1])
    return _Centered(center=center, x=x, quad=x[:, rows] * x[:, cols])


def _unpack_symmetric(packed: np.ndarray, dim: int) -> np.ndarray:
    """(K, D(D+1)/2) upper triangles (np.triu_indices order) as symmetric (K, D, D)."""
    rows, cols = np.triu_indices(dim)
    out = np.empty((packed.shape[0], dim, dim))
    out[:, rows, cols] = packed
    out[:, cols, rows] = packed
    return out


def _pack_for_quadratic_form(matrices: np.ndarray) -> np.ndarray:
    """(K, D, D) symmetric as (K, D(D+1)/2) with off-diagonals doubled, so that
    quad @ packed.T = xᵀ M x for the quadratic features of _Centered."""
    dim = matrices.shape[1]
    rows, cols = np.triu_indices(dim)
    return matrices[:, rows, cols] * np.where(rows == cols, 1.0, 2.0)


def _weighted_moments(data: _Centered, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Means (K, D) and covariances (K, D, D) of the points under column-normalized
    ``weights`` (P, K), i.e. each column sums to 1."""
    offsets = weights.T @ data.x
    second = _unpack_symmetric(weights.T @ data.quad, data.x.shape[1])
    covariances = second - offsets[:, :, None] * offsets[:, None, :]
    return offsets + data.center, covariances


class GaussianMixture:
    """A full-covariance Gaussian mixture fitted by EM, docs/algorithm.md §3.3 (gps utility/gmm.py).

    ``fit`` warm-starts from the current clusters when called again with the same number of
    clusters and dimension; otherwise it initializes from a random hard assignment drawn from
    the Generator given here, so a seeded Generator makes the fit reproducible.
    """

    def __init__(self, rng: np.random.Generator) -> None:
        self._rng = rng
        self._means: np.ndarray | None = None
        self._covariances: np.ndarray | None = None
        self._log_mass: np.ndarray | None = None
        self._n_points = 0
        self._log_likelihoods: tuple[float, ...] = ()

    # -- fitted state -------------------------------------------------------------------------

    @property
    def is_fitted(self) -> bool:
        """Whether ``fit`` has run."""
        return self._means is not None

    def _require_fitted(self) -> None:
        """RuntimeError unless ``fit`` has run."""
        if self._means is None:
            raise RuntimeError("GaussianMixture is not fitted: call fit(points, n_clusters) first")

    @property
    def n_clusters(self) -> int:
        """K, the number of clusters."""
        self._require_fitted()
        return self._means.shape[0]

    @property
    def dim(self) -> int:
        """D, the dimension of a point."""
        self._require_fitted()
        return self._means.shape[1]

    @property
    def n_points(self) -> int:
        """N_g, the number of points of the last fit (sets n₀ of the prior, §3.4)."""
        return self._n_points

    @property
    def means(self) -> np.ndarray:
        """Cluster means (K, D), a copy."""
        self._require_fitted()
        return self._means.copy()

    @property
    def covariances(self) -> np.ndarray:
        """Cluster covariances (K, D, D), a copy."""
        self._require_fitted()
        return self._covariances.copy()

    @property
    def weights(self) -> np.ndarray:
        """Cluster masses (K,), summing to 1."""
        self._require_fitted()
        return np.exp(self._log_mass)

    @property
    def log_likelihoods(self) -> tuple[float, ...]:
        """Total log-likelihood of the data after initialization and after each kept M-step of
        the last fit; the last entry is that of the current clusters."""
        return self._log_likelihoods

    # -- EM -----------------------------------------------------------------------------------

    def fit(self, points: np.ndarray, n_clusters: int, max_iterations: int = 100) -> None:
        """Run EM on ``points`` (P, D) with ``n_clusters`` clusters, docs/algorithm.md §3.3.

        At most ``max_iterations`` M-steps. EM stops when the log-likelihood falls (the
        clusters before that step are kept: the resets and the jitter make EM inexact) or when
        it has converged (CONVERGENCE_TOLERANCE). Needs P > D + 2 so that the prior's n₀ of
        §3.4 is positive, and P >= n_clusters so that every initial cluster has a point.
        """
        points = finite_array("points", points, 2)
        n_points, dim = points.shape
        if not isinstance(n_clusters, int | np.integer) or n_clusters < 1:
            raise ValueError(f"n_clusters must be an integer >= 1, got {n_clusters!r}")
        if n_points <= dim + 2 or n_points < n_clusters:
            raise ValueError(f"GaussianMixture.fit needs more than D + 2 = {dim + 2} points and "
                             f"at least n_clusters = {n_clusters}, got {n_points}")
        data = _centered(points)
        if not (self.is_fitted and self.n_clusters == n_clusters and self.dim == dim):
            self._initialize(data, int(n_clusters))
        self._n_points = n_points
        self._run_em(data, max_iterations)

    def _initialize(self, data: _Centered, n_clusters: int) -> None:
        """Random hard assignment, balanced so that no cluster is empty; uniform masses."""
        n_points, dim = data.x.shape
        labels = self._rng.permutation(n_points) % n_clusters
        one_hot = np.zeros((n_points, n_clusters))
        one_hot[np.arange(n_points), labels] = 1.0
        means, covariances = _weighted_moments(data, one_hot / one_hot.sum(axis=0))
        self._means = means
        self._covariances = covariances + INIT_COVARIANCE_JITTER * np.eye(dim)
        self._log_mass = np.full(n_clusters, -math.log(n_clusters))
        log.debug("GMM initialized: %d clusters on %d points", n_clusters, n_points)

    def _run_em(self, data: _Centered, max_iterations: int) -> None:
        """Alternate M- and E-steps from the current clusters; record the log-likelihoods."""
        resp, log_norm = _responsibilities(self._log_joint(data))
        history = [float(log_norm.sum())]
        for iteration in range(max_iterations):
            kept = (self._means, self._covariances, self._log_mass)
            self._m_step(data, resp)
            resp, log_norm = _responsibilities(self._log_joint(data))
            ll = float(log_norm.sum())
            if ll < history[-1]:
                self._means, self._covariances, self._log_mass = kept
                log.debug("GMM log-likelihood fell at M-step %d; kept the previous clusters",
                          iteration + 1)
                break
            converged = abs(ll - history[-1]) < CONVERGENCE_TOLERANCE * abs(history[-1])
            history.append(ll)
            if converged:
                break
        self._log_likelihoods = tuple(history)
        log.debug("GMM: %d M-steps, log-likelihood %.6g", len(history) - 1, history[-1])

    def _log_joint(self, data: _Centered) -> np.ndarray:
        """log(mass_k · N(point; μ_k, Σ_k)) for each point and cluster, (P, K).

        The squared Mahalanobis distance xᵀPx − 2xᵀPμ + μᵀPμ is one product with the
        quadratic features, clipped at 0 against rounding.
        """
        dim = data.x.shape[1]
        chol = np.linalg.cholesky(self._covariances)
        inv_chol = np.linalg.inv(chol)
        precision = inv_chol.transpose(0, 2, 1) @ inv_chol
        offsets = self._means - data.center
        p_mu = np.einsum("kde,ke->kd", precision, offsets)
        log_joint = data.quad @ _pack_for_quadratic_form(precision).T
        log_joint -= 2.0 * (data.x @ p_mu.T)
        log_joint += np.einsum("kd,kd->k", offsets, p_mu)
        np.maximum(log_joint, 0.0, out=log_joint)  # the squared Mahalanobis distance
        log_joint *= -0.5
        half_log_det = np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)
        log_joint += self._log_mass - half_log_det - 0.5 * dim * math.log(2.0 * math.pi)
        return log_joint

    def _m_step(self, data: _Centered, resp: np.ndarray) -> None:
        """Masses, means and covariances from the responsibilities ``resp`` (P, K)."""
        n_points, dim = data.x.shape
        n_clusters = resp.shape[1]
        counts = resp.sum(axis=0)
        with np.errstate(divide="ignore", invalid="ignore"):
            self._log_mass = np.log(counts / n_points)
            weights = resp / counts
        small = counts / n_points < SMALL_CLUSTER_MASS / n_clusters
        weights[:, small] = 1.0 / n_points
        means, covariances = _weighted_moments(data, weights)
        self._means = means
        self._covariances = covariances + M_STEP_COVARIANCE_JITTER * np.eye(dim)

    # -- queries ------------------------------------------------------------------------------

    def _query(self, points: np.ndarray) -> np.ndarray:
        """``points`` (..., M, D) as finite float64 with this mixture's D."""
        self._require_fitted()
        points = np.asarray(points, dtype=np.float64)
        if points.ndim < 2 or points.shape[-1] != self.dim or points.shape[-2] == 0:
            raise ValueError(f"query points must be (..., M, {self.dim}) with M >= 1, "
                             f"got {points.shape}")
        return finite_array("points", points, points.ndim)

    def mean_responsibilities(self, points: np.ndarray) -> np.ndarray:
        """Responsibilities averaged over the M query points, (..., K) for points (..., M, D).

        docs/algorithm.md §3.4: these are the w_k of the prior at one step.
        """
        points = self._query(points)
        resp, _ = _responsibilities(self._log_joint(_centered(points.reshape(-1, self.dim))))
        return resp.reshape(*points.shape[:-1], self.n_clusters).mean(axis=-2)

    def prior(self, points: np.ndarray, strength: float = 1.0) -> NormalWishartPrior:
        """Normal-inverse-Wishart prior (μ₀, Φ, m, n₀) for query points (..., M, D), §3.4.

        μ₀ = Σ w_k μ_k, Φ̂ = Σ w_k (Σ_k + (μ_k − μ₀)(μ_k − μ₀)ᵀ), m = strength,
        n₀ = strength·(N_g − 2 − D)/N_g, Φ = m·Φ̂.
        """
        if not (math.isfinite(strength) and strength > 0.0):
            raise ValueError(f"strength must be finite and > 0, got {strength!r}")
        w = self.mean_responsibilities(points)
        mu0 = w @ self._means
        spread = self._means - mu0[..., None, :]
        phi_hat = (np.tensordot(w, self._covariances, axes=(-1, 0))
                   + np.einsum("...k,...kd,...ke->...de", w, spread, spread))
        n0 = strength * (self._n_points - 2 - self.dim) / self._n_points
        return NormalWishartPrior(mu0=mu0, phi=strength * phi_hat, m=float(strength), n0=n0)
