"""Quadrotor dynamics against closed forms and finite differences (core/dynamics.py).

Reference values come from the equations in dynamics.py's docstring evaluated by hand: hover
speed sqrt(m g / (4 k_f)), free fall z0 + g t^2 / 2, yaw reaction k_m k_f sum(spin_i w_i^2) / Izz,
rotor drag -lambda_1 sum|w_i| v / m, first-order motor lag w* - (w* - w0) exp(-t / tau).
"""

from __future__ import annotations

import dataclasses
import inspect
import math

import numpy as np
import pytest

from flightstack.core.dynamics import (
    CONTACT_STIFFNESS_N_M,
    SUBSTEPS,
    continuous_jacobians,
    derivative,
    integrate,
    integrate_with_jacobian,
    jacobian,
    model_step,
    model_step_jacobians,
    model_trajectory_jacobians,
    rotor_targets,
    vehicle_step,
)
from flightstack.core.layout import CONTROL_PERIOD_S, STATE
from flightstack.core.params import P_W_MAX, P_W_MIN, iris_plus, model_error_pair
from flightstack.core.quaternion import quat_from_euler, tilt_angle
from flightstack.core.worlds import make_world
from flightstack.sim.sensors import NoiseStd, Sensors

IRIS = iris_plus()
P = IRIS.packed()
HOVER = IRIS.hover_speed_rad_s
G = IRIS.gravity_m_s2
SPIN = np.asarray(IRIS.rotor_spin)
H = CONTROL_PERIOD_S / SUBSTEPS
"""RK4 substep length of vehicle_step and model_step."""


def vehicle_state(p_ned=(0.0, 0.0, -50.0), v_ned=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0),
                  w_frd=(0.0, 0.0, 0.0), rotors=(HOVER,) * 4) -> np.ndarray:
    """A 17-D vehicle state; 50 m up by default, far from the ground."""
    s = np.zeros(STATE.vehicle_size)
    s[STATE.p_ned] = p_ned
    s[STATE.v_ned] = v_ned
    s[STATE.q_wxyz] = quat_from_euler(*euler)
    s[STATE.w_frd] = w_frd
    s[STATE.rotor_speed] = rotors
    return s


def fly(s, target, steps, contact=False):
    """``steps`` control periods of vehicle_step under constant targets."""
    target = np.asarray(target, dtype=np.float64)
    for _ in range(steps):
        s = vehicle_step(s, target, P, contact=contact)
    return s


def ds_dt(s, target, lag=True, contact=False, p=P):
    """derivative() into a new array."""
    out = np.empty(STATE.vehicle_size)
    derivative(np.asarray(s, dtype=np.float64), np.asarray(target, dtype=np.float64), p, lag,
               contact, out)
    return out


# ---- hover and free fall ------------------------------------------------------------------

def test_hover_speed_closed_form():
    assert HOVER == pytest.approx(math.sqrt(1.5 * 9.80665 / (4 * 5.84e-6)), rel=1e-12)
    assert HOVER == pytest.approx(793.7, abs=0.5)  # iris_plus.toml [derived]


def test_hover_speed_holds_altitude_for_two_seconds():
    s0 = vehicle_state()
    s = fly(s0, [HOVER] * 4, steps=40, contact=True)
    assert abs(s[2] - s0[2]) < 1e-6
    np.testing.assert_allclose(s[STATE.v_ned], 0.0, atol=1e-9)
    np.testing.assert_allclose(s[STATE.w_frd], 0.0, atol=1e-9)
    np.testing.assert_allclose(s[STATE.q_wxyz], [1.0, 0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(s[STATE.rotor_speed], HOVER, rtol=1e-12)


def test_one_percent_above_hover_climbs_at_the_thrust_excess():
    # Thrust (1.01)^2 m g: net upward acceleration 0.0201 g (no drag at v_perp = 0).
    w = 1.01 * HOVER
    s0 = vehicle_state(rotors=(w,) * 4)
    s = fly(s0, [w] * 4, steps=10)
    t = 10 * CONTROL_PERIOD_S
    a_up = (1.01**2 - 1.0) * G
    assert s[2] - s0[2] == pytest.approx(-0.5 * a_up * t * t, rel=1e-9)
    assert s[5] == pytest.approx(-a_up * t, rel=1e-9)


def test_free_fall_is_exact_quadratic():
    s0 = vehicle_state(p_ned=(1.0, 2.0, -100.0), rotors=(0.0,) * 4)
    s = s0
    for k in range(1, 21):
        s = vehicle_step(s, np.zeros(4), P, contact=False)
        t = k * CONTROL_PERIOD_S
        assert s[2] == pytest.approx(-100.0 + 0.5 * G * t * t, abs=1e-10)
        assert s[5] == pytest.approx(G * t, abs=1e-11)
    np.testing.assert_array_equal(s[0:2], [1.0, 2.0])
    np.testing.assert_array_equal(s[3:5], 0.0)


# ---- yaw reaction -------------------------------------------------------------------------

DELTA = 20.0
"""Differential rotor speed for the yaw tests, rad/s."""


def yaw_split_speeds():
    """CCW rotors (spin +1: motors 1, 2) at hover + DELTA, CW ones at hover - DELTA."""
    return HOVER + SPIN * DELTA


def test_spin_signs_are_px4_quad_x():
    np.testing.assert_array_equal(SPIN, [1.0, 1.0, -1.0, -1.0])


def test_yaw_reaction_sign_and_size():
    w = yaw_split_speeds()
    kf, km, izz = IRIS.thrust_coefficient, IRIS.moment_constant_m, IRIS.inertia_kg_m2[2]
    expected = km * kf * np.sum(SPIN * w * w) / izz
    # By hand: sum spin_i (h + spin_i D)^2 = 8 h D, so 8 k_m k_f h D / Izz.
    assert expected == pytest.approx(8 * km * kf * HOVER * DELTA / izz, rel=1e-12)
    assert expected > 0  # CCW rotors faster: the body yaws clockwise seen from above (+FRD)
    s = vehicle_state(rotors=w)
    assert ds_dt(s, w)[12] == pytest.approx(expected, rel=1e-12)
    f, _, _ = continuous_jacobians(s, w, P)
    assert f[12] == pytest.approx(expected, rel=1e-12)
    # Total thrust changes only by 4 k_f D^2 (0.06 %): no large vertical acceleration.
    assert abs(ds_dt(s, w)[5]) == pytest.approx(4 * kf * DELTA**2 / IRIS.mass_kg, rel=1e-9)


def test_yaw_reaction_integrates_to_linear_yaw_rate_without_drag():
    # With lambda_1 = 0 nothing opposes the yaw torque (Ixx = Iyy: no gyroscopic z term).
    w = yaw_split_speeds()
    alpha = 8 * IRIS.moment_constant_m * IRIS.thrust_coefficient * HOVER * DELTA / (
        IRIS.inertia_kg_m2[2])
    p = dataclasses.replace(IRIS, rotor_drag_coefficient=0.0).packed()
    s = vehicle_step(vehicle_state(rotors=w), w, p, contact=False)
    assert s[12] == pytest.approx(alpha * CONTROL_PERIOD_S, rel=1e-12)
    yaw = math.atan2(2 * (s[6] * s[9] + s[7] * s[8]), 1 - 2 * (s[8] ** 2 + s[9] ** 2))
    assert yaw == pytest.approx(0.5 * alpha * CONTROL_PERIOD_S**2, rel=1e-3)


def test_yaw_reaction_with_rotor_drag_damping():
    # Rotor drag on the hubs' tangential speed w_z |r_i| damps yaw:
    # dw_z/dt = alpha - beta w_z, beta = lambda_1 sum_i w_i (x_i^2 + y_i^2) / Izz.
    w = yaw_split_speeds()
    izz = IRIS.inertia_kg_m2[2]
    alpha = 8 * IRIS.moment_constant_m * IRIS.thrust_coefficient * HOVER * DELTA / izz
    r = np.asarray(IRIS.rotor_positions_frd_m)
    beta = IRIS.rotor_drag_coefficient * np.sum(w * (r[:, 0] ** 2 + r[:, 1] ** 2)) / izz
    s = fly(vehicle_state(rotors=w), w, steps=1)
    t = CONTROL_PERIOD_S
    assert s[12] == pytest.approx(alpha / beta * (1 - math.exp(-beta * t)), rel=1e-6)
    assert s[12] < 0.99 * alpha * t  # the damping is visible at this size


def test_cw_rotors_faster_yaws_negative():
    w = HOVER - SPIN * DELTA
    assert ds_dt(vehicle_state(rotors=w), w)[12] < 0


# ---- rotor drag ---------------------------------------------------------------------------

def test_rotor_drag_decelerates_level_coasting_vehicle():
    v = np.array([2.0, 0.0, 0.0])
    s = vehicle_state(v_ned=v)
    f = ds_dt(s, s[STATE.rotor_speed])
    lam, m = IRIS.rotor_drag_coefficient, IRIS.mass_kg
    expected = -lam * 4 * HOVER * v / m
    assert expected[0] == pytest.approx(-0.74064, abs=1e-5)  # 1.75e-4 * 3174.17 * 2 / 1.5
    np.testing.assert_allclose(f[STATE.v_ned], expected, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(f[STATE.p_ned], v, rtol=0, atol=0)


def test_rotor_drag_shows_in_the_accelerometer():
    # The accelerometer (specific force, body FRD) sees drag and thrust but not gravity.
    v = np.array([2.0, 0.0, 0.0])
    s = vehicle_state(v_ned=v)
    sensors = Sensors(np.random.default_rng(0), NoiseStd().scaled(0.0), home_alt_m=488.0)
    frame = sensors.sample(0.0, s, s[STATE.rotor_speed], P, make_world("cylinder"), False)
    lam, m = IRIS.rotor_drag_coefficient, IRIS.mass_kg
    expected = np.array([-lam * 4 * HOVER * v[0] / m, 0.0, -G])
    np.testing.assert_allclose(frame.specific_force_frd_m_s2, expected, rtol=1e-9, atol=1e-12)


def test_rotor_drag_acts_in_body_frame_when_yawed():
    # Yawed 90 deg and coasting east: body x is east, so drag is still along -v.
    v = np.array([0.0, 2.0, 0.0])
    s = vehicle_state(v_ned=v, euler=(0.0, 0.0, math.pi / 2))
    f = ds_dt(s, s[STATE.rotor_speed])
    expected = -IRIS.rotor_drag_coefficient * 4 * HOVER * v / IRIS.mass_kg
    np.testing.assert_allclose(f[STATE.v_ned], expected, rtol=1e-9, atol=1e-12)


# ---- quaternion norm ----------------------------------------------------------------------

def test_quaternion_norm_stays_unit_while_tumbling():
    s = vehicle_state(w_frd=(6.0, -4.0, 9.0), v_ned=(1.0, -2.0, 0.5),
                      rotors=(600.0, 900.0, 750.0, 1000.0))
    target = np.array([650.0, 1050.0, 500.0, 950.0])
    norms = []
    for _ in range(100):
        s = vehicle_step(s, target, P, contact=False)
        norms.append(np.linalg.norm(s[STATE.q_wxyz]))
    assert np.max(np.abs(np.asarray(norms) - 1.0)) < 1e-12
    assert tilt_angle(s[STATE.q_wxyz]) > 0.1  # it really did tumble


# ---- motor lag ----------------------------------------------------------------------------

def rk4_decay_factor(z):
    """RK4's amplification of y' = -y / tau over one step, z = h / tau."""
    return 1 - z + z**2 / 2 - z**3 / 6 + z**4 / 24


@pytest.mark.parametrize(("start", "target", "tau"), [
    (400.0, 800.0, IRIS.time_constant_up_s),
    (800.0, 400.0, IRIS.time_constant_down_s),
])
def test_motor_lag_first_order(start, target, tau):
    s = vehicle_state(rotors=(start,) * 4)
    for k in range(1, 7):
        s = vehicle_step(s, np.full(4, target), P, contact=False)
        t = k * CONTROL_PERIOD_S
        exact = target + (start - target) * math.exp(-t / tau)
        rk4 = target + (start - target) * rk4_decay_factor(H / tau) ** (k * SUBSTEPS)
        np.testing.assert_allclose(s[STATE.rotor_speed], rk4, rtol=1e-12)
        np.testing.assert_allclose(s[STATE.rotor_speed], exact, atol=5e-3)


def test_motor_lag_time_constants():
    assert IRIS.time_constant_up_s == 0.0125
    assert IRIS.time_constant_down_s == 0.025
    up = ds_dt(vehicle_state(rotors=(400.0,) * 4), [800.0] * 4)
    down = ds_dt(vehicle_state(rotors=(800.0,) * 4), [400.0] * 4)
    np.testing.assert_allclose(up[STATE.rotor_speed], 400.0 / 0.0125, rtol=1e-12)
    np.testing.assert_allclose(down[STATE.rotor_speed], -400.0 / 0.025, rtol=1e-12)
    held = ds_dt(vehicle_state(rotors=(400.0,) * 4), [800.0] * 4, lag=False)
    np.testing.assert_array_equal(held[STATE.rotor_speed], 0.0)


# ---- rotor speed limits -------------------------------------------------------------------

def test_rotor_targets_clip_and_slope():
    assert P[P_W_MIN] == 100.0 and P[P_W_MAX] == 1100.0
    target, slope = rotor_targets(np.array([50.0, 500.0, 1100.0, 1500.0]), P, P[P_W_MIN])
    np.testing.assert_array_equal(target, [100.0, 500.0, 1100.0, 1100.0])
    np.testing.assert_array_equal(slope, [0.0, 1.0, 1.0, 0.0])
    target, slope = rotor_targets(np.array([50.0, -5.0, 0.0, 1200.0]), P, 0.0)
    np.testing.assert_array_equal(target, [50.0, 0.0, 0.0, 1100.0])
    np.testing.assert_array_equal(slope, [1.0, 0.0, 1.0, 0.0])


def test_rotor_bias_scale_multiplies():
    true, _ = model_error_pair("rotor-bias")
    p_true = true.packed()
    target, slope = rotor_targets(np.array([500.0, 500.0, 500.0, 500.0]), p_true, 100.0)
    # Right-hand rotors are motors 1 (front-right) and 4 (back-right).
    np.testing.assert_allclose(target, [540.0, 500.0, 500.0, 540.0], rtol=1e-15)
    np.testing.assert_allclose(slope, [1.08, 1.0, 1.0, 1.08], rtol=1e-15)
    # The bias applies before the limit: 1050 * 1.08 = 1134 clips to 1100 with slope 0.
    target, slope = rotor_targets(np.array([1050.0] * 4), p_true, 100.0)
    np.testing.assert_allclose(target, [1100.0, 1050.0, 1050.0, 1100.0], rtol=1e-15)
    np.testing.assert_array_equal(slope, [0.0, 1.0, 1.0, 0.0])


def test_model_step_clips_commands():
    x = vehicle_state()[:13]
    np.testing.assert_array_equal(model_step(x, [2000.0] * 4, P), model_step(x, [1100.0] * 4, P))
    np.testing.assert_array_equal(model_step(x, [0.0] * 4, P), model_step(x, [100.0] * 4, P))


# ---- Jacobians ----------------------------------------------------------------------------

def random_vehicle_state(rng):
    """Tilted, spinning, moving, rotors spread away from the targets (no lag switch)."""
    euler = rng.uniform([-0.6, -0.6, -math.pi], [0.6, 0.6, math.pi])
    # Position near the origin: it does not enter the dynamics and keeps round-off small.
    return vehicle_state(p_ned=rng.uniform(-0.1, 0.1, 3), v_ned=rng.uniform(-3, 3, 3),
                         euler=euler, w_frd=rng.uniform(-2, 2, 3),
                         rotors=rng.uniform(500, 1000, 4))


def central_difference(fun, x, eps):
    """Columns d fun / d x_k by central differences with per-component steps eps (k,)."""
    cols = []
    for k in range(len(x)):
        e = np.zeros(len(x))
        e[k] = eps[k]
        cols.append((fun(x + e) - fun(x - e)) / (2 * eps[k]))
    return np.stack(cols, axis=1)


def assert_jacobian_close(analytic, numeric, rel):
    """Entry-wise agreement relative to each entry, with a floor at rel x the largest entry."""
    scale = np.max(np.abs(numeric))
    err = np.abs(analytic - numeric)
    bound = rel * np.maximum(np.abs(numeric), 1e-3 * scale) + 1e-12
    worst = np.unravel_index(np.argmax(err / bound), err.shape)
    assert np.all(err <= bound), (
        f"entry {worst}: analytic {analytic[worst]:.9g} numeric {numeric[worst]:.9g}")


@pytest.mark.parametrize("lag", [True, False])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_continuous_jacobians_match_finite_differences(lag, seed):
    rng = np.random.default_rng(seed)
    s = random_vehicle_state(rng)
    # Targets on both sides of the rotor speeds: up and down time constants both appear.
    u = s[STATE.rotor_speed] + np.array([150.0, -120.0, 90.0, -60.0])
    f, a, b = continuous_jacobians(s, u, P, lag=lag)
    target, _ = rotor_targets(u, P, 0.0)
    np.testing.assert_array_equal(f, ds_dt(s, target, lag=lag))
    eps_s = 1e-6 * np.maximum(1.0, np.abs(s))
    a_fd = central_difference(lambda z: ds_dt(z, target, lag=lag), s, eps_s)
    assert_jacobian_close(a, a_fd, rel=1e-6)
    b_fd = central_difference(lambda v: continuous_jacobians(s, v, P, lag=lag)[0], u,
                              np.full(4, 1e-3))
    assert_jacobian_close(b, b_fd, rel=1e-6)
    if lag:
        up, down = 1 / IRIS.time_constant_up_s, 1 / IRIS.time_constant_down_s
        np.testing.assert_allclose(np.diag(b[13:17]), [up, down, up, down], rtol=1e-12)
    else:
        np.testing.assert_array_equal(b, 0.0)
    # The rotor-speed columns carry the thrust: a nonzero block, so the check has teeth.
    assert np.max(np.abs(a[3:6, 13:17])) > 1e-3


def test_continuous_jacobians_with_rotor_bias():
    true, _ = model_error_pair("rotor-bias")
    p = true.packed()
    s = random_vehicle_state(np.random.default_rng(7))
    u = s[STATE.rotor_speed] + np.array([100.0, -100.0, 50.0, -50.0])
    _, _, b = continuous_jacobians(s, u, p)
    b_fd = central_difference(lambda v: continuous_jacobians(s, v, p)[0], u, np.full(4, 1e-3))
    assert_jacobian_close(b, b_fd, rel=1e-6)
    assert b[13, 0] == pytest.approx(1.08 / IRIS.time_constant_up_s, rel=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_model_step_jacobians_match_finite_differences(seed):
    rng = np.random.default_rng(10 + seed)
    x = random_vehicle_state(rng)[:13]
    u = rng.uniform(500, 1000, 4)
    x_next, fx, fu = model_step_jacobians(x, u, P)
    np.testing.assert_array_equal(x_next, model_step(x, u, P))
    fx_fd = central_difference(lambda z: model_step(z, u, P), x, np.full(13, 1e-6))
    assert_jacobian_close(fx, fx_fd, rel=1e-6)
    fu_fd = central_difference(lambda v: model_step(x, v, P), u, np.full(4, 1e-3))
    assert_jacobian_close(fu, fu_fd, rel=1e-6)
    assert fx.shape == (13, 13) and fu.shape == (13, 4)


@pytest.mark.parametrize("substeps", [1, 2])
def test_model_step_jacobians_few_substeps_match_finite_differences(substeps):
    # The planner's setting (2 substeps; 1 is the cheapest): the first-substep shortcut and the
    # chaining across substeps are both exercised, with h up to the whole period.
    rng = np.random.default_rng(20 + substeps)
    x = random_vehicle_state(rng)[:13]
    u = rng.uniform(500, 1000, 4)
    x_next, fx, fu = model_step_jacobians(x, u, P, substeps=substeps)

    def step(z, v):
        return model_step(z, v, P, substeps=substeps)

    np.testing.assert_array_equal(x_next, step(x, u))
    assert_jacobian_close(fx, central_difference(lambda z: step(z, u), x, np.full(13, 1e-6)),
                          rel=1e-6)
    assert_jacobian_close(fu, central_difference(lambda v: step(x, v), u, np.full(4, 1e-3)),
                          rel=1e-6)


def test_integrate_with_jacobian_with_motor_lag_matches_finite_differences():
    # The 17 x 21 path (motor lag carried): Phi = d s_next / d s and Gamma = d s_next / d target,
    # targets on both sides of the speeds so both time constants appear, away from the switch.
    s = random_vehicle_state(np.random.default_rng(4))
    target = s[STATE.rotor_speed] + np.array([150.0, -120.0, 90.0, -60.0])
    s_next, phi, gam = integrate_with_jacobian(s, target, P, H, 4, True)
    np.testing.assert_array_equal(s_next, integrate(s, target, P, H, 4, True, False))

    def run(z, w):
        return integrate(z, w, P, H, 4, True, False)

    eps = 1e-6 * np.maximum(1.0, np.abs(s))
    assert_jacobian_close(phi, central_difference(lambda z: run(z, target), s, eps), rel=1e-6)
    assert_jacobian_close(gam, central_difference(lambda w: run(s, w), target, np.full(4, 1e-3)),
                          rel=1e-6)
    assert np.max(np.abs(gam[13:17])) > 0.1  # the lag rows respond to the targets


def test_integrate_with_jacobian_without_lag_holds_rotor_rows():
    s = random_vehicle_state(np.random.default_rng(5))
    _, phi, gam = integrate_with_jacobian(s, s[STATE.rotor_speed], P, H, 3, False)
    np.testing.assert_array_equal(phi[13:17], np.eye(17)[13:17])
    np.testing.assert_array_equal(gam, 0.0)


def test_jacobian_overwrites_every_entry():
    # jacobian writes into a caller's array: stale contents must not leak through.
    s = random_vehicle_state(np.random.default_rng(6))
    target = s[STATE.rotor_speed] + 50.0
    a_nan = np.full((17, 17), np.nan)
    a_zero = np.zeros((17, 17))
    jacobian(s, target, P, True, a_nan)
    jacobian(s, target, P, True, a_zero)
    np.testing.assert_array_equal(a_nan, a_zero)


def trajectory(rng, steps):
    """States and commands of a random open-loop run of the model (some commands clipped)."""
    x0 = random_vehicle_state(rng)[:13]
    u = rng.uniform(50.0, 1200.0, (steps, 4))
    return x0, u


def step_loop(x0, u, substeps):
    """X (T+1, 13) by model_step, one step at a time (the reference)."""
    xs = [x0]
    for t in range(u.shape[0]):
        xs.append(model_step(xs[-1], u[t], P, substeps=substeps))
    return np.array(xs)


@pytest.mark.parametrize("substeps", [1, 2, SUBSTEPS])
def test_the_planners_allocation_free_step_equals_model_step(substeps):
    """model_step_into, as the planner's open-loop rollout runs it (no bias), to the bit."""
    from groundstation.model import rollout_open_loop

    x0, u = trajectory(np.random.default_rng(30), 12)
    xs = rollout_open_loop(x0, u, P, CONTROL_PERIOD_S / substeps, substeps, np.zeros(12))
    np.testing.assert_array_equal(xs, step_loop(x0, u, substeps))


@pytest.mark.parametrize("substeps", [1, 2, SUBSTEPS])
def test_model_trajectory_jacobians_equal_per_step(substeps):
    x0, u = trajectory(np.random.default_rng(31), 9)
    xs = step_loop(x0, u, substeps)[:-1]
    x_next, fx, fu = model_trajectory_jacobians(xs, u, P, CONTROL_PERIOD_S, substeps)
    assert x_next.shape == (9, 13) and fx.shape == (9, 13, 13) and fu.shape == (9, 13, 4)
    for t in range(9):
        ref = model_step_jacobians(xs[t], u[t], P, substeps=substeps)
        np.testing.assert_array_equal(x_next[t], ref[0])
        np.testing.assert_array_equal(fx[t], ref[1])
        np.testing.assert_array_equal(fu[t], ref[2])
    # The rollout's own next states: the batch kernel linearizes along that same trajectory.
    np.testing.assert_array_equal(x_next[:-1], xs[1:])


def test_model_kernels_default_to_the_control_period():
    """model_step's defaults step as the trajectory kernel at the control period; the kernel's
    own defaults are read off its signature (calling it without them would compile another
    specialization, a minute on a fresh machine, that no caller uses)."""
    x0, u = trajectory(np.random.default_rng(32), 3)
    x_next, _, _ = model_trajectory_jacobians(np.tile(x0, (3, 1)), u, P, CONTROL_PERIOD_S,
                                              SUBSTEPS)
    np.testing.assert_array_equal(x_next[0], model_step(x0, u[0], P))
    defaults = inspect.signature(model_trajectory_jacobians.py_func).parameters
    assert (defaults["dt"].default, defaults["substeps"].default) == (CONTROL_PERIOD_S, SUBSTEPS)


def test_model_step_jacobians_clipped_rotor_has_zero_column():
    x = random_vehicle_state(np.random.default_rng(3))[:13]
    _, _, fu = model_step_jacobians(x, np.array([700.0, 1500.0, 50.0, 800.0]), P)
    np.testing.assert_array_equal(fu[:, 1], 0.0)
    np.testing.assert_array_equal(fu[:, 2], 0.0)
    assert np.max(np.abs(fu[:, 0])) > 0 and np.max(np.abs(fu[:, 3])) > 0


def test_model_step_holds_rotor_speeds_without_lag():
    # The model's rotors run at u for the whole period: one step at 1.01 hover equals the
    # closed form of a constant 0.0201 g climb.
    x = vehicle_state()[:13]
    x_next = model_step(x, [1.01 * HOVER] * 4, P)
    a_up = (1.01**2 - 1.0) * G
    assert x_next[2] - x[2] == pytest.approx(-0.5 * a_up * CONTROL_PERIOD_S**2, rel=1e-9)


# ---- ground contact -----------------------------------------------------------------------

def test_dropped_vehicle_comes_to_rest_on_the_ground():
    s = vehicle_state(p_ned=(0.0, 0.0, -0.3), rotors=(0.0,) * 4)
    s = fly(s, np.zeros(4), steps=40, contact=True)
    half_height = 0.5 * IRIS.collision_box_m[2]
    assert s[2] == pytest.approx(-half_height, abs=5e-3)
    # Static sag of the four corner springs: m g / (4 k) = 1.23 mm below -h/2.
    sag = IRIS.mass_kg * G / (4 * CONTACT_STIFFNESS_N_M)
    assert s[2] == pytest.approx(-half_height + sag, abs=1e-5)
    assert tilt_angle(s[STATE.q_wxyz]) < 1e-6
    np.testing.assert_allclose(s[STATE.v_ned], 0.0, atol=1e-4)
    np.testing.assert_allclose(s[STATE.w_frd], 0.0, atol=1e-4)


def test_tilted_drop_settles_level():
    s = vehicle_state(p_ned=(0.0, 0.0, -0.4), euler=(0.3, -0.2, 0.5), rotors=(0.0,) * 4)
    s = fly(s, np.zeros(4), steps=60, contact=True)
    assert s[2] == pytest.approx(-0.5 * IRIS.collision_box_m[2], abs=5e-3)
    assert tilt_angle(s[STATE.q_wxyz]) < 1e-2
    np.testing.assert_allclose(s[STATE.v_ned], 0.0, atol=1e-3)
    np.testing.assert_allclose(s[STATE.w_frd], 0.0, atol=1e-2)


def test_contact_off_falls_through_the_ground():
    s = vehicle_state(p_ned=(0.0, 0.0, -0.3), rotors=(0.0,) * 4)
    s = integrate(s, np.zeros(4), P, H, 6 * SUBSTEPS, True, False)  # 0.3 s: falls 0.441 m
    assert s[2] == pytest.approx(-0.3 + 0.5 * G * 0.3**2, abs=1e-10)
    assert s[2] > 0.5 * IRIS.collision_box_m[2]  # the whole box is below the ground
