"""The task cost of the offline iLQG and the MPC, paper §V-A (docs/algorithm.md §5.3), with
its second-order expansion (the term interface of groundstation/expansion.py).

The kernels are numba-compiled; per call they allocate only their outputs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
from numba import njit

from flightstack.core.errors import ConfigError, unknown_key
from flightstack.core.geometry import signed_distance_gradient
from flightstack.core.params import QuadrotorParams, read_iris_toml
from flightstack.core.quaternion import quat_from_euler
from flightstack.core.world import World
from groundstation.expansion import QuadraticExpansion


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
    controllers it imitates make that answer (docs/decisions.md §16)."""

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
                raise unknown_key(source, key, names, "cost")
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
def task_values(X, U, v_star, z_star, q_star, w_star, u_hover, w, d_safe, cylinders, walls,
                ceiling_m):
    """_task_kernel's costs alone: one array back to Python instead of six (boxing each
    returned array costs about as much as the kernel's arithmetic; docs/decisions.md §26)."""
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
    makes a half-turn nearly free to the backward pass: iLQG then converges to yaw spins
    (docs/decisions.md §25).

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
        return (*self.kernel_targets(), cylinders, walls, float(self.world.ceiling_m))

    def kernel_targets(self) -> tuple:
        """The kernels' arguments after X and U that do not depend on them: v*, z*, q*, ω*,
        the hover speed, the packed weights and d_safe (the batched environments' per-vehicle
        copy of them, training/envs/batch.py)."""
        return (self._v, self._z, self._q, self._w, self.u_hover_rad_s, self._weights,
                self.targets.d_safe_m)

    def value(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Per-step cost (T+1,)."""
        return task_values(X, U, *self._arguments(X, U))

    def expand(self, X: np.ndarray, U: np.ndarray) -> QuadraticExpansion:
        """Expansion in the error state (class docstring for the hinge's curvature)."""
        return QuadraticExpansion(*_task_kernel(X, U, *self._arguments(X, U), True))
