"""The batteries other components of the vehicle report over MAVLink, kept as PX4 keeps them and
streamed beside the vehicle's own pack.

PX4's MAVLink receiver (mavlink_receiver.cpp ``handle_message_battery_status``; PX4's
docs/en/mavlink/receiving_messages.md) takes BATTERY_STATUS only from another component of its own
system, leaves out id 255 and MAV_BATTERY_FUNCTION_PAYLOAD, and publishes each (component, id)
into a battery_status instance of its own, shared by every link, while one is free
(msg/BatteryStatus.msg ``MAX_INSTANCES`` 3, the vehicle's own pack among them). A battery silent
for 5 s is published once more as unhealthy and keeps its instance; its next report makes it
healthy again. PX4's BATTERY_STATUS stream (streams/BATTERY_STATUS.hpp) sends, on each link, the
instances published since that link last sent them, from the autopilot with the battery's own
id: ``due`` gives a link those.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from flightstack.core.codec import BatteryReport, mavlink

MAX_INSTANCES = 3
"""PX4's battery_status instances (msg/BatteryStatus.msg), the vehicle's own pack included."""
TIMEOUT_S = 5.0
"""A battery that has not reported for this long is published as unhealthy (simulated time)."""
NO_ID = 255
"""A BATTERY_STATUS id PX4's receiver does not take."""


class ReportedBattery(NamedTuple):
    """One instance: the battery's latest report and what the stream says of it."""

    report: BatteryReport
    """Its latest BATTERY_STATUS."""
    charge_state: int
    """MAV_BATTERY_CHARGE_STATE: OK while it reports, UNHEALTHY once silent for TIMEOUT_S."""


class _Instance(NamedTuple):
    """A battery_status instance: what it holds, when its battery last reported, and the
    number of its latest publication (the links compare it with the one they sent last)."""

    battery: ReportedBattery
    received_s: float
    published: int


class ReportedBatteries:
    """The reported batteries' instances of one vehicle (module docstring)."""

    def __init__(self, system_id: int):
        self.system_id = system_id
        """The vehicle's system id: only its own components' batteries are taken."""
        self._instances: dict[tuple[int, int], _Instance] = {}
        self._sent: dict[str, dict[tuple[int, int], int]] = {}
        self._publications = 0

    def report(self, report: BatteryReport, t_s: float) -> bool:
        """Take a BATTERY_STATUS received at simulated time t_s; False when PX4's receiver
        leaves it out (another system, the autopilot itself, id 255, a payload's battery, or
        no free instance)."""
        key = (report.component, report.battery_id)
        if (report.system != self.system_id or report.component == mavlink.MAV_COMP_ID_AUTOPILOT1
                or report.battery_id == NO_ID
                or report.function == mavlink.MAV_BATTERY_FUNCTION_PAYLOAD
                or (key not in self._instances and len(self._instances) >= MAX_INSTANCES - 1)):
            return False
        self._publish(key, ReportedBattery(report, mavlink.MAV_BATTERY_CHARGE_STATE_OK), t_s)
        return True

    def due(self, link: str, t_s: float) -> list[ReportedBattery]:
        """The instances published since ``link`` last took them (a silent one published as
        unhealthy first), oldest instance first."""
        for key, instance in list(self._instances.items()):
            battery = instance.battery
            if (battery.charge_state != mavlink.MAV_BATTERY_CHARGE_STATE_UNHEALTHY
                    and t_s - instance.received_s >= TIMEOUT_S):
                self._publish(key, battery._replace(
                    charge_state=mavlink.MAV_BATTERY_CHARGE_STATE_UNHEALTHY), instance.received_s)
        sent = self._sent.setdefault(link, {})
        out = []
        for key, instance in self._instances.items():
            if sent.get(key, -math.inf) < instance.published:
                sent[key] = instance.published
                out.append(instance.battery)
        return out

    def _publish(self, key: tuple[int, int], battery: ReportedBattery, received_s: float) -> None:
        self._publications += 1
        self._instances[key] = _Instance(battery, received_s, self._publications)
