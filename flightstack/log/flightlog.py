"""The vehicle's .ulg: a ULog writer (flightstack/log/ulog.py) begun with the vehicle's
information and parameter table, then fed each step's status record as PX4's topics
(flightstack/log/topics.py), the STATUSTEXTs and the parameters set, one write per
WRITE_STEPS steps."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flightstack.autopilot.paramtable import ParameterTable
from flightstack.core.messages import FLIGHT_SW_VERSION
from flightstack.log.topics import TOPICS, StatusTopics
from flightstack.log.ulog import UlogWriter

SYS_NAME = "mpcgps"
"""The information's sys_name (PX4's 'PX4')."""
SYS_OS_NAME = "Python"
"""The information's sys_os_name (PX4's 'Linux' in SITL)."""
VER_HW = "SITL"
"""The information's ver_hw (PX4 SITL's 'PX4_SITL')."""
RELEASE_TYPE_FINAL = 0xFF
"""ver_sw_release's last byte for a release (PX4's version encoding)."""
WRITE_STEPS = 4
"""Steps buffered per write (0.2 s of vehicle time): what a killed vehicle's log may lack;
a write per step costs a system call each, more than the encoding."""


class FlightLog:
    """One vehicle's ULog file, written as the flight goes."""

    def __init__(self, path: Path, params: ParameterTable, system_id: int, motors: int,
                 t_us: int):
        self.path = path
        self.params = params
        self.writer = UlogWriter(open(path, "wb", buffering=0))  # noqa: SIM115
        info = {"sys_name": SYS_NAME, "ver_hw": VER_HW, "ver_sw": SYS_NAME,
                "ver_sw_release": FLIGHT_SW_VERSION | RELEASE_TYPE_FINAL,
                "sys_os_name": SYS_OS_NAME, "sys_mcu": SYS_OS_NAME,
                "time_ref_utc": 0,  # the UTC offset, s (PX4's SDLOG_UTC_OFFSET)
                "sys_uuid": f"{SYS_NAME}{system_id}",
                "sys_toolchain": "CPython"}
        self._steps = 0
        self._t_us = t_us
        self.writer.begin(t_us, info, [(spec.name, params[spec.name], spec.integer)
                                       for spec in params.specs], TOPICS)
        self.topics = StatusTopics(self.writer.msg_ids, system_id, motors)

    def step(self, record: np.ndarray, t_us: int, vehicle: bool) -> None:
        """One step's topics (the vehicle part's when ``vehicle``: written this step); every
        WRITE_STEPS steps, everything buffered out in one write."""
        self.writer.data(self.topics.step_messages(record, t_us))
        if vehicle:
            self.writer.data(self.topics.vehicle_messages(record, t_us))
        self._steps += 1
        self._t_us = t_us
        if self._steps % WRITE_STEPS == 0:
            self.writer.flush(t_us)

    def text(self, severity: int, t_us: int, text: str) -> None:
        """A STATUSTEXT, its MAV_SEVERITY the log level (both syslog's)."""
        self.writer.text(severity, t_us, text)

    def parameter(self, name: str) -> None:
        """A parameter's new value."""
        spec = self.params.specs[self.params.index(name)]
        self.writer.parameter(name, self.params[name], spec.integer)

    def close(self) -> None:
        """Write what is buffered and close the file."""
        self.writer.flush(self._t_us)
        self.writer.close()
