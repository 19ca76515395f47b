"""The vehicle's .ulg: a ULog writer (flightstack/log/ulog.py) begun with the vehicle's
information and parameter table, then fed each step's status record and flown setpoint as
PX4's topics (flightstack/log/topics.py), the commands and sticks received, the STATUSTEXTs
and the parameters set. The steps are buffered as rows and encoded WRITE_STEPS at a time,
in one write with what arrived meanwhile."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flightstack.autopilot.cascade import Setpoint
from flightstack.autopilot.manual import Sticks
from flightstack.autopilot.paramtable import ParameterTable
from flightstack.core import codec
from flightstack.core.layout import STATUS
from flightstack.core.messages import FLIGHT_SW_VERSION
from flightstack.log.topics import (
    COLUMNS,
    EVENT_TOPICS,
    RC_INPUT_MAX_CHANNELS,
    RC_INPUT_SOURCE_MAVLINK,
    RC_RSSI_MAX,
    STICK_CHANNELS,
    TIME,
    TOPICS,
    Kind,
    StepTopics,
    column,
)
from flightstack.log.ulog import Packer, UlogWriter
from flightstack.mavlink.inbox import CommandRequest

SYS_NAME = "mpcgps"
"""The information's sys_name (PX4's 'PX4')."""
SYS_OS_NAME = "Python"
"""The information's sys_os_name (PX4's 'Linux' in SITL)."""
VER_HW = "SITL"
"""The information's ver_hw (PX4 SITL's 'PX4_SITL')."""
RELEASE_TYPE_FINAL = 0xFF
"""ver_sw_release's last byte for a release (PX4's version encoding)."""
WRITE_STEPS = 20
"""Steps buffered per write (1 s of vehicle time, 10 to 15 kB): what a killed vehicle's log
may lack. PX4's logger also writes in chunks (of at least 4 kB) rather than per message; here
each write costs a system call and each encoding a compiled call, about 25 µs together,
which spread over 20 steps is about 1 µs of each step's tick."""
_TIME, _TRAJECTORY = column(TIME), column("trajectory")


class FlightLog:
    """One vehicle's ULog file, written as the flight goes."""

    def __init__(self, path: Path, params: ParameterTable, system_id: int, motors: int,
                 t_us: int, record: np.ndarray):
        self.path = path
        self.params = params
        self.writer = UlogWriter(open(path, "wb", buffering=0))  # noqa: SIM115
        info = {"sys_name": SYS_NAME, "ver_hw": VER_HW, "ver_sw": SYS_NAME,
                "ver_sw_release": FLIGHT_SW_VERSION | RELEASE_TYPE_FINAL,
                "sys_os_name": SYS_OS_NAME, "sys_mcu": SYS_OS_NAME,
                "time_ref_utc": 0,  # the UTC offset, s (PX4's SDLOG_UTC_OFFSET)
                "sys_uuid": f"{SYS_NAME}{system_id}",
                "sys_toolchain": "CPython"}
        self._t_us = t_us
        self.writer.begin(t_us, info, [(spec.name, params[spec.name], spec.integer)
                                       for spec in params.specs], TOPICS)
        self.topics = StepTopics(self.writer.msg_ids, system_id, motors)
        self._rows = np.zeros((WRITE_STEPS, COLUMNS))
        """The buffered steps' rows: the record, then what the step adds."""
        self._logged = np.zeros((WRITE_STEPS, len(Kind)), bool)
        """Which of a buffered step's topics are logged, by Kind."""
        self._logged[:, Kind.STEP] = True
        self._record = memoryview(record)
        """The status record logged each step (its owner rewrites it in place)."""
        self._records = [memoryview(row[:STATUS.size]) for row in self._rows]
        """Each buffered step's record, in its row (memoryviews: the step's copy is a
        memoryview's slice assignment, a few times cheaper than numpy's)."""
        self._vehicle_bits = self._trajectory_bits = 0
        """Bit k: buffered step k wrote the vehicle part, flew a trajectory setpoint."""
        self._buffered = 0
        self._command, self._rc = (Packer(topic, self.writer.msg_ids[topic.name])
                                   for topic in EVENT_TOPICS)

    def step(self, vehicle: bool, trajectory: Setpoint | None) -> None:
        """One step: the record as it stands (its vehicle part written this step when
        ``vehicle``) and the trajectory setpoint flown (None: none); every WRITE_STEPS steps,
        everything buffered out in one write."""
        k = self._buffered
        self._records[k][:] = self._record
        if vehicle:
            self._vehicle_bits |= 1 << k
        if trajectory is not None:
            self._trajectory_bits |= 1 << k
            row, at = self._rows[k], _TRAJECTORY
            row[at:at + 3] = trajectory.p_ned_m
            row[at + 3:at + 6] = trajectory.v_ned_m_s
            row[at + 6:at + 9] = trajectory.a_ned_m_s2
            row[at + 9] = trajectory.yaw_rad
            row[at + 10] = trajectory.yaw_rate_rad_s
        self._buffered = k + 1
        if k + 1 == WRITE_STEPS:
            self._write()

    def _write(self) -> None:
        """The buffered steps' messages written out in one write, after what arrived
        meanwhile."""
        n = self._buffered
        encoded: memoryview | bytes = b""
        if n:
            encoded = self.topics.encode(self._rows, n, self._logged, self._vehicle_bits,
                                         self._trajectory_bits)
            self._t_us = int(self._rows[n - 1, _TIME])
            self._buffered = self._vehicle_bits = self._trajectory_bits = 0
        self.writer.flush(self._t_us, encoded)

    def command(self, request: CommandRequest, t_us: int) -> None:
        """A MAV_CMD received (vehicle_command, from_external as PX4's receiver sets it)."""
        p = request.params
        self.writer.data(self._command.pack(t_us, *p, request.command, *request.target,
                                            *request.sender, 0, True))

    def sticks(self, sticks: Sticks, t_us: int) -> None:
        """A MANUAL_CONTROL sample, as PX4's virtual RC input (input_rc)."""
        values = codec.virtual_rc_us(sticks.pitch, sticks.roll, sticks.throttle, sticks.yaw)
        self.writer.data(self._rc.pack(
            t_us, t_us, STICK_CHANNELS, RC_RSSI_MAX, False, False, 0, 1, 0,
            RC_INPUT_SOURCE_MAVLINK, *values, *(0,) * (RC_INPUT_MAX_CHANNELS - len(values))))

    def text(self, severity: int, t_us: int, text: str) -> None:
        """A STATUSTEXT, its MAV_SEVERITY the log level (both syslog's)."""
        self.writer.text(severity, t_us, text)

    def parameter(self, name: str) -> None:
        """A parameter's new value, after the steps before it (a reader times it by the data
        message before it)."""
        self._write()
        spec = self.params.specs[self.params.index(name)]
        self.writer.parameter(name, self.params[name], spec.integer)

    def close(self) -> None:
        """Write what is buffered and close the file."""
        self._write()
        self.writer.close()
