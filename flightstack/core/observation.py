"""The policy's 40-D observation o (DESIGN §4), built one way from two sources.

o = ranges_m[30], v_ned_m_s[3], q_wxyz[4] (w >= 0), w_frd_rad_s[3]: the laser fan, the
velocity sensor and the onboard attitude estimate with the gyro rates. Training builds it from
the simulator's sensor frame; deployment builds it from the MAVLink messages of the onboard
link. Both go through ``build_observation``, and a test checks that the two agree.
"""

from __future__ import annotations

import numpy as np

from flightstack.core import codec
from flightstack.core.layout import LASER_MAX_RANGE_M, N_LASERS, OBSERVATION

ONBOARD_SOURCES = ("OBSTACLE_DISTANCE", "VISION_SPEED_ESTIMATE", "ATTITUDE_QUATERNION")
"""The MAVLink messages an observation is made of."""


def build_observation(ranges_m, v_ned_m_s, q_wxyz, w_frd_rad_s) -> np.ndarray:
    """Assemble o (40,) float64: ranges clipped to [0, 5] m, quaternion sign with w >= 0."""
    o = np.empty(OBSERVATION.size)
    ranges = np.asarray(ranges_m, dtype=np.float64)
    if ranges.shape != (N_LASERS,):
        raise ValueError(f"need {N_LASERS} ranges, got shape {ranges.shape}")
    o[OBSERVATION.ranges] = np.clip(ranges, 0.0, LASER_MAX_RANGE_M)
    o[OBSERVATION.v_ned] = v_ned_m_s
    q = np.asarray(q_wxyz, dtype=np.float64)
    o[OBSERVATION.q_wxyz] = -q if q[0] < 0 else q
    o[OBSERVATION.w_frd] = w_frd_rad_s
    return o


def observation_from_frame(frame) -> np.ndarray:
    """o from a simulator SensorFrame (what the vehicle then sends on the onboard link)."""
    return build_observation(frame.ranges_m, frame.v_ned_m_s, frame.q_est_wxyz,
                             frame.gyro_frd_rad_s)


def observation_from_messages(obstacle_distance, vision_speed, attitude_quaternion) -> np.ndarray:
    """o from the three onboard MAVLink messages of one step (wire units decoded by codec)."""
    q, w = codec.decode_attitude_quaternion(attitude_quaternion)
    return build_observation(codec.decode_obstacle_distance(obstacle_distance),
                             codec.decode_vision_speed(vision_speed), q, w)
