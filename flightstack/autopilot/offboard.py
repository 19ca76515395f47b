"""Offboard setpoints above the motor level: PX4's position, velocity, acceleration and attitude
targets, turned into what the built-in controller flies (docs/design.md §2).

SET_POSITION_TARGET_LOCAL_NED and SET_POSITION_TARGET_GLOBAL_INT become a ``Setpoint`` in local
NED; SET_ATTITUDE_TARGET an ``AttitudeSetpoint``. The frames are PX4's: LOCAL_NED is absolute;
LOCAL_OFFSET_NED offsets the position from the vehicle's; BODY_NED, BODY_OFFSET_NED and BODY_FRD
turn position offset, velocity and acceleration by the vehicle's heading (forward, right, down);
the global frames place the position by latitude and longitude about the geodetic origin, with the
altitude above mean sea level or above home.
"""

from __future__ import annotations

import math

import numpy as np

from flightstack.autopilot.cascade import AttitudeSetpoint, Setpoint
from flightstack.core import codec
from flightstack.core.codec import PositionTarget, mavlink
from flightstack.core.layout import STATE
from flightstack.core.quaternion import quat_to_euler

LOCAL_FRAMES = (mavlink.MAV_FRAME_LOCAL_NED,)
"""Absolute local frames."""
OFFSET_FRAMES = (mavlink.MAV_FRAME_LOCAL_OFFSET_NED,)
"""Position relative to the vehicle, vectors in local NED."""
HEADING_FRAMES = (mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED,
                  mavlink.MAV_FRAME_BODY_FRD)
"""Position offset and vectors turned by the vehicle's heading."""
AMSL_FRAMES = (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT)
"""Global frames with the altitude above mean sea level."""
RELATIVE_FRAMES = (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                   mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT)
"""Global frames with the altitude above home (the ground is flat: terrain = home)."""


class SetpointError(ValueError):
    """A setpoint the vehicle cannot fly (unknown frame, nothing set, non-finite values)."""


def heading_rotation(x: np.ndarray) -> np.ndarray:
    """The 3x3 rotation from the heading frame (forward, right, down) to local NED."""
    yaw = float(quat_to_euler(x[STATE.q_wxyz])[2])
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def trajectory_setpoint(target: PositionTarget, x: np.ndarray, origin: tuple[float, float, float],
                        home_alt_m: float, limits: dict[str, float]) -> Setpoint:
    """A decoded position target -> Setpoint in local NED.

    origin is the geodetic position of the local origin (lat, lon deg, alt AMSL m), home_alt_m
    the home's altitude AMSL; limits holds max_xy_m_s, max_up_m_s, max_down_m_s.
    """
    frame = target.frame
    p, v, a = target.position, target.v_m_s, target.a_m_s2
    if frame in LOCAL_FRAMES:
        p_ned = p
    elif frame in OFFSET_FRAMES:
        p_ned = x[STATE.p_ned] + p
    elif frame in HEADING_FRAMES:
        rot = heading_rotation(x)
        p_ned = x[STATE.p_ned] + rot @ p
        v, a = rot @ v, rot @ a
    elif frame in AMSL_FRAMES or frame in RELATIVE_FRAMES:
        p_ned = local_from_global(p, frame, origin, home_alt_m)
    else:
        raise SetpointError(f"frame {frame} is not supported (LOCAL_NED, LOCAL_OFFSET_NED, "
                            "BODY_NED, BODY_OFFSET_NED, BODY_FRD or a global frame)")
    values = np.concatenate([p_ned, v, a, [target.yaw_rad, target.yaw_rate_rad_s]])
    if np.all(np.isnan(values[:9])):
        raise SetpointError("the type mask ignores position, velocity and acceleration")
    if np.any(np.isinf(values)) or np.any(np.abs(np.nan_to_num(values)) > 1e5):
        raise SetpointError("setpoint values must be finite and below 1e5")
    return Setpoint(p_ned, target.yaw_rad, limits["max_xy_m_s"], limits["max_up_m_s"],
                    limits["max_down_m_s"], v_ned_m_s=v, a_ned_m_s2=a,
                    yaw_rate_rad_s=target.yaw_rate_rad_s)


def local_from_global(p, frame: int, origin, home_alt_m: float) -> np.ndarray:
    """Latitude, longitude (deg) and altitude of a global frame -> local NED (NaN kept)."""
    lat, lon, alt = (float(c) for c in p)
    out = np.full(3, math.nan)
    if not (math.isnan(lat) or math.isnan(lon)):
        out[:2] = codec.ned_from_geodetic(lat, lon, origin[2], *origin)[:2]
    if not math.isnan(alt):
        amsl = alt if frame in AMSL_FRAMES else home_alt_m + alt
        out[2] = origin[2] - amsl
    return out


def attitude_setpoint(q_wxyz: np.ndarray, w_frd_rad_s: np.ndarray,
                      thrust: float) -> AttitudeSetpoint:
    """A decoded SET_ATTITUDE_TARGET -> AttitudeSetpoint (SetpointError if unflyable)."""
    if math.isnan(thrust) or not 0.0 <= thrust <= 1.0:
        raise SetpointError("attitude target needs a thrust in [0, 1]")
    has_attitude = bool(np.all(np.isfinite(q_wxyz)))
    if has_attitude and not 0.5 < float(np.linalg.norm(q_wxyz)) < 1.5:
        raise SetpointError("attitude target quaternion is not unit length")
    if not has_attitude and np.all(np.isnan(w_frd_rad_s)):
        raise SetpointError("the type mask ignores both attitude and body rates")
    if np.any(np.isinf(w_frd_rad_s)) or np.any(np.abs(np.nan_to_num(w_frd_rad_s)) > 100.0):
        raise SetpointError("body rates must be finite and below 100 rad/s")
    return AttitudeSetpoint(np.asarray(q_wxyz, dtype=np.float64),
                            np.asarray(w_frd_rad_s, dtype=np.float64), float(thrust))
