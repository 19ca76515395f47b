"""Named slices for the state, control and observation vectors (docs/design.md §4).

State x (13): p_ned_m[3], v_ned_m_s[3], q_wxyz[4] (body -> NED), w_frd_rad_s[3].
Control u (4): rotor speeds in rad/s, PX4 quad-X motor order (FR, BL, FL, BR).
Observation o (40): ranges_m[30], v_ned_m_s[3], q_wxyz[4] (w >= 0), w_frd_rad_s[3]; 41 with
the downward range (ObservationLayout).
The vehicle's physical state adds the four actual rotor speeds behind the motor lag (17).
"""

from __future__ import annotations

N_LASERS = 30
"""Beams in the laser fan (paper §V-A)."""
LASER_MAX_RANGE_M = 5.0
"""Maximum range of each beam."""
CONTROL_PERIOD_S = 0.05
"""The paper's dt: one control step."""


class StateLayout:
    """Slices of the 13-D state and of the 17-D vehicle state (state + actual rotor speeds)."""

    p_ned = slice(0, 3)
    """Position, local NED, m."""
    v_ned = slice(3, 6)
    """Velocity, local NED, m/s."""
    q_wxyz = slice(6, 10)
    """Attitude quaternion rotating body FRD to NED, w first."""
    w_frd = slice(10, 13)
    """Body rates, FRD, rad/s."""
    rotor_speed = slice(13, 17)
    """Actual rotor speeds (vehicle state only), rad/s."""
    size = 13
    """Length of the state x."""
    vehicle_size = 17
    """Length of the vehicle's physical state."""
    error_size = 12
    """Length of the error state (rotation vector in place of the quaternion)."""
    names = (
        "p_n", "p_e", "p_d", "v_n", "v_e", "v_d", "q_w", "q_x", "q_y", "q_z", "w_x", "w_y", "w_z"
    )
    """Element names, in order."""


class ControlLayout:
    """The control vector: four rotor speeds."""

    rotor_speed = slice(0, 4)
    """Commanded rotor speeds, rad/s, motors 1..4."""
    size = 4
    """Length of u."""
    names = ("rotor_1_rad_s", "rotor_2_rad_s", "rotor_3_rad_s", "rotor_4_rad_s")
    """Element names, in order (the ONNX action metadata)."""


class ObservationLayout:
    """A policy observation, built from onboard sensors only (docs/design.md §4).

    Two layouts exist, the second a prefix-extension of the first: ``paper`` (40-D, the
    paper's §V-A: laser fan, velocity, attitude, body rates; every paper figure uses it) and
    ``paper+range`` (41-D: the same and the downward rangefinder, which a real IRIS+ carries
    and the onboard link already sends as DISTANCE_SENSOR). A rollout records the longer one;
    a policy reads its own layout's first ``size`` entries.
    """

    ranges = slice(0, N_LASERS)
    """Laser ranges, m, beam 0 (left) to 29 (right); 5.0 for no return."""
    v_ned = slice(30, 33)
    """Velocity sensor, local NED, m/s."""
    q_wxyz = slice(33, 37)
    """Onboard attitude estimate, sign chosen so that w >= 0."""
    w_frd = slice(37, 40)
    """Gyro body rates, FRD, rad/s."""

    def __init__(self, name: str, downward_range: bool):
        self.name = name
        """'paper' or 'paper+range' (the config's and the policy file's word for it)."""
        self.range_down = slice(40, 41) if downward_range else None
        """Downward rangefinder, m (DISTANCE_SENSOR), or None in the paper's layout."""
        self.size = 41 if downward_range else 40
        """Length of o."""
        self.names = tuple(f"range_{j}_m" for j in range(N_LASERS)) + (
            "v_n_m_s", "v_e_m_s", "v_d_m_s", "q_w", "q_x", "q_y", "q_z",
            "w_x_rad_s", "w_y_rad_s", "w_z_rad_s",
        ) + (("range_down_m",) if downward_range else ())
        """Element names, in order (the ONNX observation metadata)."""
        self.sources = ("OBSTACLE_DISTANCE", "VISION_SPEED_ESTIMATE", "ATTITUDE_QUATERNION") + (
            ("DISTANCE_SENSOR",) if downward_range else ())
        """The onboard MAVLink messages the observation is made of."""


STATE = StateLayout()
CONTROL = ControlLayout()
OBSERVATION = ObservationLayout("paper", False)
"""The paper's 40-D observation: the default everywhere."""
OBSERVATION_WITH_RANGE = ObservationLayout("paper+range", True)
"""The paper's observation and the downward range (41-D); also what a rollout records."""
OBSERVATIONS = {layout.name: layout for layout in (OBSERVATION, OBSERVATION_WITH_RANGE)}
"""The layouts by name."""
