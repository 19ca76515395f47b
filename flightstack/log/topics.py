"""The vehicle's status record (flightstack/core/layout.py STATUS) as PX4's uORB topics, for
the ULog (flightstack/log/ulog.py).

Topic and field names are PX4's (msg/*.msg), each a subset of PX4's fields: those the
vehicle has. Every topic's ``timestamp`` (and ``timestamp_sample``) is the step's vehicle
time in µs, as MAVLink's time_usec (codec.time_usec). Two blocks: ``STEP_TOPICS`` from the
record's every-step part (sensor readings and true state, written each step), and
``VEHICLE_TOPICS`` from its vehicle part (modes, battery, motors), logged on the steps where
the vehicle writes that part for its telemetry. The simulation's true state is logged under
PX4 SITL's ground-truth names (``*_groundtruth``); the vehicle's own local position is what
LOCAL_POSITION_NED sends, the true state (the vehicle flies on it, docs/design.md §1).
"""

from __future__ import annotations

import math

import numpy as np

from flightstack.core import modes
from flightstack.core.codec import mavlink
from flightstack.core.layout import (
    CONTROL_PERIOD_S,
    MOTORS_MAX,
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
"""distance_sensor.type of a laser rangefinder."""
ACTUATOR_MOTORS = 12
"""actuator_motors.control's length (msg/ActuatorMotors.msg NUM_CONTROLS)."""
ACTUATOR_OUTPUTS = 16
"""actuator_outputs.output's length (msg/ActuatorOutputs.msg NUM_ACTUATOR_OUTPUTS)."""
INTEGRAL_DT_US = round(CONTROL_PERIOD_S * 1e6)
"""sensor_combined's integration intervals: one step."""

TIME = "time"
"""A field's source: the step's time in µs."""


def _f(kind: str, name: str, source, count: int = 1) -> tuple[Field, object]:
    """A field and where its values come from: a STATUS field's name (or its name and an
    element), a constant or TIME; None: the adapter computes it."""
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
        _f("uint64_t", "timestamp", TIME), _f("uint8_t", "nav_state", None),
        _f("uint8_t", "arming_state", None),
        _f("uint8_t", "vehicle_type", VEHICLE_TYPE_ROTARY_WING),
        _f("uint8_t", "system_type", "mav_type"), _f("uint8_t", "system_id", None),
        _f("uint8_t", "component_id", 1)],
    "vehicle_land_detected": [
        _f("uint64_t", "timestamp", TIME), _f("bool", "freefall", 0),
        _f("bool", "ground_contact", None), _f("bool", "maybe_landed", None),
        _f("bool", "landed", None)],
    "battery_status": [
        _f("uint64_t", "timestamp", TIME), _f("bool", "connected", 1),
        _f("float", "voltage_v", "battery_voltage_v"),
        _f("float", "current_a", "battery_current_a"),
        _f("float", "discharged_mah", "battery_consumed_mah"),
        _f("float", "remaining", "battery_remaining"), _f("float", "temperature", 25.0),
        _f("uint8_t", "id", 1), _f("uint8_t", "warning", 0)],
    "actuator_motors": [
        _f("uint64_t", "timestamp", TIME), _f("uint64_t", "timestamp_sample", TIME),
        _f("uint16_t", "reversible_flags", 0), _f("float", "control", None, ACTUATOR_MOTORS)],
    "actuator_outputs": [
        _f("uint64_t", "timestamp", TIME), _f("uint32_t", "noutputs", None),  # the motors
        _f("float", "output", None, ACTUATOR_OUTPUTS)],
}


def _topics(table: dict) -> tuple[Topic, ...]:
    return tuple(Topic(name, tuple(f for f, _ in fields)) for name, fields in table.items())


STEP_TOPICS = _topics(_STEP)
"""The topics of the record's every-step part."""
VEHICLE_TOPICS = _topics(_VEHICLE)
"""The topics of the record's vehicle part."""
TOPICS = STEP_TOPICS + VEHICLE_TOPICS
"""Every topic the vehicle logs, in subscription order."""


class _Filler:
    """One block's values vector: constants set once, STATUS fields gathered in one call,
    timestamps set per step."""

    def __init__(self, block: Block, table: dict, constants: dict[tuple[str, str], float]):
        self.block = block
        self.values = np.zeros(block.size)
        dest, src, times, fixed = [], [], [], []
        for topic, fields in table.items():
            for field, source in fields:
                at = block.offsets[topic, field.name]
                if source == TIME:
                    times.extend(range(at.start, at.stop))
                elif isinstance(source, str | tuple):
                    name, element = source if isinstance(source, tuple) else (source, 0)
                    offset = STATUS.fields[name]
                    start = (offset if isinstance(offset, int) else offset.start) + element
                    dest.extend(range(at.start, at.stop))
                    src.extend(range(start, start + field.count))
                elif source is not None:
                    self.values[at] = source
                    fixed.extend(range(at.start, at.stop))
        for key, value in constants.items():
            self.values[block.offsets[key]] = value
            fixed.extend(range(block.offsets[key].start, block.offsets[key].stop))
        block.fix(self.values, fixed)
        self._dest, self._src = np.array(dest, np.intp), np.array(src, np.intp)
        self._times = np.array(times, np.intp)

    def fill(self, record: np.ndarray, t_us: int) -> np.ndarray:
        """The values of the record's step, ``t_us`` its time."""
        values = self.values
        values[self._dest] = record[self._src]
        values[self._times] = t_us
        return values


class StatusTopics:
    """Encodes the status record's steps as the topics' data messages."""

    def __init__(self, msg_ids: dict[str, int], system_id: int, motors: int):
        self.step = _Filler(Block(STEP_TOPICS, tuple(msg_ids[t.name] for t in STEP_TOPICS)),
                            _STEP, {})
        self.vehicle = _Filler(
            Block(VEHICLE_TOPICS, tuple(msg_ids[t.name] for t in VEHICLE_TOPICS)), _VEHICLE,
            {("vehicle_status", "system_id"): system_id,
             ("actuator_outputs", "noutputs"): motors})
        self.motors = motors
        at = self.vehicle.block.offsets
        self._nav = at["vehicle_status", "nav_state"]
        self._armed = at["vehicle_status", "arming_state"]
        self._contact = at["vehicle_land_detected", "ground_contact"].start
        self._landed = slice(self._contact + 1, self._contact + 3)
        self._motors = at["actuator_motors", "control"]
        self._outputs = at["actuator_outputs", "output"]

    def step_messages(self, record: np.ndarray, t_us: int) -> bytes:
        """The every-step topics' messages."""
        return self.step.block.encode(self.step.fill(record, t_us))

    def vehicle_messages(self, record: np.ndarray, t_us: int) -> bytes:
        """The vehicle part's topics' messages."""
        values = self.vehicle.fill(record, t_us)
        mode = modes.mode_from_custom(int(record[STATUS.custom_mode]))
        values[self._nav] = NAV_STATES.get(mode, 0)
        armed = int(record[STATUS.base_mode]) & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        values[self._armed] = ARMING_STATE_ARMED if armed else ARMING_STATE_DISARMED
        on_ground = record[STATUS.landed_state] == mavlink.MAV_LANDED_STATE_ON_GROUND
        values[self._contact] = values[self._landed] = on_ground
        control = values[self._motors]
        control[:] = math.nan
        control[:MOTORS_MAX] = record[STATUS.motor_outputs]
        output = values[self._outputs]
        output[:] = 0.0
        # each motor's output in PWM µs, as SERVO_OUTPUT_RAW sends (flightstack/core/messages.py)
        pwm = output[:self.motors]
        pwm[:] = record[STATUS.motor_outputs][:self.motors]
        pwm *= 1000.0
        pwm += 1000.0
        pwm[pwm != pwm] = 0.0  # a stopped motor's NaN: SERVO_OUTPUT_RAW's 0
        return self.vehicle.block.encode(values)
