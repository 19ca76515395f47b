"""Named slices for the state, control and observation vectors (docs/design.md §4).

State x (13): p_ned_m[3], v_ned_m_s[3], q_wxyz[4] (body -> NED), w_frd_rad_s[3].
Control u (4): rotor speeds in rad/s, PX4 quad-X motor order (FR, BL, FL, BR).
Observation o (40): ranges_m[30], v_ned_m_s[3], q_wxyz[4] (w >= 0), w_frd_rad_s[3]; 41 with
the downward range (ObservationLayout).
The vehicle's physical state adds the four actual rotor speeds behind the motor lag (17).
The vehicle's status record (StatusLayout): every value a message the vehicle sends is made
of, sensor readings first (the SensorFrame's vector), one float64 vector.
"""

from __future__ import annotations

from typing import NamedTuple

N_LASERS = 30
"""Beams in the laser fan (paper §V-A)."""
LASER_MAX_RANGE_M = 5.0
"""Maximum range of each beam."""
CONTROL_PERIOD_S = 0.05
"""The paper's dt: one control step."""
RANGEFINDER_MIN_M = 0.05
"""Downward rangefinder's minimum range."""
RANGEFINDER_MAX_M = 8.0
"""Downward rangefinder's maximum range."""
MOTORS_MAX = 8
"""Motors an airframe may have (PX4's multicopter allocation takes eight)."""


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


class Field(NamedTuple):
    """One field of a record: how many values, and their SI unit ('' for counts, bits,
    enums and unit quaternions)."""

    size: int
    """Values in the field."""
    unit: str
    """SI unit, spelled as the MAVLink XML spells units ('m/s/s', 'rad/s', 'degC')."""


class Span(NamedTuple):
    """The fields of a record from ``first`` to ``last``, in declaration order."""

    first: str
    """Name of the first field."""
    last: str
    """Name of the last field."""


def record_layout(cls):
    """Lay a record class out: each Field of its body, in declaration order, becomes its
    offset (an int for one value, a slice for several) and each Span the slice from its first
    field's start to its last field's end; ``size`` is the record's length, ``units`` each
    field's unit and ``fields`` each field's offset, by name."""
    at, units, fields = 0, {}, {}
    for name, value in list(vars(cls).items()):
        if isinstance(value, Field):
            offset = at if value.size == 1 else slice(at, at + value.size)
            setattr(cls, name, offset)
            units[name], fields[name] = value.unit, offset
            at += value.size
    for name, value in list(vars(cls).items()):
        if isinstance(value, Span):
            first, last = (_as_slice(fields[n]) for n in value)
            setattr(cls, name, slice(first.start, last.stop))
    cls.size, cls.units, cls.fields = at, units, fields
    return cls


def _as_slice(offset: int | slice) -> slice:
    """A field's offset as a slice."""
    return offset if isinstance(offset, slice) else slice(offset, offset + 1)


@record_layout
class StatusLayout:
    """The vehicle's status record: what each message the vehicle sends is made of
    (flightstack/core/messages.py, docs/design.md §1), one float64 vector.

    Four parts, in order. The sensor readings (``readings``: a SensorFrame's vector,
    flightstack/sim/sensors.py), the time and the true state, which the vehicle writes every step;
    what the message table derives from them (``step_derived``); the vehicle's status
    (``vehicle``: modes, health, battery, home, GPS, mission), which the vehicle writes on the
    steps where a message due reads it; what the table derives from it and the state
    (``vehicle_derived``). Derived fields are written by ``messages.derive`` only. Every
    field is in SI units (or a count, bits, an enum); the wire's units are the table's.
    """

    ranges_m = Field(N_LASERS, "m")
    """Laser fan, beam 0 (left) to 29 (right); LASER_MAX_RANGE_M for no return."""
    range_down_m = Field(1, "m")
    """Downward rangefinder, clamped to its limits."""
    specific_force_frd_m_s2 = Field(3, "m/s/s")
    """Accelerometer: non-gravitational acceleration in body FRD (hover: (0, 0, -g))."""
    gyro_frd_rad_s = Field(3, "rad/s")
    """Gyro body rates."""
    mag_frd_gauss = Field(3, "gauss")
    """Magnetometer."""
    q_est_wxyz = Field(4, "")
    """Onboard attitude estimate (body -> NED)."""
    v_est_ned_m_s = Field(3, "m/s")
    """Velocity sensor, local NED."""
    mocap_p_ned_m = Field(3, "m")
    """Motion capture: position (its only noise)."""
    mocap_v_ned_m_s = Field(3, "m/s")
    """Motion capture: velocity, local NED."""
    mocap_q_wxyz = Field(4, "")
    """Motion capture: attitude."""
    mocap_w_frd_rad_s = Field(3, "rad/s")
    """Motion capture: body rates."""
    pressure_hpa = Field(1, "hPa")
    """Barometric pressure (ISA)."""
    pressure_alt_m = Field(1, "m")
    """Barometric altitude AMSL."""
    t_s = Field(1, "s")
    """Simulated time since boot."""
    p_ned_m = Field(3, "m")
    """True position, local NED (the world's coordinates)."""
    v_ned_m_s = Field(3, "m/s")
    """True velocity, local NED."""
    q_wxyz = Field(4, "")
    """True attitude, body FRD -> NED."""
    w_frd_rad_s = Field(3, "rad/s")
    """True body rates."""
    attitude_q_wxyz = Field(4, "")
    """Derived: the attitude estimate with w >= 0 (the observation's sign, §4)."""
    mocap_v_frd_m_s = Field(3, "m/s")
    """Derived: the motion-capture velocity in body FRD (ODOMETRY's child frame)."""
    roll_rad = Field(1, "rad")
    """Derived: roll of the true attitude (3-2-1 Euler angles)."""
    pitch_rad = Field(1, "rad")
    """Derived: pitch of the true attitude."""
    yaw_rad = Field(1, "rad")
    """Derived: yaw (heading) of the true attitude."""
    bottom_clearance_m = Field(1, "m")
    """Derived: the height above what the downward rangefinder sees (its range times the
    cosine of the attitude estimate's tilt); NaN without a return."""
    altitude_terrain_m = Field(1, "m")
    """Derived: the altitude (up, local) of what the downward rangefinder sees."""
    base_mode = Field(1, "")
    """HEARTBEAT's MAV_MODE_FLAG bits, the armed bit included."""
    custom_mode = Field(1, "")
    """PX4's custom mode (``main << 16 | sub << 24``)."""
    system_status = Field(1, "")
    """MAV_STATE."""
    landed_state = Field(1, "")
    """MAV_LANDED_STATE."""
    health = Field(1, "")
    """SYS_STATUS health bits (MAV_SYS_STATUS_SENSOR)."""
    errors_comm = Field(1, "")
    """Rejected input so far."""
    mav_type = Field(1, "")
    """HEARTBEAT's MAV_TYPE (the airframe's)."""
    motor_outputs = Field(MOTORS_MAX, "")
    """Normalized motor outputs in [0, 1], motor order; 0 while the motors are stopped; NaN
    beyond the airframe's motors (SERVO_OUTPUT_RAW's 0)."""
    throttle = Field(1, "")
    """The mean normalized output of the airframe's motors (VFR_HUD's throttle)."""
    actuator_outputs_s = Field(16, "s")
    """The 16 PWM outputs' pulse widths (flightstack/autopilot/actuators.py)."""
    battery_voltage_v = Field(1, "V")
    """Pack voltage."""
    battery_current_a = Field(1, "A")
    """Pack current (flightstack/sim/battery.py: the one the charge used integrates)."""
    battery_remaining = Field(1, "")
    """Charge left, a fraction of the capacity."""
    battery_consumed_mah = Field(1, "mAh")
    """Charge used since boot."""
    origin_lat_deg = Field(1, "deg")
    """Latitude of the local NED origin."""
    origin_lon_deg = Field(1, "deg")
    """Longitude of the local NED origin."""
    origin_alt_m = Field(1, "m")
    """Altitude AMSL of the local NED origin."""
    home_ned_m = Field(3, "m")
    """The home point, local NED (the origin until DO_SET_HOME moves it)."""
    home_q_wxyz = Field(4, "")
    """The heading at home as a quaternion (HOME_POSITION.q)."""
    gps_fix_type = Field(1, "")
    """GPS_FIX_TYPE (3: 3D; 0 after an injected GPS failure)."""
    gps_satellites = Field(1, "")
    """Satellites visible."""
    mission_seq = Field(1, "")
    """The mission's current item."""
    mission_total = Field(1, "")
    """Items in the mission."""
    mission_state = Field(1, "")
    """MISSION_STATE."""
    mission_mode = Field(1, "")
    """1 while flying the mission, 2 otherwise (MISSION_CURRENT.mission_mode)."""
    position_target_valid = Field(1, "")
    """1 while the built-in controller flies a position-loop setpoint (the fields below)."""
    position_target_ned_m = Field(3, "m")
    """The position loop's target position, local NED (NaN: not set)."""
    position_target_v_ned_m_s = Field(3, "m/s")
    """The position loop's velocity setpoint (NaN on an axis flown by acceleration alone)."""
    position_target_a_ned_m_s2 = Field(3, "m/s/s")
    """The position loop's acceleration setpoint."""
    position_target_yaw_rad = Field(1, "rad")
    """The position loop's target heading (NaN: not set)."""
    position_target_yaw_rate_rad_s = Field(1, "rad/s")
    """The position loop's heading rate setpoint (NaN: not set)."""
    attitude_target_valid = Field(1, "")
    """1 while the built-in controller flies an attitude or body-rate setpoint (below)."""
    attitude_target_q_wxyz = Field(4, "")
    """The attitude loop's target, body FRD -> NED (NaN: body rates only)."""
    attitude_target_w_frd_rad_s = Field(3, "rad/s")
    """The rate loop's body-rate setpoint."""
    attitude_target_thrust = Field(1, "")
    """The collective thrust setpoint, a fraction of full thrust."""
    orbit_active = Field(1, "")
    """1 while the vehicle flies an orbit (mode ORBIT)."""
    orbit_centre_ned_m = Field(3, "m")
    """The orbit's centre, local NED, at its altitude."""
    orbit_radius_m = Field(1, "m")
    """The orbit's radius; positive clockwise seen from above."""
    unix_time_s = Field(1, "s")
    """Wall-clock UNIX time (SYSTEM_TIME)."""
    lat_deg = Field(1, "deg")
    """Derived: latitude of the true position (flat earth about the origin)."""
    lon_deg = Field(1, "deg")
    """Derived: longitude of the true position."""
    alt_amsl_m = Field(1, "m")
    """Derived: altitude AMSL of the true position."""
    height_above_home_m = Field(1, "m")
    """Derived: height of the true position above home."""
    home_lat_deg = Field(1, "deg")
    """Derived: latitude of home."""
    home_lon_deg = Field(1, "deg")
    """Derived: longitude of home."""
    home_alt_amsl_m = Field(1, "m")
    """Derived: altitude AMSL of home."""
    ground_speed_m_s = Field(1, "m/s")
    """Derived: horizontal speed."""
    course_rad = Field(1, "rad")
    """Derived: course over ground; NaN below GROUND_SPEED_FOR_COURSE_M_S (no course)."""
    position_target_mask = Field(1, "")
    """Derived: POSITION_TARGET_TYPEMASK bits of the position target's unset (NaN) parts."""
    position_target_lat_deg = Field(1, "deg")
    """Derived: latitude of the position target."""
    position_target_lon_deg = Field(1, "deg")
    """Derived: longitude of the position target."""
    position_target_alt_amsl_m = Field(1, "m")
    """Derived: altitude AMSL of the position target."""
    position_target_global_valid = Field(1, "")
    """Derived: 1 while a position target with a horizontal position is flown."""
    estimator_flags = Field(1, "")
    """Derived: ESTIMATOR_STATUS_FLAGS of what the vehicle's position knowledge rests on."""
    horizontal_accuracy_m = Field(1, "m")
    """Derived: the horizontal position's accuracy (the GPS's; NaN without a fix)."""
    orbit_lat_deg = Field(1, "deg")
    """Derived: latitude of the orbit's centre."""
    orbit_lon_deg = Field(1, "deg")
    """Derived: longitude of the orbit's centre."""
    orbit_alt_amsl_m = Field(1, "m")
    """Derived: altitude AMSL of the orbit."""

    readings = Span("ranges_m", "pressure_alt_m")
    """The sensor readings: a SensorFrame's vector."""
    mocap_state = Span("mocap_p_ned_m", "mocap_w_frd_rad_s")
    """Motion capture: the 13-D state (StateLayout's order)."""
    state = Span("p_ned_m", "w_frd_rad_s")
    """The true 13-D state (StateLayout's order)."""
    position_target = Span("position_target_ned_m", "position_target_yaw_rate_rad_s")
    """The position loop's setpoints: position, velocity, acceleration, heading, its rate."""
    attitude_target = Span("attitude_target_q_wxyz", "attitude_target_thrust")
    """The attitude and rate loops' setpoints: attitude, body rates, thrust."""
    step_derived = Span("attitude_q_wxyz", "altitude_terrain_m")
    """What ``messages.derive`` makes of the readings and the state."""
    vehicle = Span("base_mode", "unix_time_s")
    """The vehicle's status, written on the steps where a message due reads it."""
    vehicle_derived = Span("lat_deg", "orbit_alt_amsl_m")
    """What ``messages.derive`` makes of the vehicle's status and the state."""


STATE = StateLayout()
CONTROL = ControlLayout()
OBSERVATION = ObservationLayout("paper", False)
"""The paper's 40-D observation: the default everywhere."""
OBSERVATION_WITH_RANGE = ObservationLayout("paper+range", True)
"""The paper's observation and the downward range (41-D); also what a rollout records."""
OBSERVATIONS = {layout.name: layout for layout in (OBSERVATION, OBSERVATION_WITH_RANGE)}
"""The layouts by name."""
STATUS = StatusLayout()
"""The vehicle's status record (docs/design.md §1)."""
