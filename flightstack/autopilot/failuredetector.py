"""The failure detector's motor checks: which motors have failed, from the ESCs' telemetry, as
PX4's commander reports them (src/modules/commander/failure_detector and
HealthAndArmingChecks/checks/escCheck.cpp) in ``failure_detector_status.motor_failure_mask``.

While armed, two checks, per motor:

- an ESC that stops reporting has failed (FailureDetector::updateMotorStatus: "ESC telemetry
  disappears completely -> dead ESC or power loss on that ESC"; an injected motor OFF kills
  its ESC, so it is reported at once, as PX4 main's failure injection reports it), said as
  PX4's escCheck says it, "ESC<n> offline. Land now!"; it clears when the ESC reports again;
- with ``FD_ACT_EN`` 1, an ESC that has reported current before and whose current differs
  from ``MOTFAIL_C2T`` x its command by more than ``MOTFAIL_OFF`` for ``MOTFAIL_TIME`` (s) has
  failed, "Motor failure: Motor <n> undercurrent detected" (or overcurrent); latched until
  disarmed, as the motor is stopped after it.

Disarmed, nothing is failed. The commander acts on the mask (COM_ACT_FAIL_ACT), the control
allocation removes a failed motor (CA_FAILURE_MODE, flightstack/autopilot/allocation.py).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from flightstack.autopilot.paramtable import ParameterTable


class EscStatus(NamedTuple):
    """The ESCs' telemetry of one step, in motor order (PX4's esc_status)."""

    online: tuple[bool, ...]
    """The ESC reports."""
    current_a: tuple[float, ...]
    """The current it draws (0 while offline)."""
    command: tuple[float, ...]
    """The motor's normalized command in [0, 1] (PX4's actuator_motors, which the check
    compares the current with; 0 for a stopped motor's NaN)."""


class MotorFailureDetector:
    """Which motors have failed (module docstring)."""

    def __init__(self, params: ParameterTable, motors: int) -> None:
        self.params = params
        self.motors = motors
        self.failed = (False,) * motors
        """The failed motors (PX4's motor_failure_mask), motor order."""
        self._latched = [False] * motors
        """Failed by the current check (until disarmed)."""
        self._has_current = [False] * motors
        """The ESC has reported current since arming (the current check's prerequisite)."""
        self._mismatch_since = [math.inf] * motors
        """When its current began to differ from the command's (inf: it does not)."""

    def update(self, t_s: float, armed: bool, escs: EscStatus) -> list[str]:
        """One step of the checks at simulated time t_s; what to say (critical) about the
        motors found failed in it."""
        if not armed:
            self.reset()
            return []
        said = []
        check_current = self.params["FD_ACT_EN"] == 1
        slope_a, tolerance_a = self.params["MOTFAIL_C2T"], self.params["MOTFAIL_OFF"]
        offline = [not online for online in escs.online]
        for i in range(self.motors):
            if offline[i] and not self.failed[i]:
                said.append(f"ESC{i + 1} offline. Land now!")
            if offline[i] or not check_current or self._latched[i]:
                self._mismatch_since[i] = math.inf
                continue
            current = escs.current_a[i]
            self._has_current[i] = self._has_current[i] or current > 0.0
            expected = slope_a * escs.command[i]
            if not self._has_current[i] or abs(expected - current) <= tolerance_a:
                self._mismatch_since[i] = math.inf
                continue
            self._mismatch_since[i] = min(self._mismatch_since[i], t_s)
            if t_s - self._mismatch_since[i] >= self.params["MOTFAIL_TIME"]:
                self._latched[i] = True
                kind = "undercurrent" if current < expected else "overcurrent"
                said.append(f"Motor failure: Motor {i + 1} {kind} detected")
        self.failed = tuple(off or latched for off, latched in zip(offline, self._latched,
                                                                  strict=True))
        return said

    def reset(self) -> None:
        """Disarmed (or an episode reset): no motor failed, the checks start afresh."""
        self.failed = (False,) * self.motors
        self._latched = [False] * self.motors
        self._has_current = [False] * self.motors
        self._mismatch_since = [math.inf] * self.motors
