"""Which messages each link streams and at what rate (what each is made of: the message
table, flightstack/core/messages.py).

Rates are PX4's defaults (mavlink_main.cpp, NORMAL mode for the GCS link, ONBOARD for the API
link; the payload link's below), capped at the 20 Hz control rate at which sensors are sampled
(docs/design.md §3). The sensor *frame* of a step (``flightstack.core.wire``'s message sets) goes
out on the API link every step, in a fixed order, and closes the step: OBSTACLE_DISTANCE last in
``onboard`` mode, ODOMETRY last in ``instrumented`` mode. While the built-in controller flies,
the API link's ATTITUDE_QUATERNION also goes out between the frames, at 50 Hz
(``SitlServer._fly_slices``).
"""

from __future__ import annotations

import math

GCS_STREAMS_HZ = {
    "HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0, "ATTITUDE": 10.0,
    "ATTITUDE_QUATERNION": 10.0, "LOCAL_POSITION_NED": 10.0, "GLOBAL_POSITION_INT": 5.0,
    "GPS_RAW_INT": 1.0, "HOME_POSITION": 0.5, "HIGHRES_IMU": 2.0, "DISTANCE_SENSOR": 1.0,
    "OBSTACLE_DISTANCE": 1.0, "SERVO_OUTPUT_RAW": 2.0, "BATTERY_STATUS": 0.5,
    "SYSTEM_TIME": 1.0, "MISSION_CURRENT": 1.0,
    "POSITION_TARGET_GLOBAL_INT": 1.0, "POSITION_TARGET_LOCAL_NED": 1.5, "ATTITUDE_TARGET": 2.0,
    "ORBIT_EXECUTION_STATUS": 2.0,
}
"""The GCS link's telemetry set (docs/design.md §1). The last four go out only while the
built-in controller flies their setpoint (or an orbit), as PX4's do: never in the paper's
motor-level flights."""

API_INSTRUMENTED_STREAMS_HZ = {
    "HEARTBEAT": 1.0, "SYS_STATUS": 5.0, "EXTENDED_SYS_STATE": 5.0, "ATTITUDE": 5.0,
    "LOCAL_POSITION_NED": 5.0, "GLOBAL_POSITION_INT": 5.0, "GPS_RAW_INT": 1.0,
    "HOME_POSITION": 0.5, "SERVO_OUTPUT_RAW": 2.0, "BATTERY_STATUS": 0.5, "SYSTEM_TIME": 1.0,
    "MISSION_CURRENT": 1.0, "POSITION_TARGET_GLOBAL_INT": 10.0, "POSITION_TARGET_LOCAL_NED": 10.0,
    "ATTITUDE_TARGET": 10.0, "ORBIT_EXECUTION_STATUS": 5.0,
}
"""Periodic messages of the API link in ``instrumented`` mode, besides the frame (the last four
as on the GCS link: only while flown)."""

API_ONBOARD_STREAMS_HZ = {"HEARTBEAT": 1.0, "SYS_STATUS": 5.0}
"""Periodic messages of the API link in ``onboard`` mode, besides the frame."""

PAYLOAD_STREAMS_HZ = {"HEARTBEAT": 1.0}
"""Periodic messages of the payload link: its HEARTBEAT; a payload asks for the rest
(SET_MESSAGE_INTERVAL, REQUEST_MESSAGE), where PX4 streams its onboard set within the link's
4000 B/s (px4-rc.mavlink ``-r 4000``)."""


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
        now = t_s + 1e-9
        if now < self._earliest:
            return []
        out = []
        earliest = never = math.inf
        next_due = self.next_due
        for name, interval in self.intervals.items():
            if interval == never:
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
