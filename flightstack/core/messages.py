"""The message table: every message the vehicle sends, declared once from its status record.

One ``Message`` per MAVLink message the vehicle streams or sends on request (docs/design.md §1): for
each field, where its value comes from (a field of the status record,
``flightstack.core.layout.STATUS``, or a constant) and the ``Unit`` that converts it from SI to the
wire (scale, offset, clamping, rounding, wrap, a no-data value). A field the entry does not name is
0. Everything else is derived here, at import, from pymavlink's own definition of the message
(``fieldnames``, ``ordered_fieldnames``, ``fieldtypes``, ``array_lengths``, ``crc_extra``): each
field's byte offset and type in the payload and the template of its constant fields (``LAYOUTS``,
which flightstack/mavlink/telemetrykernel.py's compiled encoder reads), and the Python builder
(``build``, its payload packed by pymavlink's struct of the message). A unit that disagrees with the
XML's unit of its field, a record field of another SI unit, or a field the message does not have, is
an error at import.

What the table reads but the vehicle does not write (Euler angles, the geodetic position,
body-frame velocity, course) is derived from the record by ``derive``, once, for both the
builders and the compiled encoder. Messages that answer a request field by field
(COMMAND_ACK, PARAM_VALUE, the mission protocol, STATUSTEXT) are built where they are
answered, their conversions in flightstack/core/codec.py. Adding a stream is one entry here
and its rate in flightstack/mavlink/streams.py.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from flightstack.core import codec
from flightstack.core.codec import (
    LASER_ANGLE_OFFSET_DEG,
    LASER_INCREMENT_DEG,
    NAN_COVARIANCE,
    OBSTACLE_NO_RETURN_CM,
    UINT16_MAX,
    mavlink,
)
from flightstack.core.layout import (
    LASER_MAX_RANGE_M,
    MOTORS_MAX,
    RANGEFINDER_MAX_M,
    RANGEFINDER_MIN_M,
    STATUS,
)
from flightstack.core.params import GRAVITY_M_S2
from flightstack.core.quaternion import quat_canonical, quat_to_euler

RINT, TRUNC = 0, 1
"""How a value becomes an integer field: rounded half to even, or truncated toward zero."""


@dataclass(frozen=True)
class Unit:
    """How an SI value becomes a field's wire value: NaN, or at least ``invalid_from``, is
    ``invalid``; else clamped to [lo, hi], times ``scale`` plus ``offset``, and for an integer
    field rounded (``rounding``) and taken modulo ``wrap`` (0: none). A float field is sent as
    float32 of the result (NaN passes)."""

    si: str
    """The source's SI unit (as the status record names it; '' for counts, bits, enums)."""
    wire: str
    """The field's unit as the MAVLink XML names it (checked against pymavlink's)."""
    scale: float = 1.0
    """Wire units per SI unit."""
    offset: float = 0.0
    """Added after scaling."""
    lo: float = -math.inf
    """Lower clamp, SI."""
    hi: float = math.inf
    """Upper clamp, SI."""
    rounding: int = RINT
    """RINT or TRUNC (integer fields)."""
    wrap: float = 0.0
    """Integer fields: the result modulo this (0: none)."""
    invalid_from: float = math.nan
    """SI value from which on the field says 'no data' (NaN: never)."""
    invalid: float = math.nan
    """The wire value of NaN and of 'no data' (NaN: NaN, which an integer field sends as 0)."""

    @property
    def params(self) -> tuple[float, ...]:
        """The arguments of ``convert`` after the value, in its order."""
        return (self.scale, self.offset, self.lo, self.hi, float(self.rounding), self.wrap,
                self.invalid_from, self.invalid)


def convert(value, scale, offset, lo, hi, rounding, wrap, invalid_from, invalid, integer):
    """One field's wire value from its SI value, as ``Unit`` says (float64; integral for an
    integer field; the sign of a float's zero kept). The builders call it as it is, the
    compiled encoder compiled."""
    if value != value or value >= invalid_from:
        return invalid
    if value < lo:
        value = lo
    if value > hi:
        value = hi
    value = value * scale
    if offset != 0.0:
        value = value + offset
    if integer:
        value = np.rint(value) if rounding == RINT else np.trunc(value)
        if wrap > 0.0:
            value = value % wrap
    return value


convert_compiled = njit(cache=True)(convert)
"""``convert`` compiled, for the kernels that encode many values (the telemetry kernel's)."""


@njit(cache=True)
def convert_each(values, params, integer, out):
    """``convert`` of every value of a 2-D array into ``out`` (its shape), ``params`` its
    arguments after the value (``conversion``): a field's wire values for many steps at
    once (the flight log's)."""
    for i in range(values.shape[0]):
        for j in range(values.shape[1]):
            out[i, j] = convert_compiled(values[i, j], params[0], params[1], params[2],
                                         params[3], params[4], params[5], params[6],
                                         params[7], integer)


SAME = None
"""No conversion: the SI value as it is, an integer field's rounded (the field's XML unit, if
it gives one, must be the source's)."""
_IDENTITY = Unit("", "")
"""SAME's arguments of ``convert``."""
US = Unit("s", "us", 1e6)
"""Simulated seconds -> time_usec."""
US32 = Unit("s", "us", 1e6, wrap=2.0 ** 32)
"""Seconds -> a uint32 time_usec (SERVO_OUTPUT_RAW's, which wraps)."""
UNIX_US = Unit("s", "us", 1e6, rounding=TRUNC)
"""UNIX seconds -> SYSTEM_TIME.time_unix_usec."""
MS = Unit("s", "ms", 1e3)
"""Seconds -> time_boot_ms."""
DEG_E7 = Unit("deg", "degE7", 1e7)
"""Degrees -> 1e-7 degrees (latitude, longitude)."""
MM = Unit("m", "mm", 1e3)
"""Metres -> millimetres (altitudes)."""
CM = Unit("m", "cm", 1e2)
"""Metres -> centimetres."""
CM_S = Unit("m/s", "cm/s", 1e2)
"""m/s -> cm/s."""
CDEG = Unit("rad", "cdeg", 18000.0 / math.pi, wrap=36000.0)
"""An angle (rad, NED) -> a heading in centidegrees 0..35999."""
MV = Unit("V", "mV", 1e3)
"""Volts -> millivolts."""
CA = Unit("A", "cA", 1e2)
"""Amperes -> centiamperes."""
PERCENT = Unit("", "%", 1e2, rounding=TRUNC)
"""A fraction in whole percent, rounded down."""
THROTTLE_PERCENT = Unit("", "%", 1e2, lo=0.0, hi=1.0, rounding=TRUNC)
"""A throttle in [0, 1] (clamped) in whole percent, rounded down as PX4's float-to-uint16
(VFR_HUD.hpp)."""
MAH = Unit("mAh", "mAh")
"""Charge, whole mAh."""
COUNT16 = Unit("", "", hi=UINT16_MAX)
"""A count, saturated at uint16's largest."""
PWM_US = Unit("", "us", 1000.0, 1000.0, lo=0.0, hi=1.0, invalid=0.0)
"""A normalized motor output in [0, 1] (clamped) -> PWM 1000..2000 µs; NaN (no such motor)
-> 0."""
RANGE_DOWN_CM = Unit("m", "cm", 1e2, lo=RANGEFINDER_MIN_M, hi=RANGEFINDER_MAX_M)
"""The downward range, clamped to the rangefinder's limits, in cm."""
BEAM_CM = Unit("m", "cm", 1e2, lo=0.0, invalid_from=LASER_MAX_RANGE_M,
               invalid=OBSTACLE_NO_RETURN_CM)
"""A beam of the laser fan in cm; at the maximum range or NaN: no return (docs/design.md §4)."""
COURSE_CDEG = Unit("rad", "cdeg", 18000.0 / math.pi, wrap=36000.0, invalid=0.0)
"""Course over ground in cdeg; 0 where there is none (NaN)."""
MILLI_G = Unit("m/s/s", "mG", 1e3 / GRAVITY_M_S2)
"""Acceleration -> thousandths of standard gravity (SCALED_IMU, RAW_IMU)."""
MRAD_S = Unit("rad/s", "mrad/s", 1e3)
"""Body rate -> mrad/s."""
MGAUSS = Unit("gauss", "mgauss", 1e3)
"""Magnetic field -> milligauss."""
CDEG_C = Unit("degC", "cdegC", 1e2)
"""Temperature -> centidegrees Celsius."""
PULSE_US = Unit("s", "", 1e6)
"""A PWM pulse width -> µs (ACTUATOR_OUTPUT_STATUS.actuator, which the XML gives no unit)."""
UP_M = Unit("m", "m", -1.0)
"""Local down -> altitude up."""
UP_M_S = Unit("m/s", "m/s", -1.0)
"""Downward speed -> climb rate."""
HEADING_DEG = Unit("rad", "deg", 180.0 / math.pi, 360.0, rounding=TRUNC, wrap=360.0)
"""A heading (rad, within ±pi) -> whole degrees 0..359, rounded down: PX4's int16 of the
degrees of its heading wrapped to [0, 2 pi) (VFR_HUD.hpp)."""
DEG_E7_TRUNC = Unit("deg", "degE7", 1e7, rounding=TRUNC, invalid=0.0)
"""Degrees -> 1e-7 degrees truncated, as PX4's float-to-int32 of them
(POSITION_TARGET_GLOBAL_INT.hpp); NaN (not set) as 0."""
UNSET_ZERO = Unit("", "", invalid=0.0)
"""A value that is not set (NaN) sent as 0: an attitude setpoint of body rates only, as PX4
sends the attitude setpoint it has not had (ATTITUDE_TARGET.hpp)."""

GROUND_SPEED_FOR_COURSE_M_S = 0.1
"""Below this horizontal speed the vehicle reports no course over ground."""
IMU_TEMPERATURE_C = 25.0
"""HIGHRES_IMU's temperature, and the barometer's (SCALED_PRESSURE)."""
GPS_H_ACC_M = 0.5
"""The GPS's horizontal accuracy (GPS_RAW_INT.h_acc, ESTIMATOR_STATUS.pos_horiz_accuracy)."""
GPS_V_ACC_M = 0.8
"""The GPS's vertical accuracy (GPS_RAW_INT.v_acc, ESTIMATOR_STATUS.pos_vert_accuracy)."""
ESTIMATOR_ALWAYS = (mavlink.ESTIMATOR_ATTITUDE | mavlink.ESTIMATOR_VELOCITY_VERT
                    | mavlink.ESTIMATOR_POS_VERT_ABS)
"""ESTIMATOR_STATUS flags the vehicle always has: attitude, vertical velocity and altitude
(the barometer)."""
ESTIMATOR_WITH_GPS = (mavlink.ESTIMATOR_VELOCITY_HORIZ | mavlink.ESTIMATOR_POS_HORIZ_REL
                      | mavlink.ESTIMATOR_POS_HORIZ_ABS | mavlink.ESTIMATOR_PRED_POS_HORIZ_REL
                      | mavlink.ESTIMATOR_PRED_POS_HORIZ_ABS)
"""ESTIMATOR_STATUS flags of a GPS fix: horizontal velocity and position."""
ESTIMATOR_WITH_RANGE = mavlink.ESTIMATOR_POS_VERT_AGL
"""The ESTIMATOR_STATUS flag of a rangefinder return: height above ground."""
HIGHRES_IMU_UPDATED = 0x1FFF
"""HIGHRES_IMU.fields_updated: acc, gyro, mag (3 each), abs/diff pressure, altitude, temp."""
SENSOR_BITS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_SENSOR_LASER_POSITION
    | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mavlink.MAV_SYS_STATUS_GEOFENCE
    | mavlink.MAV_SYS_STATUS_AHRS | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
    | mavlink.MAV_SYS_STATUS_PREARM_CHECK
)
"""SYS_STATUS present/enabled/health bits: sensors, control loops, GEOFENCE (MAVProxy reads
its health bit as 'no breach') and PREARM_CHECK (MAVSDK's is_armable)."""
CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | mavlink.MAV_PROTOCOL_CAPABILITY_FTP
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
"""AUTOPILOT_VERSION.capabilities: what MAVSDK and QGroundControl may use (FTP as PX4's
mavlink_main.cpp always sets it: flightstack/mavlink/ftp.py)."""
FLIGHT_SW_VERSION = (1 << 24) | (15 << 16)
"""AUTOPILOT_VERSION.flight_sw_version: PX4 1.15."""


# ---- the table ----------------------------------------------------------------------------

@dataclass(frozen=True)
class Source:
    """Where a field's value comes from: a field of the status record (all of it, or one
    ``element``) or a constant, and the Unit that converts it (SAME: none). An array field
    longer than its source is filled with ``fill``."""

    value: str | float | tuple
    """A status-record field's name, or a constant in the unit's SI unit."""
    unit: Unit | None = SAME
    """The conversion to the wire."""
    element: int | None = None
    """One element of a record field of several."""
    fill: float = 0
    """The wire value of an array's elements beyond the source's."""


def spread(names: str, field: str, unit: Unit | None = SAME) -> dict[str, Source]:
    """Fields ``names`` (space-separated, e.g. 'vx vy vz') from the elements of one record
    field, in order."""
    return {name: Source(field, unit, k) for k, name in enumerate(names.split())}


class Message:
    """One message the vehicle sends: its pymavlink class and where each field comes from,
    and, for one PX4 sends only while it has its data, when it is sent."""

    def __init__(self, name: str, when: tuple[str, str] | None = None, **fields):
        self.name = name
        """The MAVLink message name."""
        self.when = when
        """(a status-record field, why not): the message is sent (streamed, or on
        REQUEST_MESSAGE, whose refusal says why not) only while the field is nonzero, as
        PX4's stream sends nothing without its data; None: always."""
        self.msg_class = (codec.ProtocolVersionMessage if name == "PROTOCOL_VERSION"
                          else getattr(mavlink, f"MAVLink_{name.lower()}_message"))
        """pymavlink's class (PROTOCOL_VERSION: the codec's stand-in)."""
        unknown = sorted(set(fields) - set(self.msg_class.fieldnames))
        if unknown:
            raise ValueError(f"{name} has no field {', '.join(unknown)}")
        self.sources = {f: v if isinstance(v, Source) else Source(v) for f, v in fields.items()}
        """Field name -> its Source (a bare value: a wire constant)."""


TARGET_MOTION = {**spread("vx vy vz", "position_target_v_ned_m_s"),
                 **spread("afx afy afz", "position_target_a_ned_m_s2"),
                 "yaw": Source("position_target_yaw_rad"),
                 "yaw_rate": Source("position_target_yaw_rate_rad_s")}
"""The position controller's velocity, acceleration and heading setpoints, as both
POSITION_TARGET messages carry them."""


def _units_of(msg_class) -> dict[str, str]:
    """Field name -> the XML's unit, where it gives one."""
    return getattr(msg_class, "fieldunits_by_name", {})


MESSAGES = {m.name: m for m in (
    Message("HEARTBEAT", type=Source("mav_type"), autopilot=mavlink.MAV_AUTOPILOT_PX4,
            base_mode=Source("base_mode"), custom_mode=Source("custom_mode"),
            system_status=Source("system_status"), mavlink_version=3),
    Message("SYS_STATUS", onboard_control_sensors_present=SENSOR_BITS,
            onboard_control_sensors_enabled=SENSOR_BITS,
            onboard_control_sensors_health=Source("health"),
            voltage_battery=Source("battery_voltage_v", MV),
            current_battery=Source("battery_current_a", CA),
            battery_remaining=Source("battery_remaining", PERCENT),
            errors_comm=Source("errors_comm", COUNT16)),
    Message("EXTENDED_SYS_STATE", landed_state=Source("landed_state")),
    Message("ATTITUDE", time_boot_ms=Source("t_s", MS), roll=Source("roll_rad"),
            pitch=Source("pitch_rad"), yaw=Source("yaw_rad"),
            **spread("rollspeed pitchspeed yawspeed", "w_frd_rad_s")),
    Message("ATTITUDE_QUATERNION", time_boot_ms=Source("t_s", MS),
            **spread("q1 q2 q3 q4", "attitude_q_wxyz"),
            **spread("rollspeed pitchspeed yawspeed", "gyro_frd_rad_s")),
    Message("LOCAL_POSITION_NED", time_boot_ms=Source("t_s", MS),
            **spread("x y z", "p_ned_m"), **spread("vx vy vz", "v_ned_m_s")),
    Message("GLOBAL_POSITION_INT", time_boot_ms=Source("t_s", MS),
            lat=Source("lat_deg", DEG_E7), lon=Source("lon_deg", DEG_E7),
            alt=Source("alt_amsl_m", MM), relative_alt=Source("height_above_home_m", MM),
            **spread("vx vy vz", "v_ned_m_s", CM_S), hdg=Source("yaw_rad", CDEG)),
    Message("GPS_RAW_INT", time_usec=Source("t_s", US), fix_type=Source("gps_fix_type"),
            lat=Source("lat_deg", DEG_E7), lon=Source("lon_deg", DEG_E7),
            alt=Source("alt_amsl_m", MM), eph=80, epv=120,
            vel=Source("ground_speed_m_s", CM_S), cog=Source("course_rad", COURSE_CDEG),
            satellites_visible=Source("gps_satellites"),
            alt_ellipsoid=Source("alt_amsl_m", MM), h_acc=Source(GPS_H_ACC_M, MM),
            v_acc=Source(GPS_V_ACC_M, MM), vel_acc=100),
    Message("HOME_POSITION", latitude=Source("home_lat_deg", DEG_E7),
            longitude=Source("home_lon_deg", DEG_E7), altitude=Source("home_alt_amsl_m", MM),
            **spread("x y z", "home_ned_m"), q=Source("home_q_wxyz"),
            time_usec=Source("t_s", US)),
    Message("HIGHRES_IMU", time_usec=Source("t_s", US),
            **spread("xacc yacc zacc", "specific_force_frd_m_s2"),
            **spread("xgyro ygyro zgyro", "gyro_frd_rad_s"),
            **spread("xmag ymag zmag", "mag_frd_gauss"), abs_pressure=Source("pressure_hpa"),
            pressure_alt=Source("pressure_alt_m"), temperature=IMU_TEMPERATURE_C,
            fields_updated=HIGHRES_IMU_UPDATED),
    Message("SCALED_IMU", time_boot_ms=Source("t_s", MS),
            **spread("xacc yacc zacc", "specific_force_frd_m_s2", MILLI_G),
            **spread("xgyro ygyro zgyro", "gyro_frd_rad_s", MRAD_S),
            **spread("xmag ymag zmag", "mag_frd_gauss", MGAUSS),
            temperature=Source(IMU_TEMPERATURE_C, CDEG_C)),
    Message("RAW_IMU", time_usec=Source("t_s", US),
            **spread("xacc yacc zacc", "specific_force_frd_m_s2", MILLI_G),
            **spread("xgyro ygyro zgyro", "gyro_frd_rad_s", MRAD_S),
            **spread("xmag ymag zmag", "mag_frd_gauss", MGAUSS),
            temperature=Source(IMU_TEMPERATURE_C, CDEG_C)),
    Message("HIL_STATE_QUATERNION", time_usec=Source("t_s", US),
            attitude_quaternion=Source("q_wxyz"),
            **spread("rollspeed pitchspeed yawspeed", "w_frd_rad_s"),
            lat=Source("lat_deg", DEG_E7), lon=Source("lon_deg", DEG_E7),
            alt=Source("alt_amsl_m", MM), **spread("vx vy vz", "v_ned_m_s", CM_S)),
    Message("DISTANCE_SENSOR", time_boot_ms=Source("t_s", MS),
            min_distance=Source(RANGEFINDER_MIN_M, CM), max_distance=Source(RANGEFINDER_MAX_M, CM),
            current_distance=Source("range_down_m", RANGE_DOWN_CM),
            type=mavlink.MAV_DISTANCE_SENSOR_LASER,
            orientation=mavlink.MAV_SENSOR_ROTATION_PITCH_270, covariance=255,
            signal_quality=100),
    Message("OBSTACLE_DISTANCE", time_usec=Source("t_s", US),
            sensor_type=mavlink.MAV_DISTANCE_SENSOR_LASER,
            distances=Source("ranges_m", BEAM_CM, fill=UINT16_MAX),
            max_distance=Source(LASER_MAX_RANGE_M, CM), increment_f=LASER_INCREMENT_DEG,
            angle_offset=LASER_ANGLE_OFFSET_DEG, frame=mavlink.MAV_FRAME_BODY_FRD),
    Message("VISION_SPEED_ESTIMATE", usec=Source("t_s", US),
            **spread("x y z", "v_est_ned_m_s"), covariance=tuple(NAN_COVARIANCE[:9])),
    Message("ODOMETRY", time_usec=Source("t_s", US), frame_id=mavlink.MAV_FRAME_LOCAL_NED,
            child_frame_id=mavlink.MAV_FRAME_BODY_FRD, **spread("x y z", "mocap_p_ned_m"),
            q=Source("mocap_q_wxyz"), **spread("vx vy vz", "mocap_v_frd_m_s"),
            **spread("rollspeed pitchspeed yawspeed", "mocap_w_frd_rad_s"),
            pose_covariance=tuple(NAN_COVARIANCE), velocity_covariance=tuple(NAN_COVARIANCE),
            estimator_type=mavlink.MAV_ESTIMATOR_TYPE_MOCAP, quality=100),
    Message("SERVO_OUTPUT_RAW", time_usec=Source("t_s", US32),
            **spread(" ".join(f"servo{n}_raw" for n in range(1, MOTORS_MAX + 1)), "motor_outputs",
                     PWM_US)),
    Message("ACTUATOR_OUTPUT_STATUS", time_usec=Source("t_s", US), active=16,
            actuator=Source("actuator_outputs_s", PULSE_US)),
    Message("BATTERY_STATUS", battery_function=mavlink.MAV_BATTERY_FUNCTION_ALL,
            type=mavlink.MAV_BATTERY_TYPE_LIPO, temperature=2500,
            voltages=Source("battery_voltage_v", MV, fill=UINT16_MAX),
            current_battery=Source("battery_current_a", CA),
            current_consumed=Source("battery_consumed_mah", MAH), energy_consumed=-1,
            battery_remaining=Source("battery_remaining", PERCENT),
            charge_state=mavlink.MAV_BATTERY_CHARGE_STATE_OK),
    Message("SYSTEM_TIME", time_unix_usec=Source("unix_time_s", UNIX_US),
            time_boot_ms=Source("t_s", MS)),
    Message("MISSION_CURRENT", seq=Source("mission_seq"), total=Source("mission_total"),
            mission_state=Source("mission_state"), mission_mode=Source("mission_mode")),
    Message("AUTOPILOT_VERSION", capabilities=CAPABILITIES, flight_sw_version=FLIGHT_SW_VERSION),
    Message("PROTOCOL_VERSION", version=200, min_version=100, max_version=200),
    # On request only, as PX4's streams (src/modules/mavlink/streams/<NAME>.hpp) fill them:
    # VFR_HUD.hpp: no airspeed sensor, so NaN airspeed; the throttle PX4 takes of its thrust
    # setpoint (0 disarmed) is the mean motor output here; the altitude AMSL, the climb rate.
    Message("VFR_HUD", airspeed=math.nan, groundspeed=Source("ground_speed_m_s"),
            heading=Source("yaw_rad", HEADING_DEG), throttle=Source("throttle", THROTTLE_PERCENT),
            alt=Source("alt_amsl_m"), climb=Source("v_ned_m_s", UP_M_S, 2)),
    # ALTITUDE.hpp: monotonic = the barometer's altitude; amsl, local (-z), relative to home;
    # terrain and bottom clearance from the rangefinder (NaN without a return).
    Message("ALTITUDE", time_usec=Source("t_s", US), altitude_monotonic=Source("pressure_alt_m"),
            altitude_amsl=Source("alt_amsl_m"), altitude_local=Source("p_ned_m", UP_M, 2),
            altitude_relative=Source("height_above_home_m"),
            altitude_terrain=Source("altitude_terrain_m"),
            bottom_clearance=Source("bottom_clearance_m")),
    # POSITION_TARGET_LOCAL_NED.hpp: the position controller's setpoints, each part that is
    # not set NaN and its POSITION_TARGET_TYPEMASK bit set; nothing without them.
    Message("POSITION_TARGET_LOCAL_NED", time_boot_ms=Source("t_s", MS),
            coordinate_frame=mavlink.MAV_FRAME_LOCAL_NED, type_mask=Source("position_target_mask"),
            **spread("x y z", "position_target_ned_m"),
            **TARGET_MOTION,
            when=("position_target_valid", "no position setpoint is flown")),
    # POSITION_TARGET_GLOBAL_INT.hpp: the target position (the Hold centre) as latitude and
    # longitude (truncated) and altitude AMSL (MAV_FRAME_GLOBAL), with the position
    # controller's velocity, acceleration and heading; type_mask 0; nothing without a
    # horizontal position.
    Message("POSITION_TARGET_GLOBAL_INT", time_boot_ms=Source("t_s", MS),
            coordinate_frame=mavlink.MAV_FRAME_GLOBAL,
            lat_int=Source("position_target_lat_deg", DEG_E7_TRUNC),
            lon_int=Source("position_target_lon_deg", DEG_E7_TRUNC),
            alt=Source("position_target_alt_amsl_m"),
            **TARGET_MOTION,
            when=("position_target_global_valid", "no horizontal position setpoint is flown")),
    # ATTITUDE_TARGET.hpp: the attitude setpoint (zeros when only body rates are flown), the
    # rate setpoint, the thrust setpoint's magnitude; type_mask 0; nothing without them.
    Message("ATTITUDE_TARGET", time_boot_ms=Source("t_s", MS),
            q=Source("attitude_target_q_wxyz", UNSET_ZERO),
            **spread("body_roll_rate body_pitch_rate body_yaw_rate",
                     "attitude_target_w_frd_rad_s"),
            thrust=Source("attitude_target_thrust"),
            when=("attitude_target_valid", "no attitude setpoint is flown")),
    # SCALED_PRESSURE.hpp: the barometer; no differential pressure sensor (0).
    Message("SCALED_PRESSURE", time_boot_ms=Source("t_s", MS), press_abs=Source("pressure_hpa"),
            temperature=Source(IMU_TEMPERATURE_C, CDEG_C)),
    # GPS_GLOBAL_ORIGIN.hpp: the local origin, set at boot (time_usec 0); PX4 sends it again
    # only when the origin moves, which this one never does.
    Message("GPS_GLOBAL_ORIGIN", latitude=Source("origin_lat_deg", DEG_E7),
            longitude=Source("origin_lon_deg", DEG_E7), altitude=Source("origin_alt_m", MM)),
    # ESTIMATOR_STATUS.hpp: the solution flags of what the vehicle knows (attitude, baro
    # altitude; horizontal velocity and position with a GPS fix; height above ground with a
    # rangefinder return); test ratios 0, as nothing is fused against an innovation test.
    Message("ESTIMATOR_STATUS", time_usec=Source("t_s", US), flags=Source("estimator_flags"),
            pos_horiz_accuracy=Source("horizontal_accuracy_m"), pos_vert_accuracy=GPS_V_ACC_M),
    # VIBRATION.hpp: vibration metrics 0 (the simulated airframe is rigid: no vibration is
    # modelled, and PX4's metrics of consecutive IMU deltas are not kept) and clipping counts
    # 0 (the simulated accelerometer has no range to clip at).
    Message("VIBRATION", time_usec=Source("t_s", US)),
    # ORBIT_EXECUTION_STATUS.hpp (the orbit flight task's orbit_status): the signed radius, the
    # centre in 1e-7 degrees (truncated) and the altitude AMSL (MAV_FRAME_GLOBAL); only while
    # orbiting.
    Message("ORBIT_EXECUTION_STATUS", time_usec=Source("t_s", US),
            radius=Source("orbit_radius_m"), frame=mavlink.MAV_FRAME_GLOBAL,
            x=Source("orbit_lat_deg", DEG_E7_TRUNC), y=Source("orbit_lon_deg", DEG_E7_TRUNC),
            z=Source("orbit_alt_amsl_m"), when=("orbit_active", "no orbit is flown")),
)}
"""Every message the vehicle streams or sends on request, by name."""

MESSAGE_NAMES = {m.msg_class.id: name for name, m in MESSAGES.items()}
"""Message id -> name, for SET_MESSAGE_INTERVAL and REQUEST_MESSAGE."""


# ---- what is derived from the record ------------------------------------------------------

_geodetic = njit(cache=True)(codec.geodetic_from_ned)


def _start(name: str) -> int:
    """The record offset of a field's (or a span's) first value."""
    offset = getattr(STATUS, name)
    return offset if isinstance(offset, int) else offset.start


DERIVE_AT = np.array([_start(name) for name in (
    "q_est_wxyz", "mocap_state", "state", "origin_lat_deg", "home_ned_m", "attitude_q_wxyz",
    "mocap_v_frd_m_s", "roll_rad", "lat_deg", "height_above_home_m", "home_lat_deg",
    "ground_speed_m_s", "course_rad", "range_down_m", "bottom_clearance_m",
    "altitude_terrain_m", "position_target", "position_target_valid", "position_target_mask",
    "position_target_lat_deg", "position_target_global_valid", "gps_fix_type",
    "estimator_flags", "horizontal_accuracy_m", "orbit_centre_ned_m", "orbit_lat_deg")],
    np.int64)
"""The record offsets ``derive`` reads and writes, passed to it (not compiled into it, so
that a changed record layout never meets a stale cached kernel)."""
_TYPEMASK_BITS = np.array([
    mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE, mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE,
    mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE, mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE,
    mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE, mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE,
    mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE, mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE,
    mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE, mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE,
    mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE], np.int64)
"""The POSITION_TARGET_TYPEMASK bit of each value of STATUS.position_target, in order."""
_FIX_3D = mavlink.GPS_FIX_TYPE_3D_FIX


@njit(cache=True)
def derive(r, at):
    """Write the record's derived fields (STATUS.step_derived, STATUS.vehicle_derived) from
    the fields the vehicle writes (offsets ``at``: DERIVE_AT): the attitude estimate with
    w >= 0, the motion-capture velocity in body FRD (R(q)^T v), the true attitude's Euler
    angles, the height above and the altitude of what the rangefinder sees (its range
    times the cosine of the estimate's tilt, NaN without a return), the geodetic position
    and home about the origin, the ground speed and course, the position target's type mask
    and geodetic position, the estimator's flags and horizontal accuracy, and the orbit
    centre's geodetic position."""
    q_est, mocap, state, origin, home = at[0], at[1], at[2], at[3], at[4]
    attitude_q, mocap_frd, euler, lat, height = at[5], at[6], at[7], at[8], at[9]
    home_lat, speed_at, course_at = at[10], at[11], at[12]
    range_at, clearance_at, terrain_at = at[13], at[14], at[15]
    target, target_valid, mask_at, target_lat, global_valid = (at[16], at[17], at[18],
                                                               at[19], at[20])
    fix_at, flags_at, accuracy_at, orbit, orbit_lat = at[21], at[22], at[23], at[24], at[25]
    r[attitude_q:attitude_q + 4] = quat_canonical(r[q_est:q_est + 4])
    w, x, y, z = r[mocap + 6], r[mocap + 7], r[mocap + 8], r[mocap + 9]
    n, e, d = r[mocap + 3], r[mocap + 4], r[mocap + 5]
    r[mocap_frd] = ((w * w + x * x - y * y - z * z) * n + 2 * (x * y + w * z) * e
                    + 2 * (x * z - w * y) * d)
    r[mocap_frd + 1] = (2 * (x * y - w * z) * n + (w * w - x * x + y * y - z * z) * e
                        + 2 * (y * z + w * x) * d)
    r[mocap_frd + 2] = (2 * (x * z + w * y) * n + 2 * (y * z - w * x) * e
                        + (w * w - x * x - y * y + z * z) * d)
    r[euler:euler + 3] = quat_to_euler(r[state + 6:state + 10])
    q_x, q_y = r[attitude_q + 1], r[attitude_q + 2]
    cos_tilt = 1.0 - 2.0 * (q_x * q_x + q_y * q_y)
    distance = r[range_at]
    clearance = distance * cos_tilt if distance < RANGEFINDER_MAX_M and cos_tilt > 0 else (
        math.nan)
    r[clearance_at] = clearance
    r[terrain_at] = -r[state + 2] - clearance
    origin_lat, origin_lon, origin_alt = r[origin], r[origin + 1], r[origin + 2]
    r[lat], r[lat + 1], r[lat + 2] = _geodetic(r[state:state + 3], origin_lat, origin_lon,
                                               origin_alt)
    r[height] = r[home + 2] - r[state + 2]
    r[home_lat], r[home_lat + 1], r[home_lat + 2] = _geodetic(r[home:home + 3], origin_lat,
                                                              origin_lon, origin_alt)
    v_n, v_e = r[state + 3], r[state + 4]
    speed = math.hypot(v_n, v_e)
    r[speed_at] = speed
    r[course_at] = math.atan2(v_e, v_n) if speed > GROUND_SPEED_FOR_COURSE_M_S else math.nan
    mask = 0
    for k in range(_TYPEMASK_BITS.shape[0]):
        if r[target + k] != r[target + k]:
            mask |= _TYPEMASK_BITS[k]
    r[mask_at] = mask
    t_lat, t_lon, t_alt = _geodetic(r[target:target + 3], origin_lat, origin_lon, origin_alt)
    r[target_lat], r[target_lat + 1], r[target_lat + 2] = t_lat, t_lon, t_alt
    r[global_valid] = 1.0 if r[target_valid] != 0 and t_lat == t_lat and t_lon == t_lon else 0.0
    fix = r[fix_at] >= _FIX_3D
    flags = ESTIMATOR_ALWAYS
    if fix:
        flags |= ESTIMATOR_WITH_GPS
    if clearance == clearance:
        flags |= ESTIMATOR_WITH_RANGE
    r[flags_at] = flags
    r[accuracy_at] = GPS_H_ACC_M if fix else math.nan
    r[orbit_lat], r[orbit_lat + 1], r[orbit_lat + 2] = _geodetic(r[orbit:orbit + 3], origin_lat,
                                                                 origin_lon, origin_alt)


def record(**fields) -> np.ndarray:
    """A derived status record with the named fields (or spans, e.g. ``mocap_state``) set,
    zero elsewhere but the quaternions' w (1): a message made outside the vehicle's step."""
    r = np.zeros(STATUS.size)
    for q in (STATUS.q_est_wxyz, STATUS.mocap_q_wxyz, STATUS.q_wxyz):
        r[q.start] = 1.0
    for name, value in fields.items():
        offset = getattr(STATUS, name, None)
        if not isinstance(offset, int | slice):
            raise KeyError(f"the status record has no field {name!r}")
        r[offset] = value
    derive(r, DERIVE_AT)
    return r


# ---- derived from pymavlink: the payload layout and the builders ---------------------------

FLOAT32, FLOAT64 = 32, 64
"""Type codes of the float fields; an integer field's code is its size in bytes, negative
when signed."""
_TYPES = {"float": FLOAT32, "double": FLOAT64, "char": 1, "uint8_t": 1, "int8_t": -1,
          "uint16_t": 2, "int16_t": -2, "uint32_t": 4, "int32_t": -4, "uint64_t": 8,
          "int64_t": -8}
_SIZES = {FLOAT32: 4, FLOAT64: 8}


@dataclass(frozen=True)
class WireField:
    """One field as the payload lays it out (wire order)."""

    name: str
    """The field's name."""
    offset: int
    """Byte offset in the payload."""
    code: int
    """Type code (FLOAT32, FLOAT64, or an integer's signed size)."""
    length: int
    """Elements (1 for a scalar)."""

    @property
    def integer(self) -> bool:
        """An integer field."""
        return self.code not in (FLOAT32, FLOAT64)


def wire_fields(msg_class) -> list[WireField]:
    """The fields of a pymavlink message class in wire order: offsets from the sizes of its
    ``fieldtypes`` and ``array_lengths`` (checked against its struct's size)."""
    out, at = [], 0
    for name, length in zip(msg_class.ordered_fieldnames, msg_class.array_lengths,
                            strict=True):
        code = _TYPES[msg_class.fieldtypes[msg_class.fieldnames.index(name)]]
        out.append(WireField(name, at, code, max(length, 1)))
        at += _SIZES.get(code, abs(code)) * max(length, 1)
    if at != msg_class.unpacker.size:
        raise ValueError(f"{msg_class.msgname}: fields take {at} bytes, its struct "
                         f"{msg_class.unpacker.size}")
    return out


def _check(message: Message, field: WireField, source: Source) -> None:
    """ValueError where a source does not fit its field: a unit the XML contradicts, a
    record field of another unit or too many elements, a rounding on a float field."""
    where = f"{message.name}.{field.name}"
    xml = _units_of(message.msg_class).get(field.name)
    unit = source.unit
    if isinstance(source.value, str):
        if source.value not in STATUS.fields:
            raise ValueError(f"{where}: the status record has no field {source.value!r}")
        si = STATUS.units[source.value]
        if (unit.si if unit else si) != si:
            raise ValueError(f"{where}: {unit.si} from {source.value} in {si}")
        width = _width(source.value)
        if source.element is not None and not 0 <= source.element < width:
            raise ValueError(f"{where}: {source.value} has no element {source.element}")
        size = 1 if source.element is not None else width
        if size > field.length:
            raise ValueError(f"{where}: {size} values for {field.length}")
    else:
        si = unit.si if unit else xml
    wire_unit = unit.wire if unit else si
    if xml is not None and wire_unit != xml:
        raise ValueError(f"{where} is in {xml}, its source gives {wire_unit}")
    if unit is not None and not field.integer and unit.rounding != RINT:
        raise ValueError(f"{where} is a float: no rounding")


def _width(name: str) -> int:
    """Values in a record field."""
    offset = STATUS.fields[name]
    return 1 if isinstance(offset, int) else offset.stop - offset.start


def _elements(source: Source) -> tuple[int, int]:
    """(record offset, count) of the values a record source reads."""
    if source.element is not None:
        return _start(source.value) + source.element, 1
    return _start(source.value), _width(source.value)


def _wire_value(field: WireField, source: Source, r: np.ndarray | None):
    """A field's wire value (a list for an array): a constant's, or converted from the
    derived record r (None: zero, as in the template)."""
    unit = _IDENTITY if source.unit is None else source.unit
    if not isinstance(source.value, str):
        values = source.value if isinstance(source.value, tuple) else (source.value,)
        if source.unit is not None:
            values = [convert(v, *unit.params, field.integer) for v in values]
    elif r is None:
        values = [0] * _elements(source)[1]
    else:
        first, count = _elements(source)
        values = [convert(v, *unit.params, field.integer)
                  for v in r[first:first + count].tolist()]
    wire = [int(v) if field.integer else float(v) for v in values]
    wire += [source.fill] * (field.length - len(wire))
    return wire if field.length > 1 else wire[0]


@dataclass(frozen=True)
class Variable:
    """One element of a field whose value comes from the record."""

    offset: int
    """Byte offset in the payload."""
    code: int
    """Type code."""
    index: int
    """Record offset of its value."""
    unit: Unit
    """Its conversion."""


class Layout:
    """One message's payload as the compiled encoder writes it: the template of its
    constant fields (its variable elements zero) and each variable element."""

    def __init__(self, message: Message):
        cls = message.msg_class
        self.message = message
        """The table's entry."""
        self.fields = wire_fields(cls)
        """The payload's fields, wire order."""
        self.sources = [message.sources.get(f.name, Source(0)) for f in self.fields]
        """Each field's source, wire order (a field the entry does not name: 0)."""
        self.variables: list[Variable] = []
        """Every element written from the record, wire order."""
        for field, source in zip(self.fields, self.sources, strict=True):
            _check(message, field, source)
            if isinstance(source.value, str):
                first, count = _elements(source)
                size = _SIZES.get(field.code, abs(field.code))
                unit = _IDENTITY if source.unit is None else source.unit
                self.variables += [Variable(field.offset + k * size, field.code, first + k,
                                            unit) for k in range(count)]
        self.template = self.payload(None)
        """The payload with the constant fields and zero variable elements."""
        when = () if message.when is None else (message.when[0],)
        if when and when[0] not in STATUS.fields:
            raise ValueError(f"{message.name} is sent when {when[0]!r}, which the status "
                             f"record does not have")
        self.reads = frozenset([s.value for s in self.sources if isinstance(s.value, str)]
                               + list(when))
        """The record fields the message reads (its ``when`` among them)."""

    def values(self, r: np.ndarray | None) -> dict:
        """Field name -> wire value (arrays as lists) from the derived record r (None: the
        template's)."""
        return {field.name: _wire_value(field, source, r)
                for field, source in zip(self.fields, self.sources, strict=True)}

    def payload(self, r: np.ndarray | None) -> bytes:
        """The payload, packed by pymavlink's struct of the message (wire order)."""
        flat = [v for value in self.values(r).values()
                for v in (value if isinstance(value, list) else [value])]
        return self.message.msg_class.unpacker.pack(*flat)


LAYOUTS = {name: Layout(m) for name, m in MESSAGES.items()}
"""Every message's payload layout, by name."""
SENT_WHEN = {name: (_start(m.when[0]), m.when[1]) for name, m in MESSAGES.items()
             if m.when is not None}
"""The messages sent only while a record field is nonzero: name -> (its record offset, why
not)."""


def sendable(names: tuple[str, ...], r: np.ndarray) -> tuple[str, ...]:
    """``names`` less the messages record r has nothing to send of (SENT_WHEN), in order."""
    if SENT_WHEN.keys().isdisjoint(names):
        return names
    return tuple(name for name in names if name not in SENT_WHEN or r[SENT_WHEN[name][0]] != 0)


def unavailable(name: str, r: np.ndarray) -> str:
    """Why record r has nothing to send of message ``name`` ('' when it has)."""
    when = SENT_WHEN.get(name)
    return when[1] if when is not None and r[when[0]] == 0 else ""
_VEHICLE = frozenset(name for name in STATUS.fields
                     if STATUS.vehicle.start <= _start(name) < STATUS.vehicle_derived.stop)
"""The record fields of the vehicle's status and what is derived from it."""


def reads_vehicle(name: str) -> bool:
    """The message reads the vehicle's status (STATUS.vehicle, or what is derived from it),
    which the vehicle then writes first."""
    return not LAYOUTS[name].reads.isdisjoint(_VEHICLE)


for _name, _message in MESSAGES.items():
    if _message.when is not None and _message.when[0] not in _VEHICLE:
        raise ValueError(f"{_name} is sent when {_message.when[0]}, which is not of the "
                         f"vehicle's status (the vehicle writes that part before it asks)")


def wire_value(name: str, field: str, value: float) -> float:
    """One SI value as the table sends it in field ``field`` of message ``name`` (its Unit's
    conversion, integral for an integer field)."""
    params, integer = conversion(name, field)
    return convert(value, *params.tolist(), integer)


@functools.cache
def conversion(name: str, field: str) -> tuple[np.ndarray, bool]:
    """``convert``'s arguments for field ``field`` of message ``name``: its Unit's, and
    whether the field is an integer (looked up once per field)."""
    layout = LAYOUTS[name]
    wire_field = next(f for f in layout.fields if f.name == field)
    source = layout.message.sources[field]
    unit = _IDENTITY if source.unit is None else source.unit
    return np.array(unit.params), wire_field.integer


def build(name: str, r: np.ndarray) -> codec.Encoded:
    """The message ``name`` of status record r (its derived fields written first), the
    payload packed by pymavlink's struct of the message from the fields in wire order. An
    integer out of its field's range raises (struct.error), where the compiled encoder
    saturates it."""
    derive(r, DERIVE_AT)
    layout = LAYOUTS[name]
    return codec.Encoded(layout.message.msg_class, layout.payload(r))
