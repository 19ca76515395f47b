"""The parameter slots of a MAV_CMD that PX4 does not support, and the check on them: PX4
refuses a mission item (MAV_MISSION_INVALID_PARAMn) or a command (MAV_RESULT_DENIED) that
carries a value other than 0 or NaN in one, and accepts the same item or command with those
slots zero or NaN (PX4's test/mavsdk_tests/test_mavlink_param_validation.py). Declared once
here for both; slots are numbered as MAVLink numbers them, 1 to 7 (5 to 7: a mission item's x,
y and z).

Only commands whose unused slots PX4's check is known for are listed; the others are not
checked, as before this table.
"""

from __future__ import annotations

import math

from flightstack.core.codec import mavlink

UNSUPPORTED_SLOTS = {
    mavlink.MAV_CMD_NAV_WAYPOINT: (3,),  # the pass radius: PX4 flies through the waypoint
    mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: (1, 2, 3, 4),  # all empty
    mavlink.MAV_CMD_NAV_DELAY: (5, 6, 7),  # empty
    mavlink.MAV_CMD_NAV_TAKEOFF: (2, 3),  # empty (param1, the pitch, QGC sends as -1)
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM: (3, 4, 5, 6, 7),  # empty
}
"""By MAV_CMD, the slots PX4 refuses a value in."""
INT32_UNSET = 2**31 - 1
"""A mission item's integer x or y that is not set (MAVLink's INT32_MAX)."""


def unsupported_slot(command: int, values: tuple[float, ...]) -> int:
    """The first slot (1..7) of ``values`` (the seven params in order; a mission item's x and
    y as their integers) holding a value in a slot the command does not support; 0 if none
    does."""
    for slot in UNSUPPORTED_SLOTS.get(command, ()):
        value = values[slot - 1]
        if not math.isnan(value) and value != 0 and not (slot in (5, 6)
                                                         and value == INT32_UNSET):
            return slot
    return 0
