"""A learned actor as ``policy.onnx`` (docs/design.md §5), flown by deploy like a GPS policy.

The graph does what the training loop did between the vehicle's observation and the motor
command: clip the observation to the environment's Box bounds (training/envs/spaces.py), the
observation statistics' standardisation and clip (Stable-Baselines3's VecNormalize, if the run
used it), the actor's deterministic action, clipped to [-1, 1] as the environment clips it,
and the action's rotor speeds (spaces.rotor_speed_from_action). Before the file is written,
onnxruntime's output is compared with the library's own deterministic action, mapped the same
way, on observations spread over and beyond the Box (training/export.py writes and checks the
file).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path

import numpy as np
import onnxruntime
import torch

from flightstack.core.codec import ROTOR_SPEED_OFFSET_RAD_S, ROTOR_SPEED_SCALE_RAD_S
from flightstack.core.layout import ObservationLayout
from flightstack.core.policyfile import INPUT_NAME, OUTPUT_NAME, policy_metadata
from training.envs.spaces import observation_bounds
from training.export import PARITY_TOLERANCE_RAD_S, module_onnx, write_policy

log = logging.getLogger(__name__)

PARITY_SAMPLES = 256
"""Observations compared at export."""


class Standardize(torch.nn.Module):
    """VecNormalize's observation transform: (o − mean) / sqrt(var + ε), clipped to ±clip."""

    def __init__(self, mean: np.ndarray, var: np.ndarray, epsilon: float, clip: float):
        super().__init__()
        self.register_buffer("mean", torch.as_tensor(mean, dtype=torch.float32))
        self.register_buffer("inv_std", torch.as_tensor(1.0 / np.sqrt(var + epsilon),
                                                        dtype=torch.float32))
        self.clip = float(clip)

    def forward(self, o: torch.Tensor) -> torch.Tensor:
        return torch.clamp((o - self.mean) * self.inv_std, -self.clip, self.clip)


class DeployedActor(torch.nn.Module):
    """Observations (N, layout.size) -> rotor speeds (N, 4) rad/s (module docstring)."""

    def __init__(self, actor: torch.nn.Module, layout: ObservationLayout,
                 standardize: Standardize | None):
        super().__init__()
        low, high = observation_bounds(layout)
        self.register_buffer("low", torch.as_tensor(low))
        self.register_buffer("high", torch.as_tensor(high))
        self.standardize = standardize if standardize is not None else torch.nn.Identity()
        self.actor = actor

    def forward(self, o: torch.Tensor) -> torch.Tensor:
        o = self.standardize(torch.minimum(torch.maximum(o, self.low), self.high))
        a = torch.clamp(self.actor(o), -1.0, 1.0)
        return ROTOR_SPEED_OFFSET_RAD_S + (a + 1.0) * (0.5 * ROTOR_SPEED_SCALE_RAD_S)


def parity_observations(layout: ObservationLayout, count: int = PARITY_SAMPLES,
                        seed: int = 0) -> np.ndarray:
    """(count, layout.size) float32 observations uniform over the Box widened by half its
    width on each side, so that the clip to the bounds is exercised too."""
    low, high = observation_bounds(layout)
    width = high - low
    rng = np.random.default_rng(seed)
    return rng.uniform(low - 0.5 * width, high + 0.5 * width,
                       (count, layout.size)).astype(np.float32)


def export_actor(actor: torch.nn.Module, layout: ObservationLayout,
                 standardize: Standardize | None,
                 reference: Callable[[np.ndarray], np.ndarray], path: str | Path,
                 training_meta: dict) -> Path:
    """Write the actor as a policy file at path; the path. ``reference(o)`` is the library's
    rotor speeds (N, 4) of raw observations o (N, layout.size): RuntimeError if onnxruntime
    differs from it by more than PARITY_TOLERANCE_RAD_S (training/export.py), PolicyFileError
    if the file breaks the contract."""
    module = DeployedActor(actor, layout, standardize).eval()
    low, high = observation_bounds(layout)
    example = torch.as_tensor((0.5 * (low + high))[None, :])
    with torch.no_grad():
        model = module_onnx(module, example)

    def check_parity(data: bytes) -> None:
        o = parity_observations(layout)
        session = onnxruntime.InferenceSession(data, providers=["CPUExecutionProvider"])
        exported = session.run([OUTPUT_NAME], {INPUT_NAME: o})[0]
        error = float(np.max(np.abs(exported - reference(o))))
        log.debug("export: onnxruntime within %.3g rad/s of the library", error)
        if not error <= PARITY_TOLERANCE_RAD_S:
            raise RuntimeError(f"export: onnxruntime differs from the library's action by "
                               f"{error:.3g} rad/s (tolerance {PARITY_TOLERANCE_RAD_S})")

    return write_policy(model, policy_metadata(training_meta, layout), path, check_parity)
