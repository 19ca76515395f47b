"""Yaw-turned copies of the policy step's samples: the data's symmetry about the vertical.

Turn the world, the vehicle and its task by ψ about the vertical (down) axis and nothing the
vehicle feels changes: gravity is vertical, there is no wind, and the lasers, the gyro and the
downward range are body-fixed. Only two entries of the observation (docs/design.md §4) turn: the
velocity's north and east, and the attitude, q' = q_z(ψ) ⊗ q (q maps body FRD to NED). The
controller's answer, rotor speeds, and its precision are the same, so (o', μ*, P, w) is as
valid a sample of eq. (2) as (o, μ*, P, w).

Why: the training starts face a handful of headings (``training.starts``), so the network
can read where the corridor or the course goes from the absolute yaw and the velocity's
direction, which is false in a winding hallway or after a takeover off the course. Copies at
headings drawn uniformly over the circle leave only the lasers, the speed and the tilt to
say where to fly.
"""

from __future__ import annotations

import numpy as np

from flightstack.core.layout import OBSERVATION


def turned_observations(o: np.ndarray, yaw_rad: np.ndarray) -> np.ndarray:
    """Observations o (S, n) of a layout, each turned by its yaw_rad (S,) clockwise seen
    from above (the NED yaw's sense); the quaternion keeps w >= 0."""
    out = np.array(o, dtype=np.float64, copy=True)
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    v = o[:, OBSERVATION.v_ned]
    out[:, OBSERVATION.v_ned.start] = c * v[:, 0] - s * v[:, 1]
    out[:, OBSERVATION.v_ned.start + 1] = s * v[:, 0] + c * v[:, 1]
    w, x, y, z = (o[:, OBSERVATION.q_wxyz.start + i] for i in range(4))
    cz, sz = np.cos(yaw_rad / 2), np.sin(yaw_rad / 2)
    q = np.stack([cz * w - sz * z, cz * x - sz * y, cz * y + sz * x, cz * z + sz * w], axis=1)
    q[q[:, 0] < 0] *= -1.0
    out[:, OBSERVATION.q_wxyz] = q
    return out.astype(o.dtype, copy=False)


def with_turned_copies(o: np.ndarray, copies: int, seed) -> tuple[np.ndarray, np.ndarray]:
    """(o stacked with ``copies`` turned copies of itself, index of each row's original).

    The copies' yaws are uniform on [−π, π), drawn from ``seed``; copies = 0 returns o.
    """
    rows = np.arange(len(o))
    if copies == 0:
        return o, rows
    rng = np.random.default_rng(seed)
    turned = [turned_observations(o, rng.uniform(-np.pi, np.pi, len(o))) for _ in range(copies)]
    return np.concatenate([o, *turned]), np.tile(rows, copies + 1)
