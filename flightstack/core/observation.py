"""The policy's observation o (docs/design.md §4), built one way from two sources.

o = ranges_m[30], v_ned_m_s[3], q_wxyz[4] (w >= 0), w_frd_rad_s[3]: the laser fan, the
velocity sensor and the onboard attitude estimate with the gyro rates; in the ``paper+range``
layout also range_down_m[1], the downward rangefinder (layout.ObservationLayout). Training
builds it from the simulator's sensor frame; deployment builds it from the MAVLink messages
of the onboard link. Both go through ``build_observation``, and a test checks that they agree.
"""

from __future__ import annotations

import numpy as np

from flightstack.core import codec, messages
from flightstack.core.layout import (
    LASER_MAX_RANGE_M,
    N_LASERS,
    OBSERVATION,
    OBSERVATION_WITH_RANGE,
    ObservationLayout,
)


def build_observation(ranges_m, v_ned_m_s, q_wxyz, w_frd_rad_s,
                      range_down_m: float | None = None) -> np.ndarray:
    """Assemble o float64: ranges clipped to [0, 5] m, quaternion sign with w >= 0; (40,), or
    (41,) with the downward range appended when range_down_m is given."""
    o = np.empty(OBSERVATION.size if range_down_m is None else OBSERVATION_WITH_RANGE.size)
    ranges = np.asarray(ranges_m, dtype=np.float64)
    if ranges.shape != (N_LASERS,):
        raise ValueError(f"need {N_LASERS} ranges, got shape {ranges.shape}")
    o[OBSERVATION.ranges] = np.clip(ranges, 0.0, LASER_MAX_RANGE_M)
    o[OBSERVATION.v_ned] = v_ned_m_s
    q = np.asarray(q_wxyz, dtype=np.float64)
    o[OBSERVATION.q_wxyz] = -q if q[0] < 0 else q
    o[OBSERVATION.w_frd] = w_frd_rad_s
    if range_down_m is not None:
        o[OBSERVATION_WITH_RANGE.range_down] = range_down_m
    return o


def observation_from_frame(frame, layout: ObservationLayout = OBSERVATION) -> np.ndarray:
    """o of a layout from a simulator SensorFrame (what the vehicle then sends on the onboard
    link; the range as DISTANCE_SENSOR carries it, the message table's whole centimetres)."""
    range_down_m = None
    if layout.range_down is not None:
        range_down_m = codec.m_from_cm(messages.wire_value("DISTANCE_SENSOR", "current_distance",
                                                           frame.range_down_m))
    return build_observation(frame.ranges_m, frame.v_ned_m_s, frame.q_est_wxyz,
                             frame.gyro_frd_rad_s, range_down_m)


def observation_from_messages(obstacle_distance, vision_speed, attitude_quaternion,
                              distance_sensor=None) -> np.ndarray:
    """o from the onboard MAVLink messages of one step (wire units decoded by codec): the
    paper's three, and DISTANCE_SENSOR for the paper+range layout (None: the paper's)."""
    q, w = codec.decode_attitude_quaternion(attitude_quaternion)
    return build_observation(
        codec.decode_obstacle_distance(obstacle_distance),
        codec.decode_vision_speed(vision_speed), q, w,
        None if distance_sensor is None else codec.decode_distance_sensor(distance_sensor))
