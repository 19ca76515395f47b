"""The policy network π_θ(u|o) and its supervised step: paper §IV-C eq. (2), docs/algorithm.md §4.

The policy is N(μ_θ(o), Σ_π): μ_θ a ReLU network (40-40-40-4, paper §V-C) of the onboard
observation (docs/design.md §4) with its input standardization, output scaling and rotor-speed
clamp inside the module (so the exported graph carries them, docs/design.md §5), and Σ_π
state-independent, in closed form. The policy step minimizes
Σ_{i,j,t} ν_t KL(π_θ(u|o_jt) ‖ p(u|x_jt)) + λ_tᵀ E_π[u], which for Gaussians is the weighted
least squares (docs/decisions.md §1)

    Σ ½ w (μ* − μ_θ(o))ᵀ P (μ* − μ_θ(o)),   μ* = μ_p(x) − (ν_t P)⁻¹ λ_t,   w = ν_t,

P the MPC's Q̃uu at the sample (docs/algorithm.md §4.1, docs/decisions.md §8), plus
Σ_π⁻¹ = Σ ν P / Σ ν. Shapes:
o (S, 40), targets and means (S, 4) rad/s, precisions (S, 4, 4) (rad/s)⁻², weights (S,).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping, Sequence
from typing import NamedTuple

import numpy as np
import torch
from torch import nn

from flightstack.core.codec import ROTOR_SPEED_OFFSET_RAD_S, ROTOR_SPEED_SCALE_RAD_S
from flightstack.core.errors import ConfigError
from flightstack.core.layout import CONTROL, OBSERVATION, ObservationLayout
from training.duals import policy_target

ROTOR_MIN_RAD_S = ROTOR_SPEED_OFFSET_RAD_S
"""Lowest rotor speed a motor command maps to (c = 0, docs/design.md §2): the clamp's floor."""
ROTOR_MAX_RAD_S = ROTOR_SPEED_OFFSET_RAD_S + ROTOR_SPEED_SCALE_RAD_S
"""Highest rotor speed a motor command maps to (c = 1); the output clamp's ceiling."""
OBSERVATION_STD_FLOOR = 1e-3
"""Input scale is 1/max(std, this), in each observation's unit (docs/algorithm.md §4.4, gps)."""
def observation_std_floor(ranges_m: float, velocity_m_s: float, attitude: float,
                          body_rate_rad_s: float,
                          layout: ObservationLayout = OBSERVATION) -> np.ndarray:
    """The per-input floor (layout.size,) of fit_normalization from one value per sensor (the
    downward range, if any, gets the laser ranges' floor).

    Standardizing by the data's own spread turns an input the data barely vary (the yaw of
    runs that all fly north: std 0.004 in q_z; a laser beam that rarely sees the obstacle)
    into a huge one as soon as a test flight leaves that narrow band, and the network then
    extrapolates far. A floor in physical units bounds that gain.
    """
    floor = np.full(layout.size, ranges_m)
    floor[OBSERVATION.v_ned] = velocity_m_s
    floor[OBSERVATION.q_wxyz] = attitude
    floor[OBSERVATION.w_frd] = body_rate_rad_s
    return floor


ACTION_STD_FLOOR_RAD_S = 1.0
"""Output scale is max(std of the targets, this): 0.1 % of the rotor-speed range."""
OUTPUT_INIT_STD = 0.01
"""Std of the output layer's initial weights (gps's N(0, 0.01²)): μ_θ starts near the mean
target. Hidden layers start He-normal, std √(2/fan_in), which suits ReLU."""
WEIGHT_DECAY = 5e-3
"""Coefficient of Σ ½‖θ‖² over every weight and bias (docs/algorithm.md §4.2)."""
PROGRESS_EVERY = 500
"""Minibatches between progress callbacks."""
_ROBUST_FLOOR = 1e-2
"""Weights at or below this are left out of the robust median (docs/algorithm.md §4.2, gps)."""
SYMMETRY_RTOL = 1e-6
"""A precision is symmetric when its asymmetry is at most this share of its largest entry."""


class PolicyNetwork(nn.Module):
    """μ_θ(o): standardize o, ReLU MLP, u = u_mean + u_scale ⊙ net, clamp to the rotor range.

    The four normalization vectors are buffers (saved, exported, never trained), set once by
    ``fit_normalization`` from the first iteration's data; until then the network is unfitted.
    """

    def __init__(self, hidden: Sequence[int] = (40, 40), seed: int = 0,
                 layout: ObservationLayout = OBSERVATION):
        """Layers layout.size -> hidden... -> CONTROL.size, initialized from ``seed``."""
        super().__init__()
        self.hidden = tuple(int(h) for h in hidden)
        self.layout = layout
        """The observation the network reads (layout.OBSERVATIONS)."""
        sizes = (layout.size, *self.hidden, CONTROL.size)
        layers: list[nn.Module] = []
        for n_in, n_out in zip(sizes[:-1], sizes[1:], strict=True):
            layers += [nn.Linear(n_in, n_out), nn.ReLU()]
        self.body = nn.Sequential(*layers[:-1])
        self.register_buffer("observation_mean", torch.zeros(layout.size))
        self.register_buffer("observation_scale", torch.ones(layout.size))
        self.register_buffer("action_mean", torch.zeros(CONTROL.size))
        self.register_buffer("action_scale", torch.ones(CONTROL.size))
        self.register_buffer("fitted", torch.tensor(False))
        self._initialize(seed)

    def _initialize(self, seed: int) -> None:
        """He-normal hidden weights, N(0, OUTPUT_INIT_STD²) output weights, zero biases."""
        generator = torch.Generator().manual_seed(seed)
        linears = [m for m in self.body if isinstance(m, nn.Linear)]
        with torch.no_grad():
            for i, layer in enumerate(linears):
                std = OUTPUT_INIT_STD if i == len(linears) - 1 else math.sqrt(
                    2.0 / layer.in_features)
                layer.weight.normal_(0.0, std, generator=generator)
                layer.bias.zero_()

    def fit_normalization(self, o, u_target, std_floor=OBSERVATION_STD_FLOOR) -> None:
        """Standardize inputs and scale outputs to this data (docs/algorithm.md §4.4); once only.

        o (S, layout.size); u_target (S, 4) rad/s; std_floor, a number or (layout.size,):
        the least standard deviation an input is scaled by (observation_std_floor).
        Refitting later would silently change what the trained weights mean, so a second
        call raises RuntimeError.
        """
        if bool(self.fitted):
            raise RuntimeError("PolicyNetwork.fit_normalization: already fitted")
        o = _rows(o, self.layout.size, "o", torch.float64)
        u = _rows(u_target, CONTROL.size, "u_target", torch.float64)
        floor = torch.as_tensor(np.broadcast_to(std_floor, (self.layout.size,)).copy(),
                                dtype=torch.float64)
        self.observation_mean.copy_(o.mean(0))
        self.observation_scale.copy_(1.0 / torch.maximum(o.std(0, correction=0), floor))
        self.action_mean.copy_(u.mean(0))
        self.action_scale.copy_(u.std(0, correction=0).clamp(min=ACTION_STD_FLOOR_RAD_S))
        self.fitted.fill_(True)

    def unclamped(self, o: torch.Tensor) -> torch.Tensor:
        """The mean action before the clamp (S, 4) rad/s: what the weighted least squares fits.

        Training fits this rather than ``forward``: the clamp has zero gradient outside the
        rotor range, so a sample predicted out of range could never be pulled back.
        """
        z = (o - self.observation_mean) * self.observation_scale
        return self.action_mean + self.action_scale * self.body(z)

    def forward(self, o: torch.Tensor) -> torch.Tensor:
        """μ_θ(o) (S, 4) rad/s, clamped to [ROTOR_MIN_RAD_S, ROTOR_MAX_RAD_S]; o (S, 40)."""
        return torch.clamp(self.unclamped(o), ROTOR_MIN_RAD_S, ROTOR_MAX_RAD_S)


# ---- the weighted least-squares data (docs/algorithm.md §4.1, §4.2) ------------------------------

class PolicyData(NamedTuple):
    """Per-sample targets of the policy step, flattened over (i, j, t)."""

    target: np.ndarray
    """μ* (S, 4), rad/s."""
    precision: np.ndarray
    """P = Q̃uu (S, 4, 4), (rad/s)⁻²."""
    weight: np.ndarray
    """Normalized w (S,): ν_t after normalized_weights."""


def policy_targets(mu_p, precision, nu, lam) -> PolicyData:
    """(μ*, P, w) per sample: μ* = μ_p − (ν_t P)⁻¹ λ_t (docs/algorithm.md §1.2 derived form,
    docs/decisions.md §8).

    mu_p (..., 4) the controllers' means K x + k at the sampled states; precision
    (..., 4, 4) their Q̃uu (SPD); nu and lam broadcast to (...) and (..., 4), e.g. (T,) and
    (T, 4) against samples (M, T, ...). ν must be > 0 (it is (ν P)⁻¹'s scale); ValueError
    otherwise or if a precision is not SPD.
    """
    mu_p = np.asarray(mu_p, dtype=np.float64)
    batch = mu_p.shape[:-1]
    mu_p = mu_p.reshape(-1, CONTROL.size)
    precision = np.asarray(precision, dtype=np.float64).reshape(-1, CONTROL.size, CONTROL.size)
    nu = np.broadcast_to(np.asarray(nu, dtype=np.float64), batch).reshape(-1)
    lam = np.broadcast_to(np.asarray(lam, dtype=np.float64), batch + (CONTROL.size,))
    if not np.all(nu > 0):
        raise ValueError(f"policy_targets: ν must be > 0, got min {nu.min()!r}")
    _check_spd(precision, "policy_targets")
    target = policy_target(mu_p, precision, nu, lam.reshape(-1, CONTROL.size))
    return PolicyData(target, precision, normalized_weights(nu))


def normalized_weights(nu) -> np.ndarray:
    """docs/algorithm.md §4.2 (gps policy_opt): w ← w·S/Σw; w ← min(w, 2 m); w ← w / m.

    m is the robust median, of the weights above 1e-2 after the first step. The result has
    nu's shape; its scale is irrelevant to the minimizer but sets Adam's effective step,
    which is why gps brings the median to one. ValueError for negative or all-zero ν.
    """
    w = np.asarray(nu, dtype=np.float64)
    if not np.all(np.isfinite(w)) or np.any(w < 0) or not np.any(w > 0):
        raise ValueError("normalized_weights: ν must be finite, >= 0 and not all zero")
    w = w * (w.size / w.sum())
    m = np.median(w[w > _ROBUST_FLOOR])
    return np.minimum(w, 2.0 * m) / m


def weighted_loss(mu_theta: torch.Tensor, target: torch.Tensor, precision: torch.Tensor,
                  weight: torch.Tensor) -> torch.Tensor:
    """(1/2B) Σ_b w_b (μ*_b − μ_θ,b)ᵀ P_b (μ*_b − μ_θ,b), the batch mean (docs/algorithm.md §4.2).

    mu_theta, target (B, 4); precision (B, 4, 4); weight (B,). The weight decay
    5e-3·Σ½‖θ‖² is not in here: train_policy gives it to Adam (see there).
    """
    d = target - mu_theta
    quadratic = torch.einsum("bi,bij,bj->b", d, precision, d)
    return (weight * quadratic).sum() / (2 * d.shape[0])


def policy_covariance(precision, nu, diagonal: bool = False) -> np.ndarray:
    """Σ_π (4, 4) = (Σ ν P / Σ ν)⁻¹, the exact minimizer of Σ ν[½tr(PΣ) − ½log|Σ|]
    (docs/decisions.md §1).

    precision (..., 4, 4); nu broadcast to (...). Full by default: Q̃uu couples the rotors
    strongly (collective thrust against the three torques), and a diagonal Σ_π would lose
    that shape in the linearized policy S̄ = S_c + Σ_π (docs/algorithm.md §3.6). ``diagonal`` gives
    gps's form diag(1/diag A) (docs/algorithm.md §4.3), the minimizer over diagonal Σ.
    """
    precision = np.asarray(precision, dtype=np.float64)
    nu = np.broadcast_to(np.asarray(nu, dtype=np.float64), precision.shape[:-2])
    if np.any(nu < 0) or not np.any(nu > 0):
        raise ValueError("policy_covariance: ν must be >= 0 and not all zero")
    a = np.einsum("s,sij->ij", nu.reshape(-1), precision.reshape(-1, *precision.shape[-2:]))
    a = a / nu.sum()
    if diagonal:
        return np.diag(1.0 / np.diag(a))
    sigma = np.linalg.inv(a)
    return 0.5 * (sigma + sigma.T)


# ---- training (docs/algorithm.md §4.2, §4.4) -----------------------------------------------------

def train_policy(network: PolicyNetwork, o, target, precision, weight, batches: int = 20000,
                 batch_size: int = 50, lr: float = 1e-3, weight_decay: float = WEIGHT_DECAY,
                 seed: int = 0,
                 progress: Callable[[int, int, float], None] | None = None) -> float:
    """Adam on weighted_loss over seeded minibatches (paper §V-C: 20,000 batches of 50).

    o (S, 40); target (S, 4); precision (S, 4, 4) SPD; weight (S,) (normalized_weights).
    The network must be fitted (fit_normalization). Minibatches walk through a fresh random
    permutation of the samples each epoch. ``progress(done, total, loss)`` is called every
    PROGRESS_EVERY batches and at the end with the mean batch loss since the last call.
    Returns weighted_loss over the whole data set after training (the data term).

    The weight decay is Adam's (coupled) ``weight_decay``: it adds weight_decay·θ to the
    gradient, exactly the gradient of gps's explicit 5e-3·Σ½‖θ‖² over every variable, inside
    the fused update instead of as separate operations each batch. Runs on one thread (the
    simulators use the other cores) and restores the thread count afterwards.
    """
    if not bool(network.fitted):
        raise RuntimeError("train_policy: call network.fit_normalization first")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        packed = _packed_samples(network, o, target, precision, weight)
        order = _batch_order(len(packed), batches, batch_size, seed)
        _adam(network, packed, order, lr, weight_decay, progress)
        return dataset_loss(network, o, target, precision, weight)
    finally:
        torch.set_num_threads(threads)


def dataset_loss(network: PolicyNetwork, o, target, precision, weight) -> float:
    """weighted_loss of the unclamped mean over all samples, in float64."""
    with torch.inference_mode():
        mu = network.unclamped(_rows(o, network.layout.size, "o", torch.float32)).double()
        return float(weighted_loss(mu, _rows(target, CONTROL.size, "target", torch.float64),
                                   torch.as_tensor(np.asarray(precision, dtype=np.float64)),
                                   torch.as_tensor(np.asarray(weight, dtype=np.float64))))




_TAIL = CONTROL.size * (1 + CONTROL.size)
"""Packed-sample columns after z: c (4) and M (16)."""
_Z = slice(0, -_TAIL)
"""Packed-sample columns of the normalized observation z (as long as the layout)."""
_C = slice(-_TAIL, -_TAIL + CONTROL.size)
"""Packed-sample columns of c = R(μ* − u_mean)."""
_M = slice(-_TAIL + CONTROL.size, None)
"""Packed-sample columns of M = R diag(u_scale), row-major (4, 4)."""


def _packed_samples(network: PolicyNetwork, o, target, precision, weight) -> torch.Tensor:
    """Rows [z | c | M] (S, layout.size + 4 + 16) float32 such that the sample's loss term is
    ½‖c − M n‖² (_Z, _C and _M name the three parts).

    With P = L Lᵀ (Cholesky) and R = √w Lᵀ, w dᵀPd = ‖R d‖²; with μ = u_mean + u_scale ⊙ n
    (n the body's output on the normalized input z), R(μ* − μ) = c − M n. The normalization
    is fixed during training, so it is applied once here instead of every batch, and one
    gather fetches a whole minibatch.
    """
    o = _rows(o, network.layout.size, "o", torch.float64)
    target = _rows(target, CONTROL.size, "target", torch.float64)
    precision = torch.as_tensor(np.asarray(precision, dtype=np.float64))
    weight = torch.as_tensor(np.asarray(weight, dtype=np.float64))
    if precision.shape != (len(o), 4, 4) or weight.shape != (len(o),) or len(target) != len(o):
        raise ValueError(f"train_policy: o {tuple(o.shape)}, target {tuple(target.shape)}, "
                         f"precision {tuple(precision.shape)}, weight {tuple(weight.shape)}")
    if not bool(torch.isfinite(precision).all()) or not bool(torch.isfinite(weight).all()):
        raise ValueError("train_policy: precision and weight must be finite")
    if torch.any(weight < 0):
        raise ValueError("train_policy: weights must be >= 0")
    _check_spd(precision.numpy(), "train_policy")
    symmetric = 0.5 * (precision + precision.mT)
    root = weight.sqrt()[:, None, None] * torch.linalg.cholesky(symmetric).mT
    mean, scale = network.action_mean.double(), network.action_scale.double()
    c = (root @ (target - mean)[:, :, None])[:, :, 0]
    m = root * scale[None, None, :]
    z = (o - network.observation_mean.double()) * network.observation_scale.double()
    return torch.cat([z, c, m.flatten(1)], dim=1).float().contiguous()


def _batch_order(samples: int, batches: int, batch_size: int, seed: int) -> torch.Tensor:
    """Sample indices (batches, batch_size): one seeded permutation per epoch, concatenated."""
    generator = torch.Generator().manual_seed(seed)
    epochs = -(-batches * batch_size // samples)
    order = torch.cat([torch.randperm(samples, generator=generator) for _ in range(epochs)])
    return order[:batches * batch_size].view(batches, batch_size)


def _adam(network: PolicyNetwork, packed: torch.Tensor, order: torch.Tensor, lr: float,
          weight_decay: float, progress) -> None:
    """The minibatch loop: gather a batch, loss and gradients, one fused Adam step.

    Adam sees all weights and biases as one flat tensor (their views are what the loop
    reads and writes), so each step is a single fused update: at this size the optimizer's
    per-tensor overhead, not arithmetic, is the cost. The trained values are copied back
    into the network at the end.
    """
    layers = [m for m in network.body if isinstance(m, nn.Linear)]
    flat = nn.Parameter(torch.cat([t.detach().reshape(-1) for layer in layers
                                   for t in (layer.weight, layer.bias)]))
    flat.grad = torch.zeros_like(flat)
    weights, grads = _layer_views(flat.data, layers), _layer_views(flat.grad, layers)
    optimizer = torch.optim.Adam([flat], lr=lr, weight_decay=weight_decay, fused=True)
    batches = len(order)
    running, since = torch.zeros(()), 0
    with torch.no_grad():
        for b in range(batches):
            running += _loss_and_gradients(packed.index_select(0, order[b]), weights, grads)
            optimizer.step()
            since += 1
            if progress is not None and (since == PROGRESS_EVERY or b + 1 == batches):
                progress(b + 1, batches, float(running) / since)
                running.zero_()
                since = 0
        for layer, (w, bias) in zip(layers, weights, strict=True):
            layer.weight.copy_(w)
            layer.bias.copy_(bias)


def _layer_views(flat: torch.Tensor, layers: list[nn.Linear]) -> list[tuple[torch.Tensor, ...]]:
    """(weight, bias) views into ``flat`` shaped as each layer's, laid end to end."""
    views, offset = [], 0
    for layer in layers:
        pair = []
        for t in (layer.weight, layer.bias):
            pair.append(flat[offset:offset + t.numel()].view_as(t))
            offset += t.numel()
        views.append(tuple(pair))
    return views


def _loss_and_gradients(sample: torch.Tensor, weights, grads) -> torch.Tensor:
    """½‖c − M n‖² averaged over the batch; its gradients written into ``grads``.

    sample: packed rows (B, layout.size + 20); weights/grads: (W, b) per layer, input to output. The
    backward pass is written out (δ = ∂loss/∂(layer output): δ_out = −Mᵀr / B, then
    ∂W = δᵀa, ∂b = Σδ, δ ← (δ W) ⊙ [a > 0] per ReLU layer) rather than left to autograd:
    for a 40-40-40-4 network on 50 samples autograd's bookkeeping costs more than the
    arithmetic, and this runs twice as fast. tests/unit/test_policy.py checks it against
    autograd on weighted_loss.
    """
    batch = sample.shape[0]
    inputs = [sample[:, _Z]]
    for w, bias in weights[:-1]:
        inputs.append(torch.addmm(bias, inputs[-1], w.t()).clamp_(min=0.0))
    w_out, b_out = weights[-1]
    n = torch.addmm(b_out, inputs[-1], w_out.t())
    m = sample[:, _M].view(batch, CONTROL.size, CONTROL.size)
    residual = sample[:, _C] - torch.bmm(m, n.unsqueeze(2)).squeeze(2)
    delta = torch.bmm(residual.unsqueeze(1), m).squeeze(1).mul_(-1.0 / batch)
    for k in range(len(weights) - 1, -1, -1):
        grad_w, grad_b = grads[k]
        torch.mm(delta.t(), inputs[k], out=grad_w)
        torch.sum(delta, 0, out=grad_b)
        if k:
            delta = torch.mm(delta, weights[k][0]).mul_(inputs[k] > 0)
    return residual.square().sum() * (0.5 / batch)


# ---- inference and checkpoints ---------------------------------------------------------------

def predict(network: PolicyNetwork, o) -> np.ndarray:
    """μ_θ(o) (S, 4) float32 rad/s, clamped, as the exported graph computes it;
    o (S, network.layout.size)."""
    with torch.inference_mode():
        return network(_rows(o, network.layout.size, "o", torch.float32)).numpy()


def numpy_policy(network: PolicyNetwork) -> Callable[[np.ndarray], np.ndarray]:
    """The network as a policy function: observations (N, layout.size) -> rotor speeds (N, 4)."""
    return functools.partial(predict, network)


def network_arrays(network: PolicyNetwork) -> dict[str, np.ndarray]:
    """Copies of every parameter and buffer by state_dict name, for a checkpoint .npz."""
    return {name: value.detach().cpu().numpy().copy()
            for name, value in network.state_dict().items()}


def network_from_arrays(arrays: Mapping[str, np.ndarray], hidden: Sequence[int],
                        source: str = "<arrays>",
                        layout: ObservationLayout = OBSERVATION) -> PolicyNetwork:
    """The network saved by network_arrays; ConfigError naming ``source`` and the field.

    ``hidden`` and ``layout`` are the architecture (the widths of the hidden layers, the
    observation); every array must be present with the shape they imply, and no other.
    """
    network = PolicyNetwork(hidden, layout=layout)
    expected = network.state_dict()
    missing = sorted(set(expected) - set(arrays))
    unknown = sorted(set(arrays) - set(expected))
    if missing or unknown:
        raise ConfigError(f"{source}: network fields missing {missing}, unknown {unknown} "
                          f"(hidden {tuple(hidden)})")
    state = {}
    for name, reference in expected.items():
        value = np.asarray(arrays[name])
        if value.shape != tuple(reference.shape):
            raise ConfigError(f"{source}: network field '{name}' has shape {value.shape}, "
                              f"expected {tuple(reference.shape)}")
        state[name] = torch.as_tensor(value).to(reference.dtype)
    network.load_state_dict(state)
    return network


# ---- helpers ---------------------------------------------------------------------------------

def _rows(values, width: int, name: str, dtype: torch.dtype) -> torch.Tensor:
    """values as a (S, width) tensor of dtype; ValueError for another shape or a non-finite
    entry (one NaN would make the whole network NaN, found only later)."""
    tensor = torch.as_tensor(np.asarray(values)).to(dtype)
    if tensor.ndim != 2 or tensor.shape[1] != width:
        raise ValueError(f"{name} has shape {tuple(tensor.shape)}, expected (S, {width})")
    if not bool(torch.isfinite(tensor).all()):
        raise ValueError(f"{name} has non-finite entries (row {_first_bad_row(tensor)})")
    return tensor


def _first_bad_row(tensor: torch.Tensor) -> int:
    """Index of the first row of a 2-D tensor with a non-finite entry."""
    return int(torch.nonzero(~torch.isfinite(tensor).all(dim=1))[0, 0])


def _check_spd(precision: np.ndarray, where: str) -> None:
    """ValueError naming the first sample whose precision is not symmetric positive definite.

    Symmetric means to 1e-6 of the largest entry: only the symmetric part enters dᵀPd, and
    the MPC's Q̃uu carries rounding from its backward pass.
    """
    size = np.abs(precision).max(axis=(-1, -2))
    asymmetry = np.abs(precision - np.swapaxes(precision, -1, -2)).max(axis=(-1, -2))
    symmetric = 0.5 * (precision + np.swapaxes(precision, -1, -2))
    bad = np.flatnonzero((asymmetry > SYMMETRY_RTOL * size)
                         | (np.linalg.eigvalsh(symmetric)[..., 0] <= 0))
    if bad.size:
        raise ValueError(f"{where}: precision of sample {int(bad[0])} is not symmetric "
                         f"positive definite")
