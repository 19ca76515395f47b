"""Receding-horizon MPC: iLQG over H steps from the measured state, warm-started (paper §IV-B).

At control step t the MPC solves the window [t, t + H'] (H' = min(H, T - t), docs/decisions.md §11)
from the motion-capture state x_t, starting from the previous solution shifted by one step, a
few iterations per step (docs/decisions.md §2: 2, stopping early on convergence). It returns the
linear-Gaussian controller of the window's first step; the episode samples the action from it.

Two costs (``mpcgps fly --cost``):
- ``task``: the paper's ℓ over the window (the paper's MPC baseline);
- ``tracking``: offline iLQG on ℓ over the whole episode first; then at each step the offline
  controller's state distribution is propagated from x_t over the window (marginals.py) and
  the MPC minimizes −log p(x_t' | x_t) (eq. (5) with ν = 0; C adds the policy terms).
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np

from flightstack.core.choices import DEFAULT_HORIZON, DEFAULT_ITERATIONS
from flightstack.core.layout import STATE
from flightstack.core.quaternion import quat_from_euler
from groundstation.episode import LinearGaussian
from groundstation.ilqg import ILQG, Solution, SolverSettings
from groundstation.marginals import DEFAULT_PROCESS_NOISE, closed_loop, propagate
from groundstation.model import Model, state_difference
from groundstation.warmstart import stabilized_hover_controls

log = logging.getLogger(__name__)



class RecedingHorizon:
    """iLQG over a moving window; ``window_cost(t, steps, x)`` builds the window's cost.

    ``bias_gain`` low-passes the model-error estimate (docs/decisions.md §14: why 0.6).
    """

    def __init__(self, model: Model, window_cost: Callable, episode_steps: int,
                 horizon: int = DEFAULT_HORIZON, iterations: int = DEFAULT_ITERATIONS,
                 settings: SolverSettings | None = None, bias_gain: float = 0.6):
        self.model = model
        self.window_cost = window_cost
        self.episode_steps = episode_steps
        self.horizon = horizon
        self.iterations = iterations
        self.bias_gain = bias_gain
        self.solver = ILQG(model, settings)
        self._packed = model.packed
        self._us: np.ndarray | None = None
        self._mu: float | None = None
        self.last: Solution | None = None
        self.bias = np.zeros(12)
        self._previous: tuple[np.ndarray, np.ndarray] | None = None

    def start(self) -> None:
        """Forget the warm start and the model-error estimate (a new episode)."""
        self._us = None
        self._mu = None
        self.bias = np.zeros(12)
        self._previous = None

    def _update_bias(self, x: np.ndarray) -> None:
        """Low-pass the one-step prediction error x_t ⊖ f(x_{t-1}, u_{t-1}) (offset-free MPC)."""
        if self._previous is None:
            return
        x_prev, u_prev = self._previous
        error = state_difference(x, self.model.predict(x_prev, u_prev, self._packed))
        self.bias = (1.0 - self.bias_gain) * self.bias + self.bias_gain * error

    def solve(self, t: int, x: np.ndarray) -> Solution:
        """Optimize the window from step t at state x."""
        steps = max(1, min(self.horizon, self.episode_steps - t))
        if self._us is None:
            us = np.tile(self.model.hover, (steps, 1))
        else:
            shifted = np.vstack([self._us[1:], self._us[-1:]])
            us = shifted[:steps] if shifted.shape[0] >= steps else np.vstack(
                [shifted, np.tile(shifted[-1], (steps - shifted.shape[0], 1))])
        self._update_bias(x)
        cost = self.window_cost(t, steps, x)
        solution = self.solver.solve(cost, x, us, max_iterations=self.iterations, mu=self._mu,
                                     bias=self.bias)
        self._previous = (x.copy(), solution.us[0].copy())
        self._us = solution.us
        self._mu = solution.mu
        self.last = solution
        return solution


class TrackingWindows:
    """Window costs −log p(x_t' | x_t) from an offline solution (the surrogate's tracking part).

    ``tracking_cost(mus, sigmas)`` makes the cost term (groundstation.trackingcost.TrackingCost).
    """

    def __init__(self, model: Model, offline: Solution, tracking_cost: Callable,
                 process_noise=DEFAULT_PROCESS_NOISE):
        self.offline = offline
        self.tracking_cost = tracking_cost
        self.process_noise = np.asarray(process_noise, dtype=np.float64)
        f, g = model.linearize(offline.xs, offline.us)
        self._a, self._n = closed_loop(f, g, offline.gains, offline.quu, self.process_noise)

    def marginals(self, t: int, steps: int, x: np.ndarray):
        """Means and covariances over [t, t + steps] from the measured state x at t."""
        d0 = state_difference(x, self.offline.xs[t])
        return propagate(self.offline.xs, self._a, self._n, t, d0, np.zeros((12, 12)), steps)

    def __call__(self, t: int, steps: int, x: np.ndarray):
        mus, sigmas = self.marginals(t, steps, x)
        return self.tracking_cost(mus, sigmas)


class MpcController:
    """The MPC as an episode controller (groundstation.episode.Controller).

    ``cost`` 'task' plans on the task cost ℓ; 'tracking' first solves offline iLQG on ℓ from
    the episode's start (stabilized-hover warm start) and then plans on −log p(x_t' | x_t).
    """

    def __init__(self, model: Model, task_cost, targets, cost: str, episode_steps: int,
                 horizon: int = DEFAULT_HORIZON, iterations: int = DEFAULT_ITERATIONS,
                 tracking_cost: Callable | None = None):
        if cost not in ("task", "tracking"):
            raise ValueError(f"cost must be 'task' or 'tracking', got {cost!r}")
        self.model = model
        self.task_cost = task_cost
        self.targets = targets
        self.cost = cost
        self.episode_steps = episode_steps
        self.horizon = horizon
        self.iterations = iterations
        self.tracking_cost = tracking_cost
        self.offline: Solution | None = None
        self.mpc: RecedingHorizon | None = None

    def start(self, start) -> None:
        """Plan the episode's offline trajectory (tracking) and reset the warm start."""
        x0 = start_state_vector(start)
        if self.cost == "tracking":
            us0 = stabilized_hover_controls(self.model, x0, self.targets.velocity_ned_m_s,
                                            self.targets.altitude_m, self.episode_steps)
            self.offline = ILQG(self.model).solve(self.task_cost, x0, us0, final_pass=True)
            log.info("offline iLQG: cost %.0f after %d iterations (converged %s)",
                     self.offline.cost, self.offline.iterations, self.offline.converged)
            window = TrackingWindows(self.model, self.offline, self.tracking_cost)
        else:
            task = self.task_cost

            def window(t, steps, x):
                return task
        self.mpc = RecedingHorizon(self.model, window, self.episode_steps, self.horizon,
                                   self.iterations)
        # Two solves now load (or, on a fresh machine, compile) every kernel a control step
        # runs, the second one's model-error estimate included, so no step mid-flight stalls
        # a lockstep vehicle (which gives up on a controller silent for 5 s).
        self.mpc.solve(0, x0)
        self.mpc.solve(1, x0)
        self.mpc.start()

    def policy(self, t_index: int, x: np.ndarray):
        """The window's first-step controller u ~ N(K x + k, Q_uu⁻¹) at the measured x."""
        solution = self.mpc.solve(t_index, np.asarray(x, dtype=np.float64))
        gain, offset, quu = solution.absolute_controller(0)
        return LinearGaussian(gain, offset, quu)


def start_state_vector(start) -> np.ndarray:
    """x0 (13,) of an episode StartState: level at its heading, with its velocity."""
    x = np.zeros(13)
    x[STATE.p_ned] = start.p_ned_m
    x[STATE.v_ned] = start.v_ned_m_s
    x[STATE.q_wxyz] = quat_from_euler(0.0, 0.0, start.yaw_rad)
    return x
