"""The rollout controllers of the three variants (paper Table 1, docs/decisions.md §13).

Each iteration gives every condition a ``ConditionPlan``: the offline iLQG solution of eq. (3)
(task cost ℓ plus the policy terms once a policy exists) and those policy terms. The rollouts
then fly, as ``groundstation.episode`` controllers:

- ``offline``: the offline linear-Gaussian controller itself, u ~ N(û_t + K_t(x ⊖ x̂_t), Q_uu⁻¹);
- ``mpc-true-cost``: MPC on ℓ − uᵀλ − ν log π̂ (the task cost with the policy terms);
- ``mpc-surrogate``: MPC on ℓ̃ of eq. (5): −log p(x_t'|x_t) from the offline controller's
  propagated Gaussians, − ν log π̂ − uᵀλ (docs/algorithm.md §6.2; no task cost).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from groundstation.cost import TaskTargets
from groundstation.episode import LinearGaussian, StartState
from groundstation.expansion import CostSum
from groundstation.ilqg import Solution
from groundstation.model import Model
from groundstation.mpc import RecedingHorizon, TrackingWindows, start_state_vector
from groundstation.tracking import TrackingCost
from training.config import MpcSettings
from training.surrogate import PolicyTerm


@dataclass(frozen=True, eq=False)
class ConditionPlan:
    """What one condition's rollouts fly with in one iteration (sent to the workers)."""

    condition: int
    """Index of the condition in the task's set."""
    offline: Solution
    """Offline iLQG on eq. (3) from the condition's mean start state."""
    policy: PolicyTerm | None
    """−ν log π̂ − uᵀλ over the episode; None before the first policy (ν = 0,
    docs/decisions.md §7)."""
    targets: TaskTargets
    """The condition's task targets (the task cost of ``mpc-true-cost``)."""


def with_policy(cost, policy: PolicyTerm | None):
    """cost + the policy terms (or cost alone when there are none)."""
    return cost if policy is None else CostSum([cost, policy])


class OfflineController:
    """The plan's offline linear-Gaussian controller (variant ``offline``)."""

    def __init__(self, plan: ConditionPlan):
        self.offline = plan.offline

    def start(self, start: StartState) -> None:
        """Nothing to prepare: the controller is fixed for the iteration."""

    def policy(self, t_index: int, x: np.ndarray) -> LinearGaussian:
        """N(û_t + K_t (x ⊖ x̂_t), Q_uu,t⁻¹) in absolute form."""
        return LinearGaussian(*self.offline.absolute_controller(t_index))


class PlanMpc:
    """Receding-horizon iLQG on the variant's window cost (mpc-true-cost, mpc-surrogate)."""

    def __init__(self, model: Model, plan: ConditionPlan, variant: str, task_cost,
                 settings: MpcSettings, steps: int):
        if variant not in ("mpc-true-cost", "mpc-surrogate"):
            raise ValueError(f"PlanMpc: no MPC in variant {variant!r}")
        self.plan = plan
        self.variant = variant
        self.task_cost = task_cost
        self._tracking = TrackingWindows(model, plan.offline, TrackingCost) \
            if variant == "mpc-surrogate" else None
        self.mpc = RecedingHorizon(model, self.window, steps, settings.horizon,
                                   settings.iterations)
        self._warm = False

    def window(self, t: int, steps: int, x: np.ndarray):
        """The cost over [t, t + steps] from the measured state x (module docstring)."""
        policy = None if self.plan.policy is None else self.plan.policy.window(t, steps)
        if self._tracking is None:
            return with_policy(self.task_cost, policy)
        mus, sigmas = self._tracking.marginals(t, steps, x)
        return with_policy(TrackingCost(mus, sigmas), policy)

    def start(self, start: StartState) -> None:
        """Reset the warm start and the model-error estimate; compile on first use."""
        if not self._warm:  # loads (or compiles) every kernel before the vehicle waits on us
            self.mpc.solve(0, start_state_vector(start))
            self._warm = True
        self.mpc.start()

    def policy(self, t_index: int, x: np.ndarray) -> LinearGaussian:
        """The window's first-step controller N(K̃x + k̃, Q̃uu⁻¹) (kept for the policy step)."""
        solution = self.mpc.solve(t_index, np.asarray(x, dtype=np.float64))
        return LinearGaussian(*solution.absolute_controller(0))


def make_controller(variant: str, plan: ConditionPlan, model: Model, task_cost,
                    settings: MpcSettings, steps: int):
    """The episode controller of a variant for one condition's plan."""
    if variant == "offline":
        return OfflineController(plan)
    return PlanMpc(model, plan, variant, task_cost, settings, steps)
