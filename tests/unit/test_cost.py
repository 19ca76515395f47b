"""Cost terms against finite differences in the error state (groundstation/expansion.py,
cost.py, trackingcost.py).

Perturbations follow the derivative contract: x ⊕ δ = (p + δp, v + δv, q ⊗ exp(δθ), ω + δω).
Hessians are checked by central second differences of the value along x ⊕ δ, i.e. as the
Hessian of δ ↦ l(x ⊕ δ) at δ = 0, which is what lxx claims to be.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from flightstack.core.errors import ConfigError
from flightstack.core.geometry import signed_distance
from flightstack.core.params import iris_plus
from flightstack.core.quaternion import quat_from_euler, quat_retract
from flightstack.core.world import Start, Task, World
from flightstack.core.worlds import make_world
from groundstation.cost import CostWeights, TaskCost, TaskTargets
from groundstation.expansion import CostSum, QuadraticExpansion
from groundstation.model import state_difference, state_retract
from groundstation.trackingcost import VARIANCE_FLOOR, TrackingCost

PARAMS = iris_plus()
U_HOVER = math.sqrt(PARAMS.mass_kg * PARAMS.gravity_m_s2 / (4.0 * PARAMS.thrust_coefficient))
CYLINDER = make_world("cylinder")
HALLWAY = make_world("hallway")


def retract(x, d):
    """x ⊕ d for one 13-D state and a 12-D error (the model's error-state convention)."""
    return state_retract(x, d)


def error(x, ref):
    """x ⊖ ref (12,)."""
    return state_difference(x, ref)


def random_trajectory(steps, seed=0, near_cylinder=False, attitude_scale=0.4):
    """States (steps+1, 13) and controls (steps, 4) with every term non-trivial."""
    rng = np.random.default_rng(seed)
    X = np.zeros((steps + 1, 13))
    X[:, 0] = rng.uniform(0.0, 3.0, steps + 1)
    X[:, 1] = rng.uniform(-2.0, 2.0, steps + 1)
    if near_cylinder:  # sd in (0.05, 0.6): hinge active (d_safe 0.7) at every step
        angle = rng.uniform(-math.pi, math.pi, steps + 1)
        rho = 0.5 + rng.uniform(0.05, 0.6, steps + 1)
        X[:, 0] = 5.0 + rho * np.cos(angle)
        X[:, 1] = rho * np.sin(angle)
    X[:, 2] = -1.5 + rng.normal(scale=0.3, size=steps + 1)
    X[:, 3:6] = rng.normal(size=(steps + 1, 3))
    X[:, 10:13] = rng.normal(size=(steps + 1, 3))
    for t in range(steps + 1):
        q = quat_from_euler(*rng.normal(scale=attitude_scale, size=3))
        X[t, 6:10] = q if rng.uniform() < 0.5 else -q  # either sign
    U = U_HOVER + rng.normal(scale=20.0, size=(steps, 4))
    return X, U


def fd_state_gradient(term, X, U, t, h=1e-6):
    """Central differences of value[t] along X[t] ⊕ h e_i (12,)."""
    g = np.empty(12)
    for i in range(12):
        d = np.zeros(12)
        d[i] = h
        Xp, Xm = X.copy(), X.copy()
        Xp[t] = retract(X[t], d)
        Xm[t] = retract(X[t], -d)
        g[i] = (term.value(Xp, U)[t] - term.value(Xm, U)[t]) / (2 * h)
    return g


def fd_state_hessian(term, X, U, t, h=1e-4):
    """Central second differences of value[t] along X[t] ⊕ (a e_i + b e_j)."""
    def f(d):
        Y = X.copy()
        Y[t] = retract(X[t], d)
        return term.value(Y, U)[t]

    H = np.empty((12, 12))
    for i in range(12):
        for j in range(12):
            ei = np.zeros(12)
            ej = np.zeros(12)
            ei[i] = h
            ej[j] = h
            H[i, j] = (f(ei + ej) - f(ei - ej) - f(-ei + ej) + f(-ei - ej)) / (4 * h * h)
    return H


def fd_control_gradient(term, X, U, t, h=1e-4):
    """Central differences of value[t] in U[t] (4,)."""
    g = np.empty(4)
    for i in range(4):
        Up, Um = U.copy(), U.copy()
        Up[t, i] += h
        Um[t, i] -= h
        g[i] = (term.value(X, Up)[t] - term.value(X, Um)[t]) / (2 * h)
    return g


def task_cost(world=CYLINDER, **weights):
    """The task cost with some weights replaced; w_velocity sets the vertical one too unless
    w_vertical_velocity is given (the paper's single velocity weight)."""
    if "w_velocity" in weights:
        weights.setdefault("w_vertical_velocity", weights["w_velocity"])
    return TaskCost.for_world(world, PARAMS, replace(CostWeights(), **weights))


def state(p=(0.0, 0.0, -1.5), v=(1.5, 0.0, 0.0), q=(1.0, 0.0, 0.0, 0.0), w=(0.0, 0.0, 0.0)):
    return np.concatenate([p, v, q, w]).astype(np.float64)


# --- weights and targets -------------------------------------------------------------------


def test_weights_are_the_papers_and_match_the_toml():
    expected = CostWeights(w_velocity=1e3, w_height=500.0, w_attitude=1e4, w_body_rate=250.0,
                           w_control=0.5, w_obstacle=1e4, w_vertical_velocity=1e3)
    assert CostWeights() == expected
    assert CostWeights.from_toml() == expected  # the toml has no w_vertical_velocity


def test_the_vertical_velocity_weight_weighs_only_the_vertical_error():
    cost = task_cost(w_height=0.0, w_attitude=0.0, w_body_rate=0.0, w_control=0.0,
                     w_obstacle=0.0, w_vertical_velocity=5e4)
    X = np.array([state(v=(1.5 + 0.1, 0.0, 0.0)), state(v=(1.5, 0.0, 0.1))])
    U = np.full((1, 4), PARAMS.hover_speed_rad_s)
    assert cost.value(X, U) == pytest.approx([1e3 * 0.01, 5e4 * 0.01])
    e = cost.expand(X, U)
    assert e.lxx[0, 3, 3] == pytest.approx(2e3) and e.lxx[1, 5, 5] == pytest.approx(1e5)


def test_weights_reject_unknown_missing_and_negative(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[cost]\nw_velocity = 1.0\nw_height = 1.0\nw_attitude = 1.0\n"
                    "w_body_rate = 1.0\nw_control = 1.0\nw_obstacle = 1.0\nw_typo = 2.0\n")
    with pytest.raises(ConfigError, match="unknown key 'w_typo' in \\[cost\\]"):
        CostWeights.from_toml(path)
    path.write_text("[cost]\nw_velocity = 1.0\n")
    with pytest.raises(ConfigError, match="missing key"):
        CostWeights.from_toml(path)
    with pytest.raises(ConfigError, match="w_control"):
        CostWeights(w_control=-1.0)


def test_targets_from_world_are_level_along_the_task_velocity():
    targets = TaskTargets.from_world(CYLINDER)
    assert targets.velocity_ned_m_s == (1.5, 0.0, 0.0)
    assert targets.altitude_m == 1.5
    assert targets.d_safe_m == 0.7
    assert targets.w_frd_rad_s == (0.0, 0.0, 0.0)
    np.testing.assert_allclose(targets.q_wxyz, (1.0, 0.0, 0.0, 0.0), atol=1e-15)
    east = World("east", np.empty((0, 4)), np.empty((0, 6)), np.inf, Start(0, 0, -1.5, 0.0),
                 Task((0.0, 2.0, 0.0), 2.0, 0.5))
    np.testing.assert_allclose(TaskTargets.from_world(east).q_wxyz,
                               quat_from_euler(0.0, 0.0, math.pi / 2), atol=1e-15)


def test_targets_reject_a_non_unit_quaternion():
    with pytest.raises(ConfigError, match="q_wxyz"):
        TaskTargets((1.5, 0, 0), 1.5, (1.0, 0.1, 0.0, 0.0), (0, 0, 0), 0.7)


# --- task cost: values ---------------------------------------------------------------------


def test_task_value_matches_the_formula_term_by_term():
    cost = task_cost()
    yaw = math.radians(90.0)
    x = state(p=(0.0, 3.0, -1.0), v=(2.5, 0.0, 0.0), q=quat_from_euler(0.0, 0.0, yaw),
              w=(0.1, 0.0, 0.0))
    X = np.stack([x, x])
    U = np.full((1, 4), U_HOVER + 1.0)
    expected_state = (1e3 * 1.0 + 500.0 * 0.25 + 1e4 * (2.0 - 2.0 * math.cos(yaw / 2))
                      + 250.0 * 0.01)  # obstacle 5 m away: hinge off
    np.testing.assert_allclose(cost.value(X, U), [expected_state + 0.5 * 4.0, expected_state],
                               rtol=1e-12)


def test_hover_at_the_targets_costs_nothing():
    cost = task_cost()
    X = np.stack([state(), state()])
    U = np.full((1, 4), U_HOVER)
    np.testing.assert_allclose(cost.value(X, U), [0.0, 0.0], atol=1e-9)
    e = cost.expand(X, U)
    np.testing.assert_allclose(e.lx, 0.0, atol=1e-9)
    np.testing.assert_allclose(e.lu, 0.0, atol=1e-9)


def test_attitude_uses_the_sign_of_q_nearest_the_target():
    cost = task_cost()
    q = quat_from_euler(0.1, -0.2, 0.3)
    X, Xn = np.stack([state(q=q)] * 2), np.stack([state(q=-q)] * 2)
    U = np.full((1, 4), U_HOVER)
    np.testing.assert_allclose(cost.value(Xn, U), cost.value(X, U), rtol=1e-14)
    np.testing.assert_allclose(cost.expand(Xn, U).lx, cost.expand(X, U).lx, rtol=1e-12)
    # q = -q* is the target attitude itself: no attitude cost (|q - q*|^2 would be 4e4).
    Xt = np.stack([state(q=(-1.0, 0.0, 0.0, 0.0))] * 2)
    np.testing.assert_allclose(cost.value(Xt, U), 0.0, atol=1e-9)


def test_hinge_is_off_beyond_d_safe_and_linear_inside():
    cost = task_cost()
    no_obstacle = task_cost(w_obstacle=0.0)
    U = np.full((1, 4), U_HOVER)
    for sd, hinge in [(1.0, 0.0), (0.7, 0.0), (0.3, 1e4 * 0.4), (0.1, 1e4 * 0.6)]:
        x = state(p=(5.0 - 0.5 - sd, 0.0, -1.5))
        X = np.stack([x, x])
        np.testing.assert_allclose(cost.value(X, U) - no_obstacle.value(X, U), hinge,
                                   rtol=1e-9, atol=1e-9)
    # A wall of the hallway: 0.5 m from the inner face at east 2.5.
    X = np.stack([state(p=(5.0, 2.0, -1.5))] * 2)
    np.testing.assert_allclose(task_cost(HALLWAY).value(X, U)
                               - task_cost(HALLWAY, w_obstacle=0.0).value(X, U), 1e4 * 0.2,
                               rtol=1e-9)


def test_hinge_ignores_the_ground():
    X = np.stack([state(p=(0.0, 0.0, -0.2))] * 2)  # 0.2 m above ground, far from the cylinder
    U = np.full((1, 4), U_HOVER)
    np.testing.assert_array_equal(task_cost().value(X, U),
                                  task_cost(w_obstacle=0.0).value(X, U))


def test_hinge_finds_an_obstacle_near_the_end_of_a_long_trajectory():
    steps = 30
    X = np.stack([state(p=(n, 0.0, -1.5)) for n in np.linspace(-25.0, 4.2, steps + 1)])
    U = np.full((steps, 4), U_HOVER)
    extra = task_cost().value(X, U) - task_cost(w_obstacle=0.0).value(X, U)
    assert extra[-1] == pytest.approx(1e4 * (0.7 - 0.3))
    assert np.all(extra[:-2] == 0.0)


class ExactNeighbourhood:
    """A cylinder world whose obstacles_near returns exactly the cylinders within radius_m
    (World adds a margin, which would hide a too-small query)."""

    ceiling_m = np.inf

    def __init__(self):
        self.queries = []

    def obstacles_near(self, north_m, east_m, radius_m):
        self.queries.append((north_m, east_m, radius_m))
        c = CYLINDER.cylinders
        gap = np.hypot(c[:, 0] - north_m, c[:, 1] - east_m) - c[:, 2]
        return np.ascontiguousarray(c[gap <= radius_m]), np.empty((0, 6))


def test_obstacles_are_fetched_once_around_the_whole_trajectory_plus_d_safe():
    steps = 30
    X = np.stack([state(p=(n, 0.0, -1.5)) for n in np.linspace(-25.0, 4.2, steps + 1)])
    U = np.full((steps, 4), U_HOVER)
    world = ExactNeighbourhood()
    cost = TaskCost(TaskTargets.from_world(CYLINDER), world, U_HOVER)
    extra = cost.value(X, U) - task_cost(w_obstacle=0.0).value(X, U)
    assert extra[-1] == pytest.approx(1e4 * (0.7 - 0.3))
    cost.expand(X, U)
    assert len(world.queries) == 2  # one per call
    north_m, east_m, radius_m = world.queries[0]
    assert (north_m, east_m) == pytest.approx((-10.4, 0.0))
    assert radius_m == pytest.approx(14.6 + 0.7)


# --- task cost: derivatives ----------------------------------------------------------------


@pytest.mark.parametrize("near_cylinder", [False, True])
def test_task_gradients_match_finite_differences(near_cylinder):
    cost = task_cost()
    X, U = random_trajectory(4, seed=1, near_cylinder=near_cylinder)
    e = cost.expand(X, U)
    np.testing.assert_allclose(e.l, cost.value(X, U), rtol=1e-14)
    for t in range(5):
        np.testing.assert_allclose(e.lx[t], fd_state_gradient(cost, X, U, t), rtol=1e-6,
                                   atol=1e-3)
    for t in range(4):
        np.testing.assert_allclose(e.lu[t], fd_control_gradient(cost, X, U, t), rtol=1e-7,
                                   atol=1e-6)
    if near_cylinder:  # the hinge really contributed to lx
        assert np.all(np.linalg.norm(e.lx[:, 0:2], axis=1) > 1e3)


def test_task_hessians_of_the_quadratic_terms_match_finite_differences():
    cost = task_cost(w_attitude=0.0, w_obstacle=0.0)
    X, U = random_trajectory(3, seed=2, attitude_scale=0.8)
    e = cost.expand(X, U)
    for t in range(4):
        np.testing.assert_allclose(e.lxx[t], fd_state_hessian(cost, X, U, t), rtol=1e-5,
                                   atol=2e-2)
    h = 1e-3
    for t in range(3):
        for i in range(4):
            Up, Um = U.copy(), U.copy()
            Up[t, i] += h
            Um[t, i] -= h
            np.testing.assert_allclose((cost.expand(X, Up).lu[t] - cost.expand(X, Um).lu[t])
                                       / (2 * h), e.luu[t][:, i], atol=1e-8)
        for i in range(12):
            d = np.zeros(12)
            d[i] = 1e-6
            Xp, Xm = X.copy(), X.copy()
            Xp[t] = retract(X[t], d)
            Xm[t] = retract(X[t], -d)
            np.testing.assert_allclose((cost.expand(Xp, U).lu[t] - cost.expand(Xm, U).lu[t])
                                       / 2e-6, e.lux[t][:, i], atol=1e-8)
    np.testing.assert_allclose(e.luu, np.broadcast_to(np.eye(4), (3, 4, 4)))  # 2 * 0.5


def test_attitude_hessian_is_gauss_newton():
    cost = task_cost(w_velocity=0.0, w_height=0.0, w_body_rate=0.0, w_control=0.0,
                     w_obstacle=0.0)
    X, U = random_trajectory(3, seed=3, attitude_scale=1.2)
    e = cost.expand(X, U)
    for t in range(4):
        q = X[t, 6:10]
        s = 1.0 if q[0] >= 0.0 else -1.0  # q* = identity
        # G = dq/dδθ = ½ q ⊗ [0; I], by finite differences of the retraction
        g = np.column_stack([(quat_retract(q, d) - quat_retract(q, -d)) / 2e-7
                             for d in 1e-7 * np.eye(3)])
        expected = np.zeros((12, 12))
        expected[6:9, 6:9] = 2e4 * g.T @ g  # 2 w_q GᵀG = (w_q/2) I
        np.testing.assert_allclose(e.lxx[t], expected, rtol=1e-7, atol=1e-4)
        np.testing.assert_allclose(e.lx[t, 6:9], 2e4 * s * g.T @ (s * q - [1.0, 0, 0, 0]),
                                   rtol=1e-7, atol=1e-4)  # Gᵀ r
        # The exact Hessian is (w_q/2)|q·q*| I: Gauss–Newton exceeds it by a PSD amount.
        exact = fd_state_hessian(cost, X, U, t)[6:9, 6:9]
        np.testing.assert_allclose(exact, 0.5e4 * abs(q[0]) * np.eye(3), atol=2e-2)
        assert np.linalg.eigvalsh(e.lxx[t][6:9, 6:9] - exact).min() > -1e-2


def test_hinge_curvature_is_gauss_newton_along_the_distance_gradient():
    cost = task_cost()
    base = task_cost(w_obstacle=0.0)
    X, U = random_trajectory(5, seed=4, near_cylinder=True)
    X[-1, 0:3] = (0.0, 0.0, -1.5)  # last state far away: hinge inactive
    e, e0 = cost.expand(X, U), base.expand(X, U)
    for t in range(6):
        extra = e.lxx[t] - e0.lxx[t]
        if t == 5:
            np.testing.assert_array_equal(extra, 0.0)
            np.testing.assert_array_equal(e.lx[t], e0.lx[t])
            continue
        radial = np.array([X[t, 0] - 5.0, X[t, 1], 0.0])
        radial /= np.linalg.norm(radial)  # ∇sd beside the cylinder's side
        np.testing.assert_allclose(e.lx[t, 0:3] - e0.lx[t, 0:3], -1e4 * radial, rtol=1e-12,
                                   atol=1e-9)
        expected = np.zeros((12, 12))
        expected[0:3, 0:3] = 1e4 / 0.7 * np.outer(radial, radial)
        np.testing.assert_allclose(extra, expected, rtol=1e-12, atol=1e-9)
        assert np.linalg.eigvalsh(e.lxx[t]).min() > -1e-9


def test_task_final_step_has_no_control_term():
    cost = task_cost()
    X, U = random_trajectory(2, seed=5)
    U2 = U + 50.0
    np.testing.assert_array_equal(cost.value(X, U)[-1], cost.value(X, U2)[-1])
    assert cost.value(X, U)[0] != cost.value(X, U2)[0]
    e = cost.expand(X, U)
    assert e.lx.shape == (3, 12) and e.lxx.shape == (3, 12, 12)
    assert e.lu.shape == (2, 4) and e.luu.shape == (2, 4, 4) and e.lux.shape == (2, 4, 12)


def test_task_rejects_mismatched_lengths():
    X, U = random_trajectory(3)
    with pytest.raises(ValueError, match="T\\+1"):
        task_cost().value(X, U[:2])


# --- tracking cost -------------------------------------------------------------------------


def random_covariances(n, seed=0, scale=0.1):
    rng = np.random.default_rng(seed)
    a = rng.normal(scale=scale, size=(n, 12, 12))
    return a @ np.swapaxes(a, 1, 2) + 1e-2 * np.eye(12)


def test_tracking_at_the_mean_is_the_normalizer_with_zero_gradient():
    mu, _ = random_trajectory(4, seed=6)
    sigma = random_covariances(5)
    cost = TrackingCost(mu, sigma)
    U = np.zeros((4, 4))
    e = cost.expand(mu, U)
    expected = [0.5 * np.linalg.slogdet(2 * math.pi * s)[1] for s in sigma]
    np.testing.assert_allclose(cost.value(mu, U), expected, rtol=1e-10)
    np.testing.assert_allclose(e.lx, 0.0, atol=1e-12)
    np.testing.assert_allclose(e.lxx, np.linalg.inv(sigma), rtol=1e-8, atol=1e-8)
    for t in (0, 4):  # the exact Hessian at the mean is Σ⁻¹ too
        np.testing.assert_allclose(fd_state_hessian(cost, mu, U, t, h=1e-3), e.lxx[t],
                                   rtol=1e-5, atol=1e-4)
    assert not np.any(e.lu) and not np.any(e.luu) and not np.any(e.lux)


def test_tracking_value_is_the_gaussian_negative_log_likelihood():
    mu, _ = random_trajectory(3, seed=7)
    X, U = random_trajectory(3, seed=8, attitude_scale=0.8)
    sigma = random_covariances(4, seed=1)
    values = TrackingCost(mu, sigma).value(X, U)
    for t in range(4):
        d = error(X[t], mu[t])
        expected = (0.5 * d @ np.linalg.solve(sigma[t], d)
                    + 0.5 * np.linalg.slogdet(2 * math.pi * sigma[t])[1])
        assert values[t] == pytest.approx(expected, rel=1e-10)


def test_tracking_gradient_and_gauss_newton_hessian():
    mu, _ = random_trajectory(3, seed=9)
    X, U = random_trajectory(3, seed=10, attitude_scale=1.0)
    sigma = random_covariances(4, seed=2)
    cost = TrackingCost(mu, sigma)
    e = cost.expand(X, U)
    for t in range(4):
        np.testing.assert_allclose(e.lx[t], fd_state_gradient(cost, X, U, t), rtol=1e-6,
                                   atol=1e-4)
        # J = d(x ⊕ ε ⊖ μ)/dε by finite differences; lxx must be Jᵀ Σ⁻¹ J.
        jac = np.empty((12, 12))
        for i in range(12):
            d = np.zeros(12)
            d[i] = 1e-6
            jac[:, i] = (error(retract(X[t], d), mu[t]) - error(retract(X[t], -d), mu[t])) / 2e-6
        np.testing.assert_allclose(e.lxx[t], jac.T @ np.linalg.inv(sigma[t]) @ jac, rtol=1e-6,
                                   atol=1e-4)
        assert np.linalg.eigvalsh(e.lxx[t]).min() > 0.0
        assert not np.allclose(jac[6:9, 6:9], np.eye(3), atol=1e-3)  # J_r⁻¹ was needed


def test_tracking_ignores_the_sign_of_either_quaternion():
    mu, _ = random_trajectory(2, seed=11)
    X, U = random_trajectory(2, seed=12)
    sigma = random_covariances(3, seed=3)
    value = TrackingCost(mu, sigma).value(X, U)
    X2, mu2 = X.copy(), mu.copy()
    X2[:, 6:10] *= -1.0
    mu2[:, 6:10] *= -1.0
    np.testing.assert_allclose(TrackingCost(mu, sigma).value(X2, U), value, rtol=1e-12)
    np.testing.assert_allclose(TrackingCost(mu2, sigma).value(X, U), value, rtol=1e-12)


def test_tracking_floors_a_singular_covariance():
    mu, U = random_trajectory(2, seed=13)[0], np.zeros((2, 4))
    sigma = np.zeros((3, 12, 12))
    sigma[1] = np.diag([1.0] * 11 + [-1.0])  # indefinite
    cost = TrackingCost(mu, sigma)
    np.testing.assert_allclose(cost.precision[0], np.eye(12) / VARIANCE_FLOOR)
    assert cost.log_normalizer[0] == pytest.approx(6.0 * math.log(2 * math.pi * VARIANCE_FLOOR))
    assert cost.precision[1][11, 11] == pytest.approx(1.0 / VARIANCE_FLOOR)
    assert np.all(np.isfinite(cost.expand(mu + 1.0, U).lxx))


def test_tracking_is_finite_on_extreme_inputs():
    steps = 4
    mu = np.zeros((steps + 1, 13))
    mu[:, 6] = 1.0
    mu[2, 0:6] = -1e300
    mu[3, 6:10] = (1e300, -1e300, 1e300, 0.0)
    sigma = np.zeros((steps + 1, 12, 12))
    sigma[1] = 1e300 * np.eye(12)
    sigma[2] = np.ones((12, 12))  # rank 1
    sigma[4] = random_covariances(1)[0]
    X = np.zeros((steps + 1, 13))
    X[0, 0:6] = 1e300
    X[1, 6:10] = 0.0  # zero quaternion
    X[2, 0:13] = 1e300
    X[3, 6:10] = (-1e-300, 0.0, 1e-300, 0.0)
    X[4, 6:10] = (0.0, 1.0, 0.0, 0.0)  # 180 degrees from the mean
    X[4, 10:13] = -1e308
    U = np.full((steps, 4), 1e300)
    cost = TrackingCost(mu, sigma)
    e = cost.expand(X, U)
    for name in ("l", "lx", "lu", "lxx", "luu", "lux"):
        assert np.all(np.isfinite(getattr(e, name))), name
    assert np.all(np.isfinite(cost.value(X, U)))
    assert np.all(np.isfinite(cost.precision)) and np.all(np.isfinite(cost.log_normalizer))


def test_tracking_rejects_bad_shapes_and_non_finite_input():
    mu = np.zeros((3, 13))
    with pytest.raises(ValueError, match="sigma"):
        TrackingCost(mu, np.zeros((2, 12, 12)))
    with pytest.raises(ValueError, match="finite"):
        TrackingCost(mu, np.full((3, 12, 12), np.nan))
    with pytest.raises(ValueError, match="got X"):
        TrackingCost(mu, np.zeros((3, 12, 12))).value(np.zeros((4, 13)), np.zeros((3, 4)))


# --- sums ----------------------------------------------------------------------------------


def test_cost_sum_adds_values_and_expansions():
    X, U = random_trajectory(4, seed=14, near_cylinder=True)
    mu, _ = random_trajectory(4, seed=15)
    task = task_cost()
    tracking = TrackingCost(mu, random_covariances(5, seed=4))
    total = CostSum([task, tracking])
    np.testing.assert_allclose(total.value(X, U), task.value(X, U) + tracking.value(X, U),
                               rtol=1e-14)
    e, a, b = total.expand(X, U), task.expand(X, U), tracking.expand(X, U)
    for name in ("l", "lx", "lu", "lxx", "luu", "lux"):
        np.testing.assert_allclose(getattr(e, name), getattr(a, name) + getattr(b, name),
                                   rtol=1e-14)
    assert np.any(a.lx) and np.any(b.lx) and np.any(a.lu)
    zero = QuadraticExpansion.zeros(4)
    assert zero.steps == 4
    np.testing.assert_array_equal((a + zero).lxx, a.lxx)
    with pytest.raises(ValueError):
        CostSum([])


def test_signed_distance_reference_for_the_hinge_tests():
    """The hinge tests above rely on the cylinder at north 5, radius 0.5."""
    p = np.array([4.2, 0.0, -1.5])
    assert signed_distance(p, CYLINDER.cylinders, CYLINDER.walls, np.inf, False) == \
        pytest.approx(0.3)
