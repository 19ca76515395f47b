"""The vehicle's status record (flightstack/core/layout.py STATUS), the setpoints it flies and
what it receives, as PX4's uORB topics, for the ULog (flightstack/log/ulog.py).

Topic and field names are PX4's (msg/*.msg), each a subset of PX4's fields: those the
vehicle has. Every topic's ``timestamp`` (and ``timestamp_sample``) is the step's vehicle
time in µs, as MAVLink's time_usec (codec.time_usec). The step topics are declared in blocks
by when they are logged (``Kind``): from the record's every-step part (sensor readings and
true state) each step; from its vehicle part (modes, battery, motors) on the steps where the
vehicle writes that part for its telemetry; the position loop's setpoints while it flies
them. Their values are the record's, converted where the MAVLink message converts them by
the message table's own units (flightstack/core/messages.py), so that a topic equals the
telemetry of its step. The simulation's true state is logged under PX4 SITL's ground-truth
names (``*_groundtruth``); the vehicle's own local position is what LOCAL_POSITION_NED
sends, the true state (the vehicle flies on it, docs/design.md §1). What the vehicle
receives (``EVENT_TOPICS``: a command, the sticks) is logged as it arrives.
"""

from __future__ import annotations

import math
from enum import IntEnum
from typing import NamedTuple

import numpy as np
from numba import njit

from flightstack.core import messages, modes
from flightstack.core.codec import (
    LASER_ANGLE_OFFSET_DEG,
    LASER_INCREMENT_DEG,
    UINT16_MAX,
    mavlink,
)
from flightstack.core.layout import (
    CONTROL_PERIOD_S,
    LASER_MAX_RANGE_M,
    MOTORS_MAX,
    N_LASERS,
    RANGEFINDER_MAX_M,
    RANGEFINDER_MIN_M,
    STATUS,
)
from flightstack.log.ulog import Block, Field, Topic

NAV_STATES = {
    modes.MANUAL: 0, modes.ALTCTL: 1, modes.POSCTL: 2, modes.MISSION: 3, modes.LOITER: 4,
    modes.RTL: 5, modes.ACRO: 10, modes.OFFBOARD: 14, modes.STABILIZED: 15,
    modes.TAKEOFF: 17, modes.LAND: 18, modes.FOLLOW_TARGET: 19, modes.ORBIT: 21,
}
"""PX4 mode -> vehicle_status.nav_state (msg/VehicleStatus.msg NAVIGATION_STATE_*)."""
ARMING_STATE_DISARMED, ARMING_STATE_ARMED = 1, 2
"""vehicle_status.arming_state (msg/VehicleStatus.msg)."""
VEHICLE_TYPE_ROTARY_WING = 1
"""vehicle_status.vehicle_type of a multicopter."""
ROTATION_DOWNWARD_FACING = 25
"""distance_sensor.orientation of the downward rangefinder (msg/DistanceSensor.msg)."""
MAV_DISTANCE_SENSOR_LASER = 0
"""distance_sensor.type and obstacle_distance.sensor_type of a laser."""
ACTUATOR_MOTORS = 12
"""actuator_motors.control's length (msg/ActuatorMotors.msg NUM_CONTROLS)."""
ACTUATOR_OUTPUTS = 16
"""actuator_outputs.output's length (msg/ActuatorOutputs.msg NUM_ACTUATOR_OUTPUTS)."""
OBSTACLE_BINS = 72
"""obstacle_distance.distances' length (msg/ObstacleDistance.msg)."""
RC_INPUT_MAX_CHANNELS = 18
"""input_rc.values' length (msg/InputRc.msg)."""
RC_INPUT_SOURCE_MAVLINK = 6
"""input_rc.input_source of RC made of MAVLink input (msg/InputRc.msg)."""
RC_RSSI_MAX = 100
"""input_rc.rssi of full reception, as PX4's receiver sets it for MAVLink input."""
STICK_CHANNELS = 4
"""input_rc.channel_count: the sticks' channels (the vehicle reads no buttons)."""
INTEGRAL_DT_US = round(CONTROL_PERIOD_S * 1e6)
"""sensor_combined's integration intervals: one step."""


class Kind(IntEnum):
    """When a step topic is logged."""

    STEP = 0
    """Every step."""
    VEHICLE = 1
    """On the steps the vehicle writes the record's vehicle part."""
    TARGET = 2
    """While the position loop flies a setpoint (the record's position_target_valid)."""
    TRAJECTORY = 3
    """While the built-in controller flies a trajectory setpoint."""


TIME = "time"
"""A field's source: the step's time in µs."""
DERIVED = {TIME: 1, "nav_state": 1, "arming_state": 1, "on_ground": 1,
           "output_pwm_us": MOTORS_MAX, "distances_cm": N_LASERS, "trajectory": 11}
"""The values a step adds to its record (their columns follow the record's): the time, what
``StepTopics.encode`` derives from the record (PX4's states, SERVO_OUTPUT_RAW's PWM,
OBSTACLE_DISTANCE's bins) and the trajectory setpoint flown (position, velocity,
acceleration, yaw, yaw rate)."""


class Padded(NamedTuple):
    """An array field's source: a record or derived field's values, then ``fill``."""

    name: str
    """The field whose values come first."""
    fill: float
    """The value of the rest."""


def _f(kind: str, name: str, source, count: int = 1) -> tuple[Field, object]:
    """A field and where its values come from: a STATUS or DERIVED field's name (or its name
    and an element, or ``Padded``), or a constant."""
    return Field(kind, name, count), source


def _position(state: bool) -> list:
    """vehicle_local_position's fields (msg/VehicleLocalPosition.msg) of the true state."""
    return [
        _f("uint64_t", "timestamp", TIME), _f("uint64_t", "timestamp_sample", TIME),
        _f("bool", "xy_valid", 1), _f("bool", "z_valid", 1), _f("bool", "v_xy_valid", 1),
        _f("bool", "v_z_valid", 1),
        _f("float", "x", ("p_ned_m", 0)), _f("float", "y", ("p_ned_m", 1)),
        _f("float", "z", ("p_ned_m", 2)), _f("float", "vx", ("v_ned_m_s", 0)),
        _f("float", "vy", ("v_ned_m_s", 1)), _f("float", "vz", ("v_ned_m_s", 2)),
        _f("double", "ref_lat", "origin_lat_deg" if not state else math.nan),
        _f("double", "ref_lon", "origin_lon_deg" if not state else math.nan),
        _f("float", "ref_alt", "origin_alt_m" if not state else math.nan),
    ]


_STEP = {
    "vehicle_local_position": _position(False),
    "vehicle_attitude": [_f("uint64_t", "timestamp", TIME),
                         _f("uint64_t", "timestamp_sample", TIME),
                         _f("float", "q", "q_est_wxyz", 4)],
    "vehicle_angular_velocity": [_f("uint64_t", "timestamp", TIME),
                                 _f("uint64_t", "timestamp_sample", TIME),
                                 _f("float", "xyz", "gyro_frd_rad_s", 3)],
    "sensor_combined": [
        _f("uint64_t", "timestamp", TIME), _f("float", "gyro_rad", "gyro_frd_rad_s", 3),
        _f("uint32_t", "gyro_integral_dt", INTEGRAL_DT_US),
        _f("int32_t", "accelerometer_timestamp_relative", 0),
        _f("float", "accelerometer_m_s2", "specific_force_frd_m_s2", 3),
        _f("uint32_t", "accelerometer_integral_dt", INTEGRAL_DT_US)],
    "distance_sensor": [
        _f("uint64_t", "timestamp", TIME), _f("uint32_t", "device_id", 0),
        _f("float", "min_distance", RANGEFINDER_MIN_M),
        _f("float", "max_distance", RANGEFINDER_MAX_M),
        _f("float", "current_distance", "range_down_m"), _f("float", "variance", 0.0),
        _f("int8_t", "signal_quality", -1), _f("uint8_t", "type", MAV_DISTANCE_SENSOR_LASER),
        _f("uint8_t", "orientation", ROTATION_DOWNWARD_FACING)],
    "obstacle_distance": [  # OBSTACLE_DISTANCE's fields (flightstack/core/messages.py)
        _f("uint64_t", "timestamp", TIME),
        _f("uint8_t", "frame", mavlink.MAV_FRAME_BODY_FRD),
        _f("uint8_t", "sensor_type", MAV_DISTANCE_SENSOR_LASER),
        _f("uint16_t", "distances", Padded("distances_cm", UINT16_MAX), OBSTACLE_BINS),
        _f("float", "increment", LASER_INCREMENT_DEG), _f("uint16_t", "min_distance", 0),
        _f("uint16_t", "max_distance",
           messages.wire_value("OBSTACLE_DISTANCE", "max_distance", LASER_MAX_RANGE_M)),
        _f("float", "angle_offset", LASER_ANGLE_OFFSET_DEG)],
    "vehicle_local_position_groundtruth": _position(True),
    "vehicle_attitude_groundtruth": [_f("uint64_t", "timestamp", TIME),
                                     _f("uint64_t", "timestamp_sample", TIME),
                                     _f("float", "q", "q_wxyz", 4)],
    "vehicle_angular_velocity_groundtruth": [_f("uint64_t", "timestamp", TIME),
                                             _f("uint64_t", "timestamp_sample", TIME),
                                             _f("float", "xyz", "w_frd_rad_s", 3)],
}
_VEHICLE = {
    "vehicle_status": [
        _f("uint64_t", "timestamp", TIME), _f("uint8_t", "nav_state", "nav_state"),
        _f("uint8_t", "arming_state", "arming_state"),
        _f("uint8_t", "vehicle_type", VEHICLE_TYPE_ROTARY_WING),
        _f("uint8_t", "system_type", "mav_type"), _f("uint8_t", "system_id", None),
        _f("uint8_t", "component_id", 1)],
    "vehicle_land_detected": [
        _f("uint64_t", "timestamp", TIME), _f("bool", "freefall", 0),
        _f("bool", "ground_contact", "on_ground"), _f("bool", "maybe_landed", "on_ground"),
        _f("bool", "landed", "on_ground")],
    "battery_status": [
        _f("uint64_t", "timestamp", TIME), _f("bool", "connected", 1),
        _f("float", "voltage_v", "battery_voltage_v"),
        _f("float", "current_a", "battery_current_a"),
        _f("float", "discharged_mah", "battery_consumed_mah"),
        _f("float", "remaining", "battery_remaining"), _f("float", "temperature", 25.0),
        _f("uint8_t", "id", 1), _f("uint8_t", "warning", 0)],
    "actuator_motors": [
        _f("uint64_t", "timestamp", TIME), _f("uint64_t", "timestamp_sample", TIME),
        _f("uint16_t", "reversible_flags", 0),
        _f("float", "control", Padded("motor_outputs", math.nan), ACTUATOR_MOTORS)],
    "actuator_outputs": [  # each motor's PWM as SERVO_OUTPUT_RAW sends it
        _f("uint64_t", "timestamp", TIME), _f("uint32_t", "noutputs", None),  # the motors
        _f("float", "output", Padded("output_pwm_us", 0.0), ACTUATOR_OUTPUTS)],
}
_TARGET = {
    "vehicle_local_position_setpoint": [  # what POSITION_TARGET_LOCAL_NED sends
        _f("uint64_t", "timestamp", TIME),
        _f("float", "x", ("position_target_ned_m", 0)),
        _f("float", "y", ("position_target_ned_m", 1)),
        _f("float", "z", ("position_target_ned_m", 2)),
        _f("float", "yaw", "position_target_yaw_rad"),
        _f("float", "yawspeed", "position_target_yaw_rate_rad_s"),
        _f("float", "vx", ("position_target_v_ned_m_s", 0)),
        _f("float", "vy", ("position_target_v_ned_m_s", 1)),
        _f("float", "vz", ("position_target_v_ned_m_s", 2)),
        _f("float", "acceleration", "position_target_a_ned_m_s2", 3),
        _f("float", "jerk", math.nan, 3), _f("float", "thrust", math.nan, 3)],
}
_TRAJECTORY = {
    "trajectory_setpoint": [  # the position loop's input, NaN where not set
        _f("uint64_t", "timestamp", TIME),
        _f("float", "position", ("trajectory", 0), 3),
        _f("float", "velocity", ("trajectory", 3), 3),
        _f("float", "acceleration", ("trajectory", 6), 3),
        _f("float", "jerk", math.nan, 3),
        _f("float", "yaw", ("trajectory", 9)), _f("float", "yawspeed", ("trajectory", 10))],
}
_KINDS = {Kind.STEP: _STEP, Kind.VEHICLE: _VEHICLE, Kind.TARGET: _TARGET,
          Kind.TRAJECTORY: _TRAJECTORY}
_STEP_TABLE = {name: fields for table in _KINDS.values() for name, fields in table.items()}
_KIND_OF = {name: kind for kind, table in _KINDS.items() for name in table}

_EVENT = {
    "vehicle_command": [  # a COMMAND_LONG or COMMAND_INT received (msg/VehicleCommand.msg)
        Field("uint64_t", "timestamp"), Field("float", "param1"), Field("float", "param2"),
        Field("float", "param3"), Field("float", "param4"), Field("double", "param5"),
        Field("double", "param6"), Field("float", "param7"), Field("uint32_t", "command"),
        Field("uint8_t", "target_system"), Field("uint8_t", "target_component"),
        Field("uint8_t", "source_system"), Field("uint16_t", "source_component"),
        Field("uint8_t", "confirmation"), Field("bool", "from_external")],
    "input_rc": [  # MANUAL_CONTROL as PX4's virtual RC input (codec.virtual_rc_us)
        Field("uint64_t", "timestamp"), Field("uint64_t", "timestamp_last_signal"),
        Field("uint8_t", "channel_count"), Field("int32_t", "rssi"),
        Field("bool", "rc_failsafe"), Field("bool", "rc_lost"),
        Field("uint16_t", "rc_lost_frame_count"), Field("uint16_t", "rc_total_frame_count"),
        Field("uint16_t", "rc_ppm_frame_length"), Field("uint8_t", "input_source"),
        Field("uint16_t", "values", RC_INPUT_MAX_CHANNELS)],
}

STEP_TOPICS = tuple(Topic(name, tuple(f for f, _ in fields))
                    for name, fields in _STEP_TABLE.items())
"""The topics logged per step, of every Kind."""
EVENT_TOPICS = tuple(Topic(name, tuple(fields)) for name, fields in _EVENT.items())
"""The topics logged as what they carry arrives."""
TOPICS = STEP_TOPICS + EVENT_TOPICS
"""Every topic the vehicle logs, in subscription order."""
COLUMNS = STATUS.size + sum(DERIVED.values())
"""Columns of a step's row: the record, then the DERIVED values."""


def column(name: str) -> int:
    """A step row's first column of a STATUS or DERIVED field."""
    if name in DERIVED:
        return STATUS.size + sum(list(DERIVED.values())[:list(DERIVED).index(name)])
    offset = STATUS.fields[name]
    return offset if isinstance(offset, int) else offset.start


def _width(name: str) -> int:
    """Values in a STATUS or DERIVED field."""
    if name in DERIVED:
        return DERIVED[name]
    offset = STATUS.fields[name]
    return 1 if isinstance(offset, int) else offset.stop - offset.start


def _sources(source, count: int) -> tuple[int | float, ...]:
    """A field's values' sources: columns (int) or constants (float)."""
    if isinstance(source, Padded):
        width = _width(source.name)
        first = column(source.name)
        return tuple(range(first, first + width)) + (float(source.fill),) * (count - width)
    if isinstance(source, str | tuple):
        name, element = source if isinstance(source, tuple) else (source, 0)
        first = column(name) + element
        return tuple(range(first, first + count))
    return (float(source),) * count


_NAV_TABLE = np.zeros(1 << 16, np.float64)
"""nav_state by a custom_mode's main and sub mode (main + 256 sub: modes.mode_from_custom)."""
for (_main, _sub), _nav in NAV_STATES.items():
    _NAV_TABLE[_main + 256 * _sub] = _nav
_AT = np.array([STATUS.t_s, STATUS.custom_mode, STATUS.base_mode, STATUS.landed_state,
                STATUS.position_target_valid, STATUS.motor_outputs.start, STATUS.ranges_m.start,
                column(TIME), column("nav_state"), column("arming_state"), column("on_ground"),
                column("output_pwm_us"), column("distances_cm"), MOTORS_MAX, N_LASERS,
                Kind.VEHICLE, Kind.TARGET, Kind.TRAJECTORY, mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
                ARMING_STATE_ARMED, ARMING_STATE_DISARMED, mavlink.MAV_LANDED_STATE_ON_GROUND],
               np.int64)
"""``_derive``'s columns, sizes, Kinds and enum values, in its order (an argument, not
globals: numba's cache would keep stale ones)."""


def _units(*fields: tuple[str, str]) -> np.ndarray:
    """``messages.convert``'s arguments and integer flag of message fields, a row each."""
    rows = []
    for name, field in fields:
        params, integer = messages.conversion(name, field)
        rows.append([*params, float(integer)])
    return np.array(rows)


_UNITS = _units(("OBSTACLE_DISTANCE", "time_usec"), ("SERVO_OUTPUT_RAW", "servo1_raw"),
                ("OBSTACLE_DISTANCE", "distances"))
"""The Units of time_usec, of SERVO_OUTPUT_RAW's PWM and of OBSTACLE_DISTANCE's bins."""


@njit(cache=True, inline="always")
def _convert(value, units, row):
    """``messages.convert`` of value by units[row]."""
    u = units[row]
    return messages.convert_compiled(value, u[0], u[1], u[2], u[3], u[4], u[5], u[6], u[7],
                                     u[8] != 0.0)


@njit(cache=True)
def _derive(rows, n, logged, vehicle_bits, trajectory_bits, at, units, nav_table):
    """The first n steps' DERIVED values of their records: the time in µs (time_usec's
    Unit), nav_state (a table by main and sub mode), arming_state, on_ground,
    SERVO_OUTPUT_RAW's PWM and OBSTACLE_DISTANCE's bins (their Units); and their Kinds
    logged: the vehicle part's and the trajectory's by bit i of the bits, the position
    loop's setpoint where the record has one."""
    t_at, custom_at, base_at, landed_at, target_at, motors_at, ranges_at = at[:7]
    time_at, nav_at, arming_at, ground_at, pwm_at, cm_at, motors, beams = at[7:15]
    vehicle, target, trajectory, armed_flag, armed, disarmed, on_ground = at[15:22]
    for i in range(n):
        row = rows[i]
        row[time_at] = _convert(row[t_at], units, 0)
        custom = np.int64(row[custom_at])
        row[nav_at] = nav_table[((custom >> 16) & 0xFF) + 256 * ((custom >> 24) & 0xFF)]
        row[arming_at] = armed if np.int64(row[base_at]) & armed_flag else disarmed
        row[ground_at] = 1.0 if row[landed_at] == on_ground else 0.0
        for k in range(motors):
            row[pwm_at + k] = _convert(row[motors_at + k], units, 1)
        for k in range(beams):
            row[cm_at + k] = _convert(row[ranges_at + k], units, 2)
        logged[i, vehicle] = (vehicle_bits >> i) & 1
        logged[i, trajectory] = (trajectory_bits >> i) & 1
        logged[i, target] = row[target_at] != 0.0


class StepTopics:
    """Encodes steps (the rows ``FlightLog`` buffers: the record, then the DERIVED values
    the step adds) as the step topics' data messages, a batch of steps at once."""

    def __init__(self, msg_ids: dict[str, int], system_id: int, motors: int):
        sources = {(name, f.name): _sources(source, f.count)
                   for name, fields in _STEP_TABLE.items() for f, source in fields
                   if source is not None}
        sources["vehicle_status", "system_id"] = (float(system_id),)
        sources["actuator_outputs", "noutputs"] = (float(motors),)
        self.block = Block(STEP_TOPICS, tuple(msg_ids[t.name] for t in STEP_TOPICS), sources,
                           tuple(_KIND_OF[t.name] for t in STEP_TOPICS))

    def encode(self, rows: np.ndarray, n: int, logged: np.ndarray, vehicle_bits: int,
               trajectory_bits: int) -> memoryview:
        """The messages of the first n steps of ``rows`` (their DERIVED values but the
        trajectory's written here) and ``logged`` (steps by Kind, the STEP column set), step
        by step: bit i of the bits says whether step i wrote the vehicle part and flew a
        trajectory setpoint."""
        _derive(rows, n, logged, vehicle_bits, trajectory_bits, _AT, _UNITS, _NAV_TABLE)
        return self.block.encode(rows, logged, n)
