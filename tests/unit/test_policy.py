"""The policy step: the weighted loss is the KL of docs/decisions.md §1, Σ_π is its minimizer, the
network fits, weights and normalization work, outputs are clamped, checkpoints round-trip."""

import numpy as np
import pytest
import torch
from scipy.stats import multivariate_normal

from flightstack.core.errors import ConfigError
from flightstack.core.layout import OBSERVATION
from training import policy as pl


def spd(rng, n=4, scale=1.0, count=None):
    """Random symmetric positive definite matrices, well conditioned."""
    shape = (n, n) if count is None else (count, n, n)
    a = rng.normal(size=shape)
    return scale * (a @ np.swapaxes(a, -1, -2) + n * np.eye(n))


def raw_observations(rng, count):
    """Observations in their own units: ranges 0..5 m (beam 29 never sees anything), velocity
    ±3 m/s, a small-tilt unit quaternion with w ≥ 0, body rates ±1 rad/s."""
    o = np.empty((count, OBSERVATION.size))
    o[:, OBSERVATION.ranges] = rng.uniform(0.3, 5.0, (count, 30))
    o[:, 29] = 5.0
    o[:, OBSERVATION.v_ned] = rng.uniform(-3.0, 3.0, (count, 3))
    q = np.column_stack([np.ones(count), rng.normal(0, 0.1, (count, 3))])
    o[:, OBSERVATION.q_wxyz] = q / np.linalg.norm(q, axis=1, keepdims=True)
    o[:, OBSERVATION.w_frd] = rng.uniform(-1.0, 1.0, (count, 3))
    return o


def smooth_targets(o):
    """A smooth map from raw observations to rotor speeds near hover (rad/s)."""
    near = 5.0 - o[:, 0:15].mean(axis=1)
    v, w = o[:, OBSERVATION.v_ned], o[:, OBSERVATION.w_frd]
    collective = 790.0 + 40.0 * np.tanh(0.5 * v[:, 2]) + 10.0 * near
    return collective[:, None] + np.column_stack(
        [30 * w[:, 0], -30 * w[:, 0], 20 * np.sin(v[:, 0]), -20 * np.sin(v[:, 1])])


def fitted_network(o, u, seed=0):
    network = pl.PolicyNetwork((40, 40), seed=seed)
    network.fit_normalization(o, u)
    return network


# ---- the loss is the KL (docs/decisions.md §1) ---------------------------------------------------

def kl_policy_to_controller(mu_pi, sigma_pi, mu_p, precision) -> float:
    """Exact KL(π ‖ p̃) of π = N(μ_π, Σ_π) from p̃ = N(μ_p, P⁻¹) (docs/decisions.md §1), one sample:
    ½[tr(PΣ_π) + dᵀPd − dU − log|P| − log|Σ_π|], d = μ_π − μ_p."""
    d = mu_pi - mu_p
    return 0.5 * (np.trace(precision @ sigma_pi) + d @ precision @ d - len(d)
                  - np.linalg.slogdet(precision)[1] - np.linalg.slogdet(sigma_pi)[1])


def test_weighted_loss_is_the_kl_up_to_a_constant():
    rng = np.random.default_rng(0)
    quu, g, sigma = spd(rng, scale=1e-3), 800 + rng.normal(0, 20, 4), spd(rng, scale=30.0)
    gaps = []
    for _ in range(20):
        mu_pi = 800 + rng.normal(0, 50, 4)
        loss = pl.weighted_loss(torch.tensor(mu_pi[None]), torch.tensor(g[None]),
                                torch.tensor(quu[None]), torch.ones(1)).item()
        expansion = loss + 0.5 * np.trace(quu @ sigma) - 0.5 * np.linalg.slogdet(sigma)[1]
        gaps.append(kl_policy_to_controller(mu_pi, sigma, g, quu) - expansion)
    assert np.ptp(gaps) < 1e-9
    assert gaps[0] == pytest.approx(-0.5 * (4 + np.linalg.slogdet(quu)[1]), rel=1e-9)


def test_exact_kl_matches_monte_carlo():
    rng = np.random.default_rng(1)
    mu_pi, mu_p = rng.normal(0, 1, 4), rng.normal(0, 1, 4)
    sigma, precision = spd(rng, scale=0.1), spd(rng, scale=0.2)
    x = rng.multivariate_normal(mu_pi, sigma, 200_000)
    log_ratio = (multivariate_normal(mu_pi, sigma).logpdf(x)
                 - multivariate_normal(mu_p, np.linalg.inv(precision)).logpdf(x))
    kl = kl_policy_to_controller(mu_pi, sigma, mu_p, precision)
    assert kl == pytest.approx(log_ratio.mean(), abs=4 * log_ratio.std() / np.sqrt(len(x)))


def test_targets_absorb_the_dual_term():
    """ν KL(π‖p) + λᵀμ_π = ν (dᵀP d)/2 at d = μ* − μ_π, plus a constant (derived form,
    docs/decisions.md §8)."""
    rng = np.random.default_rng(2)
    quu, mu_p, lam, nu = spd(rng, scale=1e-3), 800 + rng.normal(0, 20, 4), rng.normal(0, 1, 4), 0.02
    data = pl.policy_targets(mu_p[None], quu[None], nu, lam[None])
    assert data.weight.tolist() == [1.0]
    sigma = np.eye(4)
    gaps = []
    for _ in range(10):
        mu_pi = 800 + rng.normal(0, 50, 4)
        objective = nu * kl_policy_to_controller(mu_pi, sigma, mu_p, quu) + lam @ mu_pi
        loss = pl.weighted_loss(torch.tensor(mu_pi[None]), torch.tensor(data.target),
                                torch.tensor(data.precision), torch.ones(1)).item()
        gaps.append(objective - nu * loss)
    assert np.ptp(gaps) < 1e-9 * np.abs(gaps).max()


def test_targets_broadcast_duals_over_samples():
    rng = np.random.default_rng(3)
    mu_p = 800 + rng.normal(0, 20, (3, 5, 4))
    quu = spd(rng, scale=1e-3, count=15).reshape(3, 5, 4, 4)
    nu, lam = rng.uniform(0.01, 0.02, 5), rng.normal(0, 1, (5, 4))
    data = pl.policy_targets(mu_p, quu, nu, lam)
    assert data.target.shape == (15, 4) and data.precision.shape == (15, 4, 4)
    j, t = 2, 3
    expected = mu_p[j, t] - np.linalg.solve(nu[t] * quu[j, t], lam[t])
    assert np.allclose(data.target[j * 5 + t], expected, rtol=1e-12)
    with pytest.raises(ValueError, match="ν must be > 0"):
        pl.policy_targets(mu_p, quu, np.zeros(5), lam)
    bad = quu.copy()
    bad[1, 2] = -np.eye(4)
    with pytest.raises(ValueError, match="sample 7 is not symmetric positive definite"):
        pl.policy_targets(mu_p, bad, nu, lam)


def test_weights_are_normalized_as_gps():
    """Σν = S already; the robust median of the nonzero ones is 0.75; clip at 1.5; / 0.75."""
    nu = np.array([0.5, 0.5, 0.5, 2.5, 0.0, 1.0, 2.0])
    expected = np.array([0.5, 0.5, 0.5, 1.5, 0.0, 1.0, 1.5]) / 0.75
    assert np.allclose(pl.normalized_weights(nu), expected, rtol=1e-12)
    assert np.allclose(pl.normalized_weights(3.7 * nu), expected, rtol=1e-12)
    with pytest.raises(ValueError):
        pl.normalized_weights(np.zeros(3))


# ---- Σ_π (docs/decisions.md §1) ------------------------------------------------------------------

def covariance_objective(sigma, precision, nu):
    """Σ ν [½tr(PΣ) − ½log|Σ|]."""
    return float(np.sum(nu * (0.5 * np.einsum("sij,ji->s", precision, sigma)
                              - 0.5 * np.linalg.slogdet(sigma)[1])))


def test_policy_covariance_is_the_minimizer():
    rng = np.random.default_rng(4)
    precision, nu = spd(rng, scale=1e-3, count=30), rng.uniform(0.005, 0.04, 30)
    sigma = pl.policy_covariance(precision, nu)
    best = covariance_objective(sigma, precision, nu)
    for _ in range(50):
        e = rng.normal(size=(4, 4))
        perturbed = sigma + 1e-2 * np.linalg.norm(sigma) * (e + e.T) / 2
        if np.all(np.linalg.eigvalsh(perturbed) > 0):
            assert covariance_objective(perturbed, precision, nu) > best
    diag = pl.policy_covariance(precision, nu, diagonal=True)
    assert np.count_nonzero(diag - np.diag(np.diag(diag))) == 0
    best_diag = covariance_objective(diag, precision, nu)
    assert best_diag > best
    for _ in range(20):
        perturbed = diag * np.diag(np.exp(rng.normal(0, 0.05, 4)))
        assert covariance_objective(perturbed, precision, nu) > best_diag


# ---- the network -----------------------------------------------------------------------------

def test_normalization_is_inside_the_network():
    rng = np.random.default_rng(5)
    o = raw_observations(rng, 500)
    u = smooth_targets(o)
    network = fitted_network(o, u)
    assert np.allclose(network.observation_mean.numpy(), o.mean(0), rtol=1e-6)
    assert network.observation_scale[29].item() == pytest.approx(1e3)
    assert np.allclose(network.action_scale.numpy(), u.std(0), rtol=1e-6)
    state = pl.network_arrays(network)
    probe = raw_observations(rng, 3)
    h = (probe - state["observation_mean"]) * state["observation_scale"]
    for i in (0, 2):
        h = np.maximum(h @ state[f"body.{i}.weight"].T + state[f"body.{i}.bias"], 0.0)
    n = h @ state["body.4.weight"].T + state["body.4.bias"]
    expected = state["action_mean"] + state["action_scale"] * n
    assert np.allclose(pl.predict(network, probe), expected, rtol=1e-5)
    with pytest.raises(RuntimeError, match="already fitted"):
        network.fit_normalization(o, u)


def test_training_fits_a_smooth_function_of_raw_observations():
    rng = np.random.default_rng(6)
    o, o_test = raw_observations(rng, 2000), raw_observations(rng, 200)
    u = smooth_targets(o)
    precision = spd(rng, scale=1e-3, count=len(o))
    weight = np.ones(len(o))
    network = fitted_network(o, u)
    before = pl.dataset_loss(network, o, u, precision, weight)
    calls = []
    threads = torch.get_num_threads()
    loss = pl.train_policy(network, o, u, precision, weight, batches=4000, seed=1,
                           progress=lambda done, total, batch_loss: calls.append((done, total)))
    assert loss < 0.01 * before
    rms = np.sqrt(np.mean((pl.predict(network, o_test) - smooth_targets(o_test)) ** 2))
    assert rms < 5.0, rms  # the targets' std is 30 rad/s
    assert calls == [(d, 4000) for d in range(500, 4001, 500)]
    assert torch.get_num_threads() == threads


def test_a_zero_weight_sample_does_not_pull_the_fit():
    rng = np.random.default_rng(7)
    o = raw_observations(rng, 400)
    u = smooth_targets(o)
    precision = spd(rng, scale=1e-3, count=len(o))
    outlier = u.copy()
    outlier[0] += 250.0
    fits = {}
    for name, target, w0 in [("zero", u, 0.0), ("zero_outlier", outlier, 0.0),
                             ("weighted_outlier", outlier, 20.0)]:
        weight = np.ones(len(o))
        weight[0] = w0
        network = fitted_network(o, u)
        pl.train_policy(network, o, target, precision, weight, batches=1500, seed=2)
        fits[name] = pl.predict(network, o[:1])[0]
    assert np.array_equal(fits["zero"], fits["zero_outlier"])
    assert np.mean(fits["weighted_outlier"] - fits["zero"]) > 50.0


def test_explicit_gradients_match_autograd_on_the_weighted_loss():
    """train_policy's batch loss (Cholesky form ½‖c − M n‖²) and its hand-written backward
    pass equal weighted_loss of the unclamped network and autograd's gradients."""
    rng = np.random.default_rng(8)
    o = raw_observations(rng, 50)
    u = smooth_targets(o)
    precision, weight = spd(rng, scale=1e-3, count=50), rng.uniform(0, 2, 50)
    weight[3] = 0.0
    network = pl.PolicyNetwork((40, 30, 20), seed=4)
    network.fit_normalization(o, u)
    with torch.no_grad():
        for layer in network.body[::2]:
            layer.bias.normal_(0, 0.1)
        network.body[-1].weight.normal_(0, 0.3)
    target = u + rng.normal(0, 30, u.shape)
    mu = network.unclamped(torch.tensor(o, dtype=torch.float32)).double()
    loss = pl.weighted_loss(mu, torch.tensor(target), torch.tensor(precision),
                            torch.tensor(weight))
    loss.backward()
    layers = list(network.body[::2])
    weights = [(layer.weight.detach(), layer.bias.detach()) for layer in layers]
    grads = [(torch.empty_like(w), torch.empty_like(b)) for w, b in weights]
    packed = pl._packed_samples(network, o, target, precision, weight)
    batch_loss = pl._loss_and_gradients(packed, weights, grads)
    assert batch_loss.item() == pytest.approx(loss.item(), rel=1e-4)
    for layer, (grad_w, grad_b) in zip(layers, grads, strict=True):
        for mine, reference in ((grad_w, layer.weight.grad), (grad_b, layer.bias.grad)):
            scale = reference.abs().max().item()
            assert scale > 0
            assert torch.allclose(mine, reference, rtol=1e-3, atol=1e-4 * scale)


def test_outputs_are_clamped_to_the_rotor_range():
    rng = np.random.default_rng(9)
    o = raw_observations(rng, 100)
    network = fitted_network(o, smooth_targets(o))
    assert (pl.ROTOR_MIN_RAD_S, pl.ROTOR_MAX_RAD_S) == (100.0, 1100.0)
    with torch.no_grad():
        network.body[4].weight.normal_(0, 200.0)
    raw = network.unclamped(torch.tensor(o, dtype=torch.float32)).detach().numpy()
    clamped = pl.predict(network, o)
    assert raw.min() < 100.0 and raw.max() > 1100.0
    assert np.array_equal(clamped, np.clip(raw, 100.0, 1100.0))


def test_training_is_seeded_and_checkpoints_round_trip():
    rng = np.random.default_rng(10)
    o = raw_observations(rng, 300)
    u, precision = smooth_targets(o), spd(rng, scale=1e-3, count=300)
    runs = []
    for _ in range(2):
        network = fitted_network(o, u, seed=3)
        pl.train_policy(network, o, u, precision, np.ones(300), batches=200, seed=4)
        runs.append(network)
    a, b = (pl.network_arrays(n) for n in runs)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    restored = pl.network_from_arrays(a, (40, 40), "ckpt.npz")
    assert np.array_equal(pl.predict(restored, o), pl.predict(runs[0], o))
    assert bool(restored.fitted)
    with pytest.raises(ConfigError, match=r"ckpt.npz: network fields missing \['action_mean'\]"):
        pl.network_from_arrays({k: v for k, v in a.items() if k != "action_mean"}, (40, 40),
                               "ckpt.npz")
    with pytest.raises(ConfigError, match="'body.0.weight' has shape"):
        pl.network_from_arrays({**a, "body.0.weight": np.zeros((40, 39))}, (40, 40), "ckpt.npz")
    with pytest.raises(RuntimeError, match="fit_normalization first"):
        pl.train_policy(pl.PolicyNetwork(), o, u, precision, np.ones(300), batches=1)


def test_non_finite_training_data_is_refused_naming_it():
    """One NaN would turn every weight NaN; it is an error at the policy step, naming the
    array and the sample."""
    rng = np.random.default_rng(0)
    o = rng.normal(size=(20, OBSERVATION.size))
    u = 790.0 + rng.normal(size=(20, 4))
    o[7, 3] = np.nan
    net = pl.PolicyNetwork((8,), seed=0)
    with pytest.raises(ValueError, match=r"o has non-finite entries \(row 7\)"):
        net.fit_normalization(o, u)
    o[7, 3] = 0.0
    net.fit_normalization(o, u)
    precision = np.tile(np.eye(4), (20, 1, 1))
    weight = np.ones(20)
    weight[4] = np.nan
    with pytest.raises(ValueError, match="precision and weight must be finite"):
        pl.train_policy(net, o, u, precision, weight, batches=1)
    target = u.copy()
    target[2, 1] = np.inf
    with pytest.raises(ValueError, match=r"target has non-finite entries \(row 2\)"):
        pl.train_policy(net, o, target, precision, np.ones(20), batches=1)
    with pytest.raises(ValueError, match="finite"):
        pl.normalized_weights([0.01, np.nan, 0.02])


def test_the_input_std_floor_bounds_the_scale_of_inputs_the_data_barely_vary():
    rng = np.random.default_rng(4)
    o = rng.normal(0.0, 1.0, (200, OBSERVATION.size))
    o[:, OBSERVATION.q_wxyz] *= 1e-3  # e.g. every run flew north: q barely varies
    u = smooth_targets(o)
    plain = fitted_network(o, u)
    floored = pl.PolicyNetwork((40, 40), seed=0)
    floored.fit_normalization(o, u, pl.observation_std_floor(1.0, 0.5, 0.05, 0.5))
    q = OBSERVATION.q_wxyz
    assert np.all(plain.observation_scale.numpy()[q] > 100.0)  # 1/std: about 1000
    np.testing.assert_allclose(floored.observation_scale.numpy()[q], 1 / 0.05)
    std = o.std(axis=0)
    ranges = OBSERVATION.ranges
    np.testing.assert_allclose(floored.observation_scale.numpy()[ranges],
                               1 / np.maximum(std[ranges], 1.0))
