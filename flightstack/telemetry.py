"""Which messages each link streams, at what rate, and how each is built from a snapshot.

Rates are PX4's defaults (mavlink_main.cpp, NORMAL mode for the GCS link, ONBOARD for the API
link), capped at the 20 Hz control rate at which sensors are sampled (docs/design.md §3). The sensor
*frame* of a step (``flightstack.core.wire``'s message sets) goes out on the API link every
step, in a fixed order, and closes the step: OBSTACLE_DISTANCE last in ``onboard`` mode,
ODOMETRY last in ``instrumented`` mode.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from flightstack.core import codec
from flightstack.core.codec import mavlink
from flightstack.core.layout import STATE
from flightstack.core.quaternion import quat_to_euler
from flightstack.core.wire import INSTRUMENTED_FRAME
from flightstack.sensors import RANGEFINDER_MAX_M, RANGEFINDER_MIN_M

GCS_STREAMS_HZ = {
    "HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0, "ATTITUDE": 10.0,
    "ATTITUDE_QUATERNION": 10.0, "LOCAL_POSITION_NED": 10.0, "GLOBAL_POSITION_INT": 5.0,
    "GPS_RAW_INT": 1.0, "HOME_POSITION": 0.5, "HIGHRES_IMU": 2.0, "DISTANCE_SENSOR": 1.0,
    "OBSTACLE_DISTANCE": 1.0, "SERVO_OUTPUT_RAW": 2.0, "BATTERY_STATUS": 0.5,
    "SYSTEM_TIME": 1.0, "MISSION_CURRENT": 1.0,
}
"""The GCS link's telemetry set (docs/design.md §1)."""

API_INSTRUMENTED_STREAMS_HZ = {
    "HEARTBEAT": 1.0, "SYS_STATUS": 5.0, "EXTENDED_SYS_STATE": 5.0, "ATTITUDE": 5.0,
    "LOCAL_POSITION_NED": 5.0, "GLOBAL_POSITION_INT": 5.0, "GPS_RAW_INT": 1.0,
    "HOME_POSITION": 0.5, "SERVO_OUTPUT_RAW": 2.0, "BATTERY_STATUS": 0.5, "SYSTEM_TIME": 1.0,
    "MISSION_CURRENT": 1.0,
}
"""Periodic messages of the API link in ``instrumented`` mode, besides the frame."""

API_ONBOARD_STREAMS_HZ = {"HEARTBEAT": 1.0, "SYS_STATUS": 5.0}
"""Periodic messages of the API link in ``onboard`` mode, besides the frame."""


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

MESSAGE_IDS = {name: getattr(mavlink, f"MAVLINK_MSG_ID_{name}") for name in
               set(GCS_STREAMS_HZ) | set(INSTRUMENTED_FRAME) | {"ODOMETRY", "AUTOPILOT_VERSION"}}
MESSAGE_IDS["PROTOCOL_VERSION"] = codec.ProtocolVersionMessage.id
"""Message name -> id, for SET_MESSAGE_INTERVAL and REQUEST_MESSAGE."""
MESSAGE_NAMES = {v: k for k, v in MESSAGE_IDS.items()}
"""Message id -> name."""

BATTERY_CAPACITY_MAH = 5100.0
"""IRIS+ 3S pack."""


@dataclass
class Snapshot:
    """What the builders need from the vehicle at one step."""

    t_s: float
    """Simulated time."""
    x: np.ndarray
    """True 13-D state."""
    frame: object
    """The step's SensorFrame."""
    command: list[float]
    """Normalized motor outputs in [0, 1] (0 when stopped)."""
    armed: bool
    """Armed state."""
    custom_mode: int
    """PX4 custom mode."""
    base_mode_extra: int
    """base_mode bits beside CUSTOM_MODE_ENABLED and SAFETY_ARMED."""
    system_status: int
    """MAV_STATE."""
    landed_state: int
    """MAV_LANDED_STATE."""
    health: int
    """SYS_STATUS health bits."""
    errors_comm: int
    """Rejected input so far (SYS_STATUS.errors_comm)."""
    consumed_mah: float
    """Battery use so far."""
    origin: tuple[float, float, float]
    """Latitude, longitude (deg) and altitude AMSL (m) of the local NED origin."""
    home_ned_m: np.ndarray
    """The home point in local NED (the origin until DO_SET_HOME moves it)."""
    gps_fix: bool = True
    """The GPS has a 3D fix (False after an injected GPS failure)."""
    mission_current: object = None
    """The MISSION_CURRENT message of this moment."""


class StreamSchedule:
    """Per-link message intervals in simulated time, adjustable by SET_MESSAGE_INTERVAL."""

    def __init__(self, rates_hz: dict[str, float]):
        self.defaults = {name: 1.0 / hz for name, hz in rates_hz.items()}
        self.intervals = dict(self.defaults)
        self.next_due: dict[str, float] = {name: 0.0 for name in rates_hz}
        self._earliest = 0.0

    def set_interval(self, name: str, interval_s: float | None) -> None:
        """None restores the default; math.inf disables."""
        if interval_s is None:
            interval_s = self.defaults.get(name, math.inf)
        self.intervals[name] = interval_s
        self.next_due.setdefault(name, 0.0)
        self._earliest = 0.0

    def due(self, t_s: float) -> list[str]:
        """Names due at t_s; advances their next due time."""
        if t_s + 1e-9 < self._earliest:
            return []
        out = []
        earliest = math.inf
        now = t_s + 1e-9
        next_due = self.next_due
        for name, interval in self.intervals.items():
            if interval == math.inf:
                continue
            due_s = next_due[name]
            if now >= due_s:
                out.append(name)
                following = due_s + interval
                due_s = next_due[name] = following if following > now else t_s + interval
            if due_s < earliest:
                earliest = due_s
        self._earliest = earliest
        return out


def heartbeat(snap: Snapshot):
    """HEARTBEAT: QUADROTOR, autopilot PX4, PX4 custom mode, armed bit."""
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | snap.base_mode_extra
    if snap.armed:
        base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    return codec.heartbeat(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base,
                           snap.custom_mode, snap.system_status)


def battery(consumed_mah: float, command: list[float], armed: bool) -> tuple[float, float, float]:
    """(voltage V, current A, remaining %) of a simple 3S discharge model."""
    remaining = max(0.0, 100.0 * (1.0 - consumed_mah / BATTERY_CAPACITY_MAH))
    current = 12.0 * (sum(command) / len(command) / 0.7) if armed else 0.4
    return 11.1 + 1.5 * remaining / 100.0, current, remaining


def _battery(snap: Snapshot) -> tuple[float, float, float]:
    """``battery`` of a snapshot."""
    return battery(snap.consumed_mah, snap.command, snap.armed)


def _sys_status(snap: Snapshot):
    volts, amps, remaining = _battery(snap)
    return codec.sys_status(SENSOR_BITS, SENSOR_BITS, snap.health, volts, amps, remaining,
                            min(snap.errors_comm, 65535))


def _attitude(snap: Snapshot):
    roll, pitch, yaw = quat_to_euler(snap.x[STATE.q_wxyz])
    return codec.attitude(snap.t_s, roll, pitch, yaw, snap.x[STATE.w_frd])


def _attitude_quaternion(snap: Snapshot):
    """ATTITUDE_QUATERNION of the onboard estimate, w >= 0 (``quat_canonical``'s convention)."""
    q = snap.frame.q_est_wxyz.tolist()
    if q[0] < 0:
        q = [-v for v in q]
    return codec.attitude_quaternion(snap.t_s, q, snap.frame.gyro_frd_rad_s.tolist())


def _highres_imu(snap: Snapshot):
    f = snap.frame
    return codec.highres_imu(snap.t_s, f.specific_force_frd_m_s2, f.gyro_frd_rad_s,
                             f.mag_frd_gauss, f.pressure_hpa, f.pressure_alt_m, 25.0)


def _battery_status(snap: Snapshot):
    volts, amps, remaining = _battery(snap)
    return codec.battery_status(volts, amps, snap.consumed_mah, remaining)


def _autopilot_version(snap: Snapshot):
    capabilities = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
    return mavlink.MAVLink_autopilot_version_message(
        capabilities, (1 << 24) | (15 << 16), 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
        0, [0] * 18,
    )


BUILDERS = {
    "HEARTBEAT": heartbeat,
    "SYS_STATUS": _sys_status,
    "EXTENDED_SYS_STATE": lambda snap: codec.extended_sys_state(snap.landed_state),
    "ATTITUDE": _attitude,
    "ATTITUDE_QUATERNION": _attitude_quaternion,
    "LOCAL_POSITION_NED": lambda snap: codec.local_position_ned(
        snap.t_s, snap.x[STATE.p_ned].tolist(), snap.x[STATE.v_ned].tolist()),
    "GLOBAL_POSITION_INT": lambda snap: codec.global_position_int(
        snap.t_s, snap.x[STATE.p_ned].tolist(), snap.x[STATE.v_ned].tolist(),
        float(quat_to_euler(snap.x[STATE.q_wxyz])[2]),
        snap.origin, float(snap.home_ned_m[2])),
    "GPS_RAW_INT": lambda snap: codec.gps_raw_int(
        snap.t_s, snap.x[STATE.p_ned].tolist(), snap.x[STATE.v_ned].tolist(), snap.origin,
        *((10, 3) if snap.gps_fix else (0, 0))),
    "HOME_POSITION": lambda snap: codec.home_position(snap.origin, snap.home_ned_m,
                                                      t_s=snap.t_s),
    "HIGHRES_IMU": _highres_imu,
    "DISTANCE_SENSOR": lambda snap: codec.distance_sensor(
        snap.t_s, snap.frame.range_down_m, RANGEFINDER_MIN_M, RANGEFINDER_MAX_M),
    "OBSTACLE_DISTANCE": lambda snap: codec.obstacle_distance(snap.t_s, snap.frame.ranges_m),
    "VISION_SPEED_ESTIMATE": lambda snap: codec.vision_speed_estimate(snap.t_s,
                                                                      snap.frame.v_ned_m_s),
    "ODOMETRY": lambda snap: codec.odometry(snap.t_s, snap.frame.mocap_state),
    "SERVO_OUTPUT_RAW": lambda snap: codec.servo_output_raw(snap.t_s, snap.command),
    "BATTERY_STATUS": _battery_status,
    "SYSTEM_TIME": lambda snap: codec.system_time(time.time(), snap.t_s),
    "AUTOPILOT_VERSION": _autopilot_version,
    "PROTOCOL_VERSION": lambda snap: codec.protocol_version(),
    "MISSION_CURRENT": lambda snap: snap.mission_current,
}
"""Message name -> its builder from a snapshot (every streamed, frame or requested message)."""


def build(name: str, snap: Snapshot):
    """The message ``name`` for this snapshot (KeyError for a message no builder makes)."""
    return BUILDERS[name](snap)
