"""What the vehicle receives, as small frozen records, and the inbox they wait in.

The message handlers (flightstack/mavlink/handlers.py) and the mission service
(flightstack/autopilot/mission.py) decode what arrives and put it here; they touch no vehicle state.
The server drains the inbox into the commander, the navigator and the flight control
(``SitlServer.drain``), in the order the records arrived, as PX4's mavlink receiver publishes uORB
topics that its modules read.

The records: a motor command (``MotorCommand``), an offboard position target
(``codec.PositionTarget``), an offboard attitude target (``cascade.AttitudeSetpoint``), the
sticks (``manual.Sticks``), a MAV_CMD (``CommandRequest``), a parameter set
(``ParameterUpdate``), another component's battery (``codec.BatteryReport``), a follow target's
report (``followtarget.TargetFix``), and the mission
service's: a plan uploaded or cleared (``mission.PlanChange``) and the mission item to fly next
(``mission.CurrentItem``).
"""

from __future__ import annotations

from typing import NamedTuple


class MotorCommand(NamedTuple):
    """A SET_ACTUATOR_CONTROL_TARGET of group 0 with finite controls (docs/design.md §2)."""

    controls: tuple[float, ...]
    """Motors 1..N (the airframe's), normalized, as received (clamped to [0, 1] where they
    are flown)."""
    time_usec: int
    """The frame stamp it answers (lockstep, docs/design.md §3)."""
    link: str
    """The link it came on ('gcs', 'api' or 'payload')."""


class CommandRequest(NamedTuple):
    """A MAV_CMD from COMMAND_LONG, COMMAND_INT or SET_MODE (flightstack/mavlink/commands.py)."""

    command: int
    """MAV_CMD id."""
    params: tuple[float, ...]
    """param1..param7 as the command reads them (positions as in ``commands``'s docstring)."""
    frame: int
    """MAV_FRAME of the position in params 5..7."""
    link: str
    """The link it came on, which its COMMAND_ACK goes back on."""
    sender: tuple[int, int]
    """System and component id of the sender (the ACK's target)."""
    target: tuple[int, int]
    """The system and component id it was addressed to (0: any)."""


class ParameterUpdate(NamedTuple):
    """A parameter PARAM_SET changed (PX4's ``parameter_update``)."""

    name: str
    """Its name."""


class Inbox:
    """The records received and not yet applied, oldest first (``SitlServer.drain`` takes
    them from the front)."""

    def __init__(self) -> None:
        self.records: list = []
        """Waiting records."""
        self.put = self.records.append
        """Add one record."""
