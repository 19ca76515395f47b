"""The environments' spaces: the onboard policy's input as a bounded Box, and the four rotor
speeds scaled to [-1, 1] (docs/design.md §9).

The observation is the deployed policy's input vector (docs/design.md §4; ``paper`` 40-D or
``paper+range`` 41-D), with finite bounds: ranges [0, 5] m (the laser fan's reach), velocity ±20 m/s
(the reset command's limit), the attitude quaternion with w ≥ 0, body rates ±35 rad/s (2000 °/s, a
MEMS gyro's full scale and PX4's default), the downward range the rangefinder's [0.05, 8] m. A
vehicle beyond them (a tumble before the crash check stops it) is seen at the bound: the environment
clips, and so does the exported policy's graph (the ONNX export), so that what a policy
learned here and what it meets onboard never differ.

The action a ∈ [-1, 1]⁴ is the motor command c = (a + 1) / 2 of SET_ACTUATOR_CONTROL_TARGET
(docs/design.md §3: ω = 100 + 1000 c rad/s), motor order FRD as the policy's output.
"""

from __future__ import annotations

import numpy as np

from flightstack.core.codec import ROTOR_SPEED_OFFSET_RAD_S, ROTOR_SPEED_SCALE_RAD_S
from flightstack.core.layout import (
    LASER_MAX_RANGE_M,
    RANGEFINDER_MAX_M,
    RANGEFINDER_MIN_M,
    ObservationLayout,
)

VELOCITY_BOUND_M_S = 20.0
"""|v| bound of each velocity component, m/s (the reset command's limit)."""
RATE_BOUND_RAD_S = 35.0
"""|ω| bound of each body rate, rad/s (2000 °/s)."""


def observation_bounds(layout: ObservationLayout) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) float32 of the layout's observation (module docstring)."""
    low = np.empty(layout.size, dtype=np.float32)
    high = np.empty(layout.size, dtype=np.float32)
    low[layout.ranges], high[layout.ranges] = 0.0, LASER_MAX_RANGE_M
    low[layout.v_ned], high[layout.v_ned] = -VELOCITY_BOUND_M_S, VELOCITY_BOUND_M_S
    low[layout.q_wxyz], high[layout.q_wxyz] = -1.0, 1.0
    low[layout.q_wxyz.start] = 0.0
    low[layout.w_frd], high[layout.w_frd] = -RATE_BOUND_RAD_S, RATE_BOUND_RAD_S
    if layout.range_down is not None:
        low[layout.range_down], high[layout.range_down] = RANGEFINDER_MIN_M, RANGEFINDER_MAX_M
    return low, high


def observation_space(layout: ObservationLayout):
    """The layout's observation as a gymnasium Box, float32."""
    from gymnasium import spaces

    low, high = observation_bounds(layout)
    return spaces.Box(low, high, dtype=np.float32)


def action_space():
    """The four rotor speeds scaled to [-1, 1], float32."""
    from gymnasium import spaces

    return spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)


def rotor_speed_from_action(action) -> np.ndarray:
    """Rotor speeds (…, 4) rad/s of actions (…, 4) clipped to [-1, 1]; a non-finite entry is
    ValueError (the vehicle would drop the command)."""
    a = np.asarray(action, dtype=np.float64)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"action must be finite, got {a!r}")
    return (ROTOR_SPEED_OFFSET_RAD_S
            + (np.minimum(np.maximum(a, -1.0), 1.0) + 1.0) * 0.5 * ROTOR_SPEED_SCALE_RAD_S)


def action_from_rotor_speed(rotor_speed_rad_s) -> np.ndarray:
    """The actions (…, 4) of rotor speeds, float32 (the inverse of rotor_speed_from_action
    inside the motor range)."""
    w = np.asarray(rotor_speed_rad_s, dtype=np.float64)
    return (2.0 * (w - ROTOR_SPEED_OFFSET_RAD_S) / ROTOR_SPEED_SCALE_RAD_S - 1.0).astype(np.float32)
