"""Cost terms of the offline iLQG and the MPC, with their second-order expansions.

Paper §V-A (task cost) and eq. (5) (the MPC's surrogate cost); reference
docs/algorithm.md §5.3 and §6.2. Shapes: a trajectory has states X (T+1, 13) and controls
U (T, 4); index T is the final state, which has no control.

The term interface (all that iLQG, the MPC and CostSum rely on) is two methods:

- ``value(X, U) -> (T+1,)``: the cost of each step; entry T depends on X[T] only.
- ``expand(X, U) -> QuadraticExpansion``: l, lx, lu, lxx, luu, lux (docs/style.md principle 8).

Derivatives are taken in the 12-D error state δx = (δp, δv, δθ, δw) at each X_t itself, with
the attitude perturbed on the body side, q = q_t ⊗ exp(δθ) (``quat_retract``). So lx is
(T+1, 12), lxx (T+1, 12, 12) and lux (T, 4, 12). Where the exact Hessian is not positive
semi-definite a term returns a Gauss–Newton (PSD) curvature instead and says so. Further terms
(the policy's −ν log π̂(u|x) and the duals −uᵀλ of the next issue) only have to provide these
two methods to be added with ``CostSum``.

The kernels are numba-compiled; per call they allocate only their outputs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Protocol

import numpy as np
from numba import njit

from flightstack.core.errors import ConfigError
from flightstack.core.geometry import signed_distance_gradient
from flightstack.core.layout import CONTROL, STATE
from flightstack.core.params import QuadrotorParams, read_iris_toml
from flightstack.core.quaternion import quat_from_euler, rotvec_right_jacobian_inverse_into
from flightstack.core.world import World
from groundstation.smallmat import cholesky_into

ERROR_SIZE = STATE.error_size
"""Length of the error state δx (12)."""

VARIANCE_FLOOR = 1e-6
"""Smallest eigenvalue kept in a tracking covariance Σ_t (SI units squared: a standard
deviation of 1 mm, 1 mm/s, 1 mrad, 1 mrad/s). Caps the precision at 1e6 so that a singular or
indefinite Σ (e.g. from a noiseless propagation) still gives a finite cost and Hessian."""
DELTA_LIMIT = 1e6
"""Largest magnitude of an error-state component δ_i in the tracking cost; larger ones are
saturated (their gradient is zero). It only keeps the cost finite for absurd inputs: with the
precision capped by VARIANCE_FLOOR the cost stays below 12 · ½ · 1e6 · 1e12."""


# ---------------------------------------------------------------------------------------------
# The expansion and the term interface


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


# ---------------------------------------------------------------------------------------------
# Task cost, paper §V-A


@dataclass(frozen=True)
class CostWeights:
    """Weights of the paper's task cost (§V-A); defaults are iris_plus.toml [cost]."""

    w_velocity: float = 1.0e3
    """Weight of |v − v*|², per (m/s)²."""
    w_height: float = 500.0
    """Weight of (z − z*)², per m²."""
    w_attitude: float = 1.0e4
    """Weight of |q − q*|² (unit quaternions, sign nearest q*)."""
    w_body_rate: float = 250.0
    """Weight of |ω − ω*|², per (rad/s)²."""
    w_control: float = 0.5
    """Weight of |u − u_hover|², per (rad/s)²."""
    w_obstacle: float = 1.0e4
    """Slope of the hinge max(d_safe − signed_distance(p), 0), per m."""
    w_vertical_velocity: float = 1.0e3
    """Weight of the vertical part (v_d − v*_d)², per (m/s)²; the paper has one velocity
    weight (w_velocity) for all three. A policy whose observation holds no altitude keeps its
    height only through its answer to vertical velocity: this weight sets how stiff the
    controllers it imitates make that answer (docs/results.md, issue E)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"[cost] {f.name} must be a finite number >= 0, got {value!r}")

    @classmethod
    def from_toml(cls, path: str | Path | None = None) -> CostWeights:
        """Read the [cost] table of an iris_plus.toml; None reads the packaged copy.

        Every paper weight is required; w_vertical_velocity is optional (the paper's value:
        w_velocity)."""
        data, source = read_iris_toml(path)
        table = data.get("cost")
        if not isinstance(table, dict):
            raise ConfigError(f"{source}: missing table [cost]")
        table = dict(table)
        names = [f.name for f in fields(cls)]
        for key in table:
            if key not in names:
                raise ConfigError(f"{source}: unknown key '{key}' in [cost]")
        if "w_vertical_velocity" not in table and "w_velocity" in table:
            table["w_vertical_velocity"] = table["w_velocity"]
        for name in names:
            if name not in table:
                raise ConfigError(f"{source}: missing key '{name}' in [cost]")
        try:
            return cls(**{name: float(table[name]) for name in names})
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{source}: {exc}") from exc

    def packed(self) -> np.ndarray:
        """(w_velocity, w_height, w_attitude, w_body_rate, w_control, w_obstacle,
        w_vertical_velocity) as (7,)."""
        return np.array([getattr(self, f.name) for f in fields(self)], dtype=np.float64)


@dataclass(frozen=True)
class TaskTargets:
    """Targets v*, z*, q*, ω*, d_safe of the paper's task cost (§V-A).

    Why they make the vehicle go around the cylinder and down the hallway: the cost has no
    north/east position target at all. It asks for a constant velocity v* (1.5 m/s north),
    the altitude −z*, a level attitude with the nose along v*, no rotation, and, through the
    hinge, at least d_safe from every obstacle. Flying over the cylinder is ruled out by the
    height term (and counts as a crash), so the only cheap way past it is sideways: the
    optimizer pays a brief lateral velocity error (w_velocity) to move the path out of the
    hinge's band (radius 0.5 + d_safe 0.7 m) rather than the hinge's 1e4 per metre of
    intrusion, and then returns to v* without having to come back to the centreline. In the
    hallway the walls run parallel to v*: following v* is the way down the hallway, and the
    hinge keeps the vehicle in the 5 − 2·0.7 = 3.6 m wide band between the walls.
    """

    velocity_ned_m_s: tuple[float, float, float]
    """Target velocity v*, local NED."""
    altitude_m: float
    """Target altitude; the height term uses z* = −altitude_m (NED z)."""
    q_wxyz: tuple[float, float, float, float]
    """Target attitude q* (body FRD -> NED), unit; its sign does not matter."""
    w_frd_rad_s: tuple[float, float, float]
    """Target body rates ω*."""
    d_safe_m: float
    """Safety distance of the hinge max(d_safe − signed_distance(p), 0)."""

    def __post_init__(self) -> None:
        def vector(name: str, size: int) -> tuple[float, ...]:
            value = tuple(float(v) for v in getattr(self, name))
            if len(value) != size or not all(math.isfinite(v) for v in value):
                raise ConfigError(f"TaskTargets.{name} must be {size} finite numbers, "
                                  f"got {getattr(self, name)!r}")
            object.__setattr__(self, name, value)
            return value

        vector("velocity_ned_m_s", 3)
        vector("w_frd_rad_s", 3)
        q = vector("q_wxyz", 4)
        if abs(math.sqrt(sum(v * v for v in q)) - 1.0) > 1e-6:
            raise ConfigError(f"TaskTargets.q_wxyz must be a unit quaternion, got {q!r}")
        for name in ("altitude_m", "d_safe_m"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"TaskTargets.{name} must be finite and >= 0, got {value!r}")
            object.__setattr__(self, name, value)

    @classmethod
    def from_world(cls, world: World) -> TaskTargets:
        """The targets of world.task (``along`` its velocity, altitude and d_safe; the start's
        yaw if v* is vertical or zero)."""
        return cls.along(world.task.velocity_ned_m_s, world.task.altitude_m,
                         world.task.d_safe_m, math.radians(world.start.yaw_deg))

    @classmethod
    def along(cls, velocity_ned_m_s, altitude_m: float, d_safe_m: float,
              still_yaw_rad: float = 0.0) -> TaskTargets:
        """v*, altitude and d_safe as given, ω* = 0, q* level with the heading of v*'s
        horizontal part (still_yaw_rad if v* is vertical or zero)."""
        v_n, v_e, _ = velocity_ned_m_s
        yaw_rad = math.atan2(v_e, v_n) if math.hypot(v_n, v_e) > 1e-9 else still_yaw_rad
        q = quat_from_euler(0.0, 0.0, yaw_rad)
        return cls(tuple(velocity_ned_m_s), altitude_m, tuple(float(v) for v in q),
                   (0.0, 0.0, 0.0), d_safe_m)


@njit(cache=True)
def _horizontal_disc(X):
    """Centre (north, east) and radius of a disc holding every position of X (its bbox)."""
    n_lo, n_hi = X[0, 0], X[0, 0]
    e_lo, e_hi = X[0, 1], X[0, 1]
    for t in range(1, X.shape[0]):
        n_lo = min(n_lo, X[t, 0])
        n_hi = max(n_hi, X[t, 0])
        e_lo = min(e_lo, X[t, 1])
        e_hi = max(e_hi, X[t, 1])
    return 0.5 * (n_lo + n_hi), 0.5 * (e_lo + e_hi), 0.5 * math.hypot(n_hi - n_lo, e_hi - e_lo)


@njit(cache=True, inline="always")
def _task_kernel(X, U, v_star, z_star, q_star, w_star, u_hover, w, d_safe, cylinders, walls,
                 ceiling_m, derivatives):
    """Task cost of each step, and its expansion if derivatives (module docstring).

    Velocity, height, rate and control terms are quadratic: exact derivatives. Attitude
    w_q|s q − q*|² (s = sign(q·q*)) along q ⊗ exp(δθ): exact gradient −w_q s vec(q̄ ⊗ q*),
    Gauss–Newton Hessian 2 w_q GᵀG = (w_q/2)|q|² I with G = ½ q ⊗ [0; I]. Hinge: gradient
    −w_obs ∇sd while active and the curvature (w_obs/d_safe) ∇sd ∇sdᵀ (TaskCost docstring).
    """
    steps = U.shape[0]
    n = steps + 1
    w_v, w_z, w_q, w_w, w_u, w_o, w_vd = w[0], w[1], w[2], w[3], w[4], w[5], w[6]
    costs = np.zeros(n)
    m = n if derivatives else 0
    k = steps if derivatives else 0
    lx = np.zeros((m, 12))
    lxx = np.zeros((m, 12, 12))
    lu = np.zeros((k, 4))
    luu = np.zeros((k, 4, 4))
    lux = np.zeros((k, 4, 12))
    grad = np.zeros(3)
    curvature = w_o / d_safe if d_safe > 0.0 else 0.0
    for t in range(n):
        x = X[t]
        cost = 0.0
        # velocity
        for i in range(3):
            e = x[3 + i] - v_star[i]
            w_i = w_vd if i == 2 else w_v
            cost += w_i * e * e
            if derivatives:
                lx[t, 3 + i] = 2.0 * w_i * e
                lxx[t, 3 + i, 3 + i] = 2.0 * w_i
        # height (NED z)
        e = x[2] - z_star
        cost += w_z * e * e
        if derivatives:
            lx[t, 2] = 2.0 * w_z * e
            lxx[t, 2, 2] = 2.0 * w_z
        # attitude, sign of q nearest q*
        qw, qx, qy, qz = x[6], x[7], x[8], x[9]
        dot = qw * q_star[0] + qx * q_star[1] + qy * q_star[2] + qz * q_star[3]
        s = 1.0 if dot >= 0.0 else -1.0
        sq = 0.0
        for i in range(4):
            e = s * x[6 + i] - q_star[i]
            sq += e * e
        cost += w_q * sq
        if derivatives:
            bw, bx, by, bz = q_star[0], q_star[1], q_star[2], q_star[3]
            # vector part of conj(q) ⊗ q*
            r_x = qw * bx - qx * bw - qy * bz + qz * by
            r_y = qw * by + qx * bz - qy * bw - qz * bx
            r_z = qw * bz - qx * by + qy * bx - qz * bw
            lx[t, 6] = -w_q * s * r_x
            lx[t, 7] = -w_q * s * r_y
            lx[t, 8] = -w_q * s * r_z
            h = 0.5 * w_q * (qw * qw + qx * qx + qy * qy + qz * qz)
            lxx[t, 6, 6] = h
            lxx[t, 7, 7] = h
            lxx[t, 8, 8] = h
        # body rates
        for i in range(3):
            e = x[10 + i] - w_star[i]
            cost += w_w * e * e
            if derivatives:
                lx[t, 9 + i] = 2.0 * w_w * e
                lxx[t, 9 + i, 9 + i] = 2.0 * w_w
        # obstacle hinge
        sd = signed_distance_gradient(x[0:3], cylinders, walls, ceiling_m, False, grad)
        gap = d_safe - sd
        if gap > 0.0:
            cost += w_o * gap
            if derivatives:
                for i in range(3):
                    lx[t, i] -= w_o * grad[i]
                    for j in range(3):
                        lxx[t, i, j] += curvature * grad[i] * grad[j]
        # control
        if t < steps:
            for i in range(4):
                e = U[t, i] - u_hover
                cost += w_u * e * e
                if derivatives:
                    lu[t, i] = 2.0 * w_u * e
                    luu[t, i, i] = 2.0 * w_u
        costs[t] = cost
    return costs, lx, lu, lxx, luu, lux


@njit(cache=True)
def _task_values(X, U, v_star, z_star, q_star, w_star, u_hover, w, d_safe, cylinders, walls,
                 ceiling_m):
    """_task_kernel's costs alone: one array back to Python instead of six (each returned
    array costs ~1 µs to box, as much as the kernel's arithmetic for a 20-step window)."""
    return _task_kernel(X, U, v_star, z_star, q_star, w_star, u_hover, w, d_safe, cylinders,
                        walls, ceiling_m, False)[0]


class TaskCost:
    """The paper's task cost ℓ(x, u) (§V-A), per step:

    w_v|v − v*|² + w_z(z − z*)² + w_q|q − q*|² + w_w|ω − ω*|² + w_u|u − u_hover|²
    + w_obs max(d_safe − sd(p), 0),

    z the NED down coordinate (z* = −altitude), q's sign the one nearest q*, sd the signed
    distance of the position to the world's cylinders, walls and ceiling (not the ground: the
    height term keeps the altitude). The final state (index T) has every term but the control.

    Attitude: the residual s q − q* is differentiated through q ⊗ exp(δθ) (dq/dδθ = G =
    ½ q ⊗ [0; I]); the Hessian is the Gauss–Newton 2 w_q GᵀG = (w_q/2) I. The exact one,
    (w_q/2)|q·q*| I, is PSD as well but fades to 0 as the attitude error nears 180°, which
    makes a half-turn nearly free to the backward pass: measured on the hallway (T = 150, from
    hover controls) iLQG with the exact Hessian converged to yaw spins of two full turns
    (cost 1.28e6), with Gauss–Newton to straight flight (cost 6.2e3).

    The hinge is linear in sd, so its exact Hessian is −w_obs ∇²sd: zero for walls and
    negative semi-definite (−w_obs/ρ on the horizontal tangent) around a cylinder, i.e. never
    useful curvature. Instead, while the hinge is active, expand adds (w_obs/d_safe) ∇sd ∇sdᵀ:
    the curvature of a parabola with the hinge's value and slope whose minimum lies d_safe
    out along ∇sd. No other term has curvature in the lateral position, so without it the
    backward pass's Newton step along the obstacle normal is limited only by the dynamics and
    the line search; with it the step is about the width of the safety band, and Q_xx stays
    PSD. The value (and so the line search) is the exact hinge. With d_safe = 0 there is no
    such curvature.

    Obstacles are fetched once per call with world.obstacles_near around the trajectory's
    horizontal bounding disc widened by d_safe: every obstacle that can make the hinge active
    anywhere on the trajectory is included.
    """

    def __init__(self, targets: TaskTargets, world: World, u_hover_rad_s: float,
                 weights: CostWeights | None = None):
        if not (math.isfinite(u_hover_rad_s) and u_hover_rad_s > 0.0):
            raise ConfigError(f"TaskCost: u_hover_rad_s must be finite and > 0, "
                              f"got {u_hover_rad_s!r}")
        self.targets = targets
        """The targets v*, z*, q*, ω*, d_safe."""
        self.world = world
        """Whose obstacles the hinge keeps away from."""
        self.u_hover_rad_s = float(u_hover_rad_s)
        """Hover rotor speed of the nominal model (the control term's target)."""
        self.weights = weights or CostWeights()
        """The six weights."""
        self._v = np.array(targets.velocity_ned_m_s, dtype=np.float64)
        self._z = -targets.altitude_m
        self._q = np.array(targets.q_wxyz, dtype=np.float64)
        self._w = np.array(targets.w_frd_rad_s, dtype=np.float64)
        self._weights = self.weights.packed()

    @classmethod
    def for_world(cls, world: World, params: QuadrotorParams,
                  weights: CostWeights | None = None) -> TaskCost:
        """The task cost of world.task with the nominal model's hover speed sqrt(mg/(4k_f))."""
        return cls(TaskTargets.from_world(world), world, params.hover_speed_rad_s, weights)

    def _arguments(self, X: np.ndarray, U: np.ndarray) -> tuple:
        """The kernels' arguments after X and U: targets, weights and the nearby obstacles."""
        if X.shape[0] != U.shape[0] + 1:
            raise ValueError(f"X must have T+1 rows for U's T: got {X.shape} and {U.shape}")
        north_m, east_m, radius_m = _horizontal_disc(X)
        cylinders, walls = self.world.obstacles_near(north_m, east_m,
                                                     radius_m + self.targets.d_safe_m)
        return (self._v, self._z, self._q, self._w, self.u_hover_rad_s, self._weights,
                self.targets.d_safe_m, cylinders, walls, float(self.world.ceiling_m))

    def value(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Per-step cost (T+1,)."""
        return _task_values(X, U, *self._arguments(X, U))

    def expand(self, X: np.ndarray, U: np.ndarray) -> QuadraticExpansion:
        """Expansion in the error state (class docstring for the hinge's curvature)."""
        return QuadraticExpansion(*_task_kernel(X, U, *self._arguments(X, U), True))


# ---------------------------------------------------------------------------------------------
# Tracking cost, paper eq. (5)


@njit(cache=True)
def _unit(q):
    """q / |q| without overflow; the identity for a zero quaternion."""
    big = max(abs(q[0]), abs(q[1]), abs(q[2]), abs(q[3]))
    if big == 0.0:
        return 1.0, 0.0, 0.0, 0.0
    a, b, c, d = q[0] / big, q[1] / big, q[2] / big, q[3] / big
    norm = math.sqrt(a * a + b * b + c * c + d * d)
    return a / norm, b / norm, c / norm, d / norm


@njit(cache=True)
def _tracking_kernel(X, mu, precision, offset, derivatives):
    """−log N(x_t; μ_t, Σ_t) of each step and its Gauss–Newton expansion (TrackingCost)."""
    n = X.shape[0]
    costs = np.zeros(n)
    m = n if derivatives else 0
    lx = np.zeros((m, 12))
    lxx = np.zeros((m, 12, 12))
    delta = np.zeros(12)
    jac = np.zeros((12, 12))
    p_delta = np.zeros(12)
    pj = np.zeros((12, 12))
    for t in range(n):
        x = X[t]
        r = mu[t]
        for i in range(6):
            delta[i] = x[i] - r[i]
        for i in range(3):
            delta[9 + i] = x[10 + i] - r[10 + i]
        # attitude: phi = log(conj(q_mu) ⊗ q), w >= 0 so that |phi| <= pi
        aw, ax, ay, az = _unit(r[6:10])
        bw, bx, by, bz = _unit(x[6:10])
        ew = aw * bw + ax * bx + ay * by + az * bz
        ex = aw * bx - ax * bw - ay * bz + az * by
        ey = aw * by + ax * bz - ay * bw - az * bx
        ez = aw * bz - ax * by + ay * bx - az * bw
        if ew < 0.0:
            ew, ex, ey, ez = -ew, -ex, -ey, -ez
        vn = math.sqrt(ex * ex + ey * ey + ez * ez)
        scale = 2.0 if vn < 1e-12 else 2.0 * math.atan2(vn, ew) / vn
        delta[6] = ex * scale
        delta[7] = ey * scale
        delta[8] = ez * scale
        if derivatives:
            for i in range(12):
                for j in range(12):
                    jac[i, j] = 0.0
            for i in range(12):
                jac[i, i] = 1.0
            # attitude rows: log(exp(phi) exp(eps)) = phi + Jr^-1(phi) eps
            rotvec_right_jacobian_inverse_into(delta[6], delta[7], delta[8], jac[6:9, 6:9])
        clipped = False
        for i in range(12):
            if delta[i] > DELTA_LIMIT or delta[i] < -DELTA_LIMIT:
                delta[i] = DELTA_LIMIT if delta[i] > 0.0 else -DELTA_LIMIT
                clipped = True
                if derivatives:
                    for j in range(12):
                        jac[i, j] = 0.0
        pt = precision[t]
        quad = 0.0
        for i in range(12):
            s = 0.0
            for j in range(12):
                s += pt[i, j] * delta[j]
            p_delta[i] = s
            quad += delta[i] * s
        costs[t] = 0.5 * quad + offset[t]
        if derivatives and not clipped:
            # J = I except its attitude block A = jac[6:9, 6:9]: lx = Jᵀ P δ, lxx = Jᵀ P J.
            for i in range(12):
                lx[t, i] = p_delta[i]
            for i in range(3):
                s = 0.0
                for j in range(3):
                    s += jac[6 + j, 6 + i] * p_delta[6 + j]
                lx[t, 6 + i] = s
            for i in range(12):
                for j in range(12):
                    pj[i, j] = pt[i, j]
                for j in range(3):
                    s = 0.0
                    for k in range(3):
                        s += pt[i, 6 + k] * jac[6 + k, 6 + j]
                    pj[i, 6 + j] = s
            for i in range(12):
                for j in range(12):
                    lxx[t, i, j] = pj[i, j]
            for i in range(3):
                for j in range(12):
                    s = 0.0
                    for k in range(3):
                        s += jac[6 + k, 6 + i] * pj[6 + k, j]
                    lxx[t, 6 + i, j] = s
            for i in range(12):
                for j in range(i + 1, 12):
                    s = 0.5 * (lxx[t, i, j] + lxx[t, j, i])
                    lxx[t, i, j] = s
                    lxx[t, j, i] = s
        elif derivatives:
            for i in range(12):
                s = 0.0
                for j in range(12):
                    s += jac[j, i] * p_delta[j]
                lx[t, i] = s
            for i in range(12):
                for j in range(12):
                    s = 0.0
                    for k in range(12):
                        s += pt[i, k] * jac[k, j]
                    pj[i, j] = s
            for i in range(12):
                for j in range(i, 12):
                    s = 0.0
                    for k in range(12):
                        s += jac[k, i] * pj[k, j]
                    lxx[t, i, j] = s
                    lxx[t, j, i] = s
    return costs, lx, lxx


@njit(cache=True)
def _floored_precision(sigma, floor):
    """(Σ_t⁻¹, ½ log det 2πΣ_t) of symmetrized Σ_t with eigenvalues floored at ``floor``.

    Σ − floor·I positive definite means no eigenvalue is floored: then the inverse comes from
    a Cholesky factor (≈ 2 µs for 12 × 12). Otherwise an eigendecomposition floors it. Either
    way the result is that of the floored eigendecomposition (TrackingCost's docstring); the
    propagated covariances of the MPC take the fast path at every step but the first.
    """
    n, d = sigma.shape[0], sigma.shape[1]
    precision = np.empty((n, d, d))
    log_normalizer = np.empty(n)
    sym = np.empty((d, d))
    shifted = np.empty((d, d))
    lower = np.zeros((d, d))
    inv_lower = np.zeros((d, d))
    log_2pi = math.log(2.0 * math.pi)
    for t in range(n):
        for i in range(d):
            for j in range(d):
                sym[i, j] = 0.5 * (sigma[t, i, j] + sigma[t, j, i])
                shifted[i, j] = sym[i, j] - (floor if i == j else 0.0)
        if cholesky_into(shifted, lower) and cholesky_into(sym, lower):
            logdet = 0.0
            for i in range(d):
                logdet += 2.0 * math.log(lower[i, i])
                inv_lower[i, i] = 1.0 / lower[i, i]
                for j in range(i):
                    s = 0.0
                    for k in range(j, i):
                        s -= lower[i, k] * inv_lower[k, j]
                    inv_lower[i, j] = s / lower[i, i]
            for i in range(d):
                for j in range(i, d):
                    s = 0.0
                    for k in range(j, d):
                        s += inv_lower[k, i] * inv_lower[k, j]
                    precision[t, i, j] = s
                    precision[t, j, i] = s
        else:
            values, vectors = np.linalg.eigh(sym)
            logdet = 0.0
            for k in range(d):
                values[k] = max(values[k], floor)
                logdet += math.log(values[k])
            for i in range(d):
                for j in range(i, d):
                    s = 0.0
                    for k in range(d):
                        s += vectors[i, k] * vectors[j, k] / values[k]
                    precision[t, i, j] = s
                    precision[t, j, i] = s
        log_normalizer[t] = 0.5 * (d * log_2pi + logdet)
    return precision, log_normalizer


class TrackingCost:
    """The tracking part of the MPC's surrogate cost, paper eq. (5) (docs/algorithm.md §6.2):

    ℓ̃_t(x) = −log N(x_t; μ_t, Σ_t) = ½ δᵀ Σ_t⁻¹ δ + ½ log det(2π Σ_t),  δ = x_t ⊖ μ_t,

    in the 12-D error state: position, velocity and rate differences and the attitude
    quat_error(q_t, q_μ) = log(q_μ⁻¹ ⊗ q_t) (either sign of either quaternion; quaternions are
    normalized first). No control term (ν = 0 here; the policy and dual terms are separate).

    Derivatives at X_t along q_t ⊗ exp(δθ): with J = ∂δ/∂δx = diag(I₆, J_r⁻¹(φ), I₃) (the
    inverse right Jacobian of SO(3) at φ = δ_att, exact) the gradient is Jᵀ Σ⁻¹ δ (exact) and
    the Hessian the Gauss–Newton Jᵀ Σ⁻¹ J (PSD; it drops the second derivative of the log
    map, which vanishes with δ). At x = μ both reduce to 0 and Σ⁻¹.

    Σ is symmetrized and its eigenvalues are floored at variance_floor (VARIANCE_FLOOR by
    default) before inversion, which makes a singular or slightly indefinite Σ usable and the
    cost finite; log det uses the floored eigenvalues. Error components beyond DELTA_LIMIT are
    saturated, so the cost is finite for any finite input. The factorization happens here,
    once: the MPC evaluates the term ~10 times per control step.
    """

    def __init__(self, mu: np.ndarray, sigma: np.ndarray,
                 variance_floor: float = VARIANCE_FLOOR):
        mu = np.array(mu, dtype=np.float64)
        sigma = np.array(sigma, dtype=np.float64)
        if mu.ndim != 2 or mu.shape[1] != STATE.size:
            raise ValueError(f"TrackingCost: mu must have shape (T+1, 13), got {mu.shape}")
        if sigma.shape != (mu.shape[0], ERROR_SIZE, ERROR_SIZE):
            raise ValueError(f"TrackingCost: sigma must have shape ({mu.shape[0]}, 12, 12), "
                             f"got {sigma.shape}")
        if not (np.all(np.isfinite(mu)) and np.all(np.isfinite(sigma))):
            raise ValueError("TrackingCost: mu and sigma must be finite")
        if not (math.isfinite(variance_floor) and variance_floor > 0.0):
            raise ValueError(f"TrackingCost: variance_floor must be > 0, got {variance_floor!r}")
        precision, log_normalizer = _floored_precision(np.ascontiguousarray(sigma),
                                                       float(variance_floor))
        self.mu = mu
        """Means μ_t (T+1, 13)."""
        self.precision = precision
        """Σ_t⁻¹ (T+1, 12, 12) after the eigenvalue floor."""
        self.log_normalizer = log_normalizer
        """½ log det(2π Σ_t) (T+1,) after the eigenvalue floor."""

    def _check(self, X: np.ndarray, U: np.ndarray) -> None:
        if X.shape[0] != self.mu.shape[0] or U.shape[0] != X.shape[0] - 1:
            raise ValueError(f"TrackingCost over {self.mu.shape[0]} states got X {X.shape}, "
                             f"U {U.shape}")

    def value(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Per-step −log N(x_t; μ_t, Σ_t) (T+1,)."""
        self._check(X, U)
        return _tracking_kernel(X, self.mu, self.precision, self.log_normalizer, False)[0]

    def expand(self, X: np.ndarray, U: np.ndarray) -> QuadraticExpansion:
        """Exact gradient and Gauss–Newton Hessian (class docstring); lu, luu, lux are 0."""
        self._check(X, U)
        costs, lx, lxx = _tracking_kernel(X, self.mu, self.precision, self.log_normalizer,
                                          True)
        steps = U.shape[0]
        return QuadraticExpansion(costs, lx, np.zeros((steps, 4)), lxx, np.zeros((steps, 4, 4)),
                                  np.zeros((steps, 4, 12)))
