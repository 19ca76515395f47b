"""Named slices for the state, control and observation vectors (DESIGN §4).

State x (13): p_ned_m[3], v_ned_m_s[3], q_wxyz[4] (body -> NED), w_frd_rad_s[3].
Control u (4): rotor speeds in rad/s, PX4 quad-X motor order (FR, BL, FL, BR).
Observation o (40): ranges_m[30], v_ned_m_s[3], q_wxyz[4] (w >= 0), w_frd_rad_s[3].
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
    """The policy's 40-D observation, built from onboard sensors only."""

    ranges = slice(0, N_LASERS)
    """Laser ranges, m, beam 0 (left) to 29 (right); 5.0 for no return."""
    v_ned = slice(30, 33)
    """Velocity sensor, local NED, m/s."""
    q_wxyz = slice(33, 37)
    """Onboard attitude estimate, sign chosen so that w >= 0."""
    w_frd = slice(37, 40)
    """Gyro body rates, FRD, rad/s."""
    size = 40
    """Length of o."""
    names = tuple(f"range_{j}_m" for j in range(N_LASERS)) + (
        "v_n_m_s", "v_e_m_s", "v_d_m_s", "q_w", "q_x", "q_y", "q_z",
        "w_x_rad_s", "w_y_rad_s", "w_z_rad_s",
    )
    """Element names, in order (the ONNX observation metadata)."""


STATE = StateLayout()
CONTROL = ControlLayout()
OBSERVATION = ObservationLayout()
