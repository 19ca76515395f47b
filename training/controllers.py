"""The rollout controllers of the variants (paper Table 1, docs/decisions.md §13).

Each iteration gives every condition a ``ConditionPlan``: the offline iLQG solution of eq. (3)
(task cost ℓ plus the policy terms once a policy exists) and those policy terms. The rollouts
then fly, as ``groundstation.episode`` controllers, the controller of the run's variant (its
``VariantSpec.controller`` in flightstack/core/registry.py, built by ``make_controller``):

- ``offline`` (``OfflineController``): the offline linear-Gaussian controller itself,
  u ~ N(û_t + K_t(x ⊖ x̂_t), Q_uu⁻¹);
- ``mpc-true-cost`` (``TrueCostMpc``): MPC on ℓ − uᵀλ − ν log π̂ (the task cost with the
  policy terms);
- ``mpc-surrogate`` (``SurrogateMpc``): MPC on ℓ̃ of eq. (5): −log p(x_t'|x_t) from the offline
  controller's propagated Gaussians, − ν log π̂ − uᵀλ (docs/algorithm.md §6.2; no task cost).

Every controller is built from the same five things (``Controller``); an MPC variant is a
``PlanMpc`` that supplies only its window's cost before the policy terms (``window_cost``),
the receding horizon, its warm start and the policy terms being the base's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flightstack.core.registry import VariantSpec, resolve
from groundstation.cost import TaskTargets
from groundstation.episode import LinearGaussian, StartState
from groundstation.expansion import CostSum
from groundstation.ilqg import Solution
from groundstation.model import Model
from groundstation.mpc import RecedingHorizon, TrackingWindows, start_state_vector
from groundstation.trackingcost import TrackingCost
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


class Controller:
    """What every variant's controller is built from: the condition's plan, the nominal model,
    the condition's task cost, the MPC settings and the episode's steps."""

    def __init__(self, plan: ConditionPlan, model: Model, task_cost, settings: MpcSettings,
                 steps: int):
        self.plan = plan
        self.model = model
        self.task_cost = task_cost
        self.settings = settings
        self.steps = steps

    def start(self, start: StartState) -> None:
        """Prepare an episode from start (nothing, unless the variant needs it)."""

    def policy(self, t_index: int, x: np.ndarray) -> LinearGaussian:
        """The action distribution at step t_index from the measured state x."""
        raise NotImplementedError


class OfflineController(Controller):
    """The plan's offline linear-Gaussian controller (variant ``offline``)."""

    def policy(self, t_index: int, x: np.ndarray) -> LinearGaussian:
        """N(û_t + K_t (x ⊖ x̂_t), Q_uu,t⁻¹) in absolute form."""
        return LinearGaussian(*self.plan.offline.absolute_controller(t_index))


class PlanMpc(Controller):
    """Receding-horizon iLQG on a window cost plus the policy terms; a variant supplies only
    ``window_cost`` (TrueCostMpc, SurrogateMpc)."""

    def __init__(self, plan: ConditionPlan, model: Model, task_cost, settings: MpcSettings,
                 steps: int):
        super().__init__(plan, model, task_cost, settings, steps)
        self.mpc = RecedingHorizon(model, self.window, steps, settings.horizon,
                                   settings.iterations)
        self._warm = False

    def window_cost(self, t: int, steps: int, x: np.ndarray):
        """The variant's cost over [t, t + steps] from the measured state x, before the
        policy terms."""
        raise NotImplementedError

    def window(self, t: int, steps: int, x: np.ndarray):
        """The cost over [t, t + steps] from x: the variant's, plus the policy terms."""
        policy = None if self.plan.policy is None else self.plan.policy.window(t, steps)
        return with_policy(self.window_cost(t, steps, x), policy)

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


class TrueCostMpc(PlanMpc):
    """MPC on the task cost ℓ (variant ``mpc-true-cost``)."""

    def window_cost(self, t: int, steps: int, x: np.ndarray):
        """ℓ, the same over every window."""
        return self.task_cost


class SurrogateMpc(PlanMpc):
    """MPC on −log p(x_t'|x_t), tracking the offline controller's propagated Gaussians from
    the measured state (variant ``mpc-surrogate``, eq. (5))."""

    def __init__(self, plan: ConditionPlan, model: Model, task_cost, settings: MpcSettings,
                 steps: int):
        self._tracking = TrackingWindows(model, plan.offline, TrackingCost)
        super().__init__(plan, model, task_cost, settings, steps)

    def window_cost(self, t: int, steps: int, x: np.ndarray):
        """The tracking cost of the window's marginals from x."""
        mus, sigmas = self._tracking.marginals(t, steps, x)
        return TrackingCost(mus, sigmas)


def make_controller(variant: VariantSpec, plan: ConditionPlan, model: Model, task_cost,
                    settings: MpcSettings, steps: int) -> Controller:
    """The episode controller of a variant for one condition's plan."""
    return resolve(variant.controller)(plan, model, task_cost, settings, steps)
