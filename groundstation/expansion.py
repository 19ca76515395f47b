"""The second-order expansion every cost term gives, and the sum of terms.

The term interface (all that iLQG, the MPC and ``CostSum`` rely on) is two methods, over a
trajectory of states X (T+1, 13) and controls U (T, 4), index T the final state, which has no
control:

- ``value(X, U) -> (T+1,)``: the cost of each step; entry T depends on X[T] only.
- ``expand(X, U) -> QuadraticExpansion``: l, lx, lu, lxx, luu, lux (docs/style.md principle 8).

Derivatives are taken in the 12-D error state δx = (δp, δv, δθ, δw) at each X_t itself, with
the attitude perturbed on the body side, q = q_t ⊗ exp(δθ) (``quat_retract``). So lx is
(T+1, 12), lxx (T+1, 12, 12) and lux (T, 4, 12). Where the exact Hessian is not positive
semi-definite a term returns a Gauss–Newton (PSD) curvature instead and says so. The terms:
the task cost (groundstation/cost.py), the tracking cost (groundstation/trackingcost.py), the
policy's −ν log π̂(u|x) and the duals −uᵀλ (training/surrogate.py).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from flightstack.core.layout import CONTROL, STATE

ERROR_SIZE = STATE.error_size
"""Length of the error state δx (12)."""


@dataclass(frozen=True)
class QuadraticExpansion:
    """Second-order expansion of a trajectory cost in the error state (docs/style.md principle 8).

    Per step t the cost is approximated by l_t + lx_tᵀδx + lu_tᵀδu + ½δxᵀlxx_tδx
    + ½δuᵀluu_tδu + δuᵀlux_tδx. Arrays are not copied or checked here (the MPC builds
    several per control step); the shapes below are the contract.
    """

    l: np.ndarray  # noqa: E741 (the derivative contract's name)
    """Cost of each step (T+1,); entry T is the final state's."""
    lx: np.ndarray
    """Gradient in the error state (T+1, 12)."""
    lu: np.ndarray
    """Gradient in the controls (T, 4)."""
    lxx: np.ndarray
    """Hessian in the error state (T+1, 12, 12), symmetric."""
    luu: np.ndarray
    """Hessian in the controls (T, 4, 4), symmetric."""
    lux: np.ndarray
    """Mixed second derivative ∂²l/∂u∂δx (T, 4, 12)."""

    def __add__(self, other: QuadraticExpansion) -> QuadraticExpansion:
        """The expansion of the sum of two costs on the same trajectory."""
        if not isinstance(other, QuadraticExpansion):
            return NotImplemented
        return QuadraticExpansion(self.l + other.l, self.lx + other.lx, self.lu + other.lu,
                                  self.lxx + other.lxx, self.luu + other.luu,
                                  self.lux + other.lux)

    @property
    def steps(self) -> int:
        """T, the number of controls."""
        return self.lu.shape[0]

    @classmethod
    def zeros(cls, steps: int) -> QuadraticExpansion:
        """The expansion of a zero cost over T = steps controls."""
        return cls(np.zeros(steps + 1), np.zeros((steps + 1, ERROR_SIZE)),
                   np.zeros((steps, CONTROL.size)),
                   np.zeros((steps + 1, ERROR_SIZE, ERROR_SIZE)),
                   np.zeros((steps, CONTROL.size, CONTROL.size)),
                   np.zeros((steps, CONTROL.size, ERROR_SIZE)))


class CostTerm(Protocol):
    """What a cost term provides (module docstring); X (T+1, 13), U (T, 4)."""

    def value(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Per-step cost (T+1,); the last entry depends on X[T] only."""
        ...

    def expand(self, X: np.ndarray, U: np.ndarray) -> QuadraticExpansion:
        """The quadratic expansion at (X, U) in the error state."""
        ...


class CostSum:
    """The sum of cost terms: values and expansions add."""

    def __init__(self, terms: Sequence[CostTerm]):
        if len(terms) == 0:
            raise ValueError("CostSum needs at least one term")
        self.terms = tuple(terms)
        """The terms, in the order given."""

    def value(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Sum of the terms' per-step costs (T+1,)."""
        total = self.terms[0].value(X, U)
        for term in self.terms[1:]:
            total = total + term.value(X, U)
        return total

    def expand(self, X: np.ndarray, U: np.ndarray) -> QuadraticExpansion:
        """Sum of the terms' expansions."""
        total = self.terms[0].expand(X, U)
        for term in self.terms[1:]:
            total = total + term.expand(X, U)
        return total
