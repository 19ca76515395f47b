"""iLQG: the error-state model, the backward pass against a brute-force LQ optimum, convergence."""

from dataclasses import dataclass

import numpy as np
import pytest

from flightstack.core.dynamics import model_step
from flightstack.core.params import iris_plus
from flightstack.core.quaternion import quat_from_euler
from groundstation.ilqg import ILQG, backward_pass
from groundstation.model import (
    Model,
    state_difference,
    state_retract,
    tangent_in,
    tangent_out,
)


def a_state(rng):
    """A tilted, moving, spinning state."""
    x = np.zeros(13)
    x[0:3] = rng.normal(0, 1, 3)
    x[3:6] = rng.normal(0, 1, 3)
    x[6:10] = quat_from_euler(*rng.uniform(-0.4, 0.4, 3))
    x[10:13] = rng.normal(0, 0.5, 3)
    return x


def test_difference_and_retract_are_inverse():
    rng = np.random.default_rng(0)
    x_ref = a_state(rng)
    d = rng.normal(0, 0.2, 12)
    assert np.allclose(state_difference(state_retract(x_ref, d), x_ref), d, atol=1e-12)


def test_tangent_maps_match_finite_differences():
    rng = np.random.default_rng(1)
    x = a_state(rng)
    eps = 1e-7
    e_in = np.column_stack([(state_retract(x, eps * np.eye(12)[j]) -
                             state_retract(x, -eps * np.eye(12)[j])) / (2 * eps)
                            for j in range(12)])
    assert np.allclose(tangent_in(x), e_in, atol=1e-7)
    assert np.allclose(tangent_out(x) @ tangent_in(x), np.eye(12), atol=1e-12)


def test_error_state_linearization_matches_finite_differences():
    rng = np.random.default_rng(2)
    model = Model(iris_plus())
    x = a_state(rng)
    u = model.hover + rng.normal(0, 20, 4)
    f, g = model.linearize(x[None], u[None])
    p = model.packed
    x_next = model_step(x, u, p, model.dt, model.substeps)
    eps = 1e-6
    for j in range(12):
        dx = eps * np.eye(12)[j]
        plus = model_step(state_retract(x, dx), u, p, model.dt, model.substeps)
        minus = model_step(state_retract(x, -dx), u, p, model.dt, model.substeps)
        fd = (state_difference(plus, x_next) - state_difference(minus, x_next)) / (2 * eps)
        assert np.allclose(f[0][:, j], fd, atol=1e-5, rtol=1e-5), j
    for j in range(4):
        du = 1e-3 * np.eye(4)[j]
        fd = (state_difference(model_step(x, u + du, p, model.dt, model.substeps), x_next)
              - state_difference(model_step(x, u - du, p, model.dt, model.substeps), x_next)
              ) / 2e-3
        assert np.allclose(g[0][:, j], fd, atol=1e-7, rtol=1e-5), j


def test_backward_pass_finds_the_lq_optimum():
    """On a linear system with a quadratic cost one pass gives the exact optimum."""
    rng = np.random.default_rng(3)
    steps = 6
    f = np.eye(12) + 0.1 * rng.normal(size=(steps, 12, 12))
    g = 0.3 * rng.normal(size=(steps, 12, 4))
    lx = rng.normal(size=(steps + 1, 12))
    lu = rng.normal(size=(steps, 4))
    lxx = np.array([np.eye(12) * 2.0] * (steps + 1))
    luu = np.array([np.eye(4) * 1.5] * steps)
    lux = 0.1 * rng.normal(size=(steps, 4, 12))
    gains, ff, quu, dv, ok = backward_pass(f, g, lx, lu, lxx, luu, lux, 0.0)
    assert ok

    def total(us):
        x = np.zeros(12)
        j = 0.0
        for t in range(steps):
            j += lx[t] @ x + 0.5 * x @ lxx[t] @ x + lu[t] @ us[t] + 0.5 * us[t] @ luu[t] @ us[t]
            j += us[t] @ lux[t] @ x
            x = f[t] @ x + g[t] @ us[t]
        return j + lx[steps] @ x + 0.5 * x @ lxx[steps] @ x

    # The backward pass's policy from x0 = 0.
    x = np.zeros(12)
    us = np.zeros((steps, 4))
    for t in range(steps):
        us[t] = ff[t] + gains[t] @ x
        x = f[t] @ x + g[t] @ us[t]
    # Brute force: the cost is quadratic in the stacked controls; solve its normal equations.
    n = steps * 4
    base = total(np.zeros((steps, 4)))
    grad = np.array([(total(np.eye(n)[i].reshape(steps, 4)) -
                      total(-np.eye(n)[i].reshape(steps, 4))) / 2 for i in range(n)])
    unit = [np.eye(n)[i].reshape(steps, 4) for i in range(n)]
    single = [total(e) for e in unit]
    hess = np.array([[total(unit[i] + unit[j]) - single[i] - single[j] + base
                      for j in range(n)] for i in range(n)])
    optimum = np.linalg.solve(hess, -grad).reshape(steps, 4)
    assert np.allclose(us, optimum, atol=1e-6)
    assert np.isclose(dv[0] + dv[1], total(us) - base, atol=1e-6)
    assert np.all(np.linalg.eigvalsh(quu) > 0)


def test_backward_pass_reports_an_indefinite_quu():
    steps = 2
    f = np.array([np.eye(12)] * steps)
    g = np.zeros((steps, 12, 4))
    args = (f, g, np.zeros((steps + 1, 12)), np.zeros((steps, 4)),
            np.zeros((steps + 1, 12, 12)), np.array([-np.eye(4)] * steps),
            np.zeros((steps, 4, 12)))
    assert not backward_pass(*args, 0.0)[4]
    assert backward_pass(*args, 2.0)[4]


@dataclass(frozen=True)
class Expansion:
    l: np.ndarray
    lx: np.ndarray
    lu: np.ndarray
    lxx: np.ndarray
    luu: np.ndarray
    lux: np.ndarray


class GoalCost:
    """A quadratic pull toward a goal state (a test problem with a known answer)."""

    def __init__(self, goal, hover):
        self.goal = goal
        self.hover = hover
        self.w = np.diag([10.0] * 3 + [1.0] * 3 + [50.0] * 3 + [1.0] * 3)
        self.r = 1e-4 * np.eye(4)

    def value(self, xs, us):
        d = np.array([state_difference(x, self.goal) for x in xs])
        v = np.einsum("ti,ij,tj->t", d, self.w, d)
        du = us - self.hover
        v[:-1] += np.einsum("ti,ij,tj->t", du, self.r, du)
        return v

    def expand(self, xs, us):
        steps = us.shape[0]
        d = np.array([state_difference(x, self.goal) for x in xs])
        return Expansion(self.value(xs, us), 2 * d @ self.w, 2 * (us - self.hover) @ self.r,
                         np.array([2 * self.w] * (steps + 1)), np.array([2 * self.r] * steps),
                         np.zeros((steps, 4, 12)))


@pytest.mark.parametrize("goal_ne", [(2.0, 1.0), (-1.0, 2.5)])
def test_ilqg_flies_to_a_goal(goal_ne):
    model = Model(iris_plus())
    x0 = np.zeros(13)
    x0[2] = -1.5
    x0[6] = 1.0
    goal = x0.copy()
    goal[0:2] = goal_ne
    solution = ILQG(model).solve(GoalCost(goal, model.hover), x0, np.tile(model.hover, (60, 1)))
    assert solution.converged
    assert np.all(np.diff(solution.history) <= 1e-9), "accepted steps never raise the cost"
    assert np.linalg.norm(solution.xs[-1][0:3] - goal[0:3]) < 0.15
    assert np.allclose(model.rollout(x0, solution.us), solution.xs)
    k13, k_abs, quu = solution.absolute_controller(10)
    assert np.allclose(k13 @ solution.xs[10] + k_abs, solution.us[10])
    assert np.all(np.linalg.eigvalsh(quu) > 0)
