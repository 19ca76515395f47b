"""PX4's flight modes as they travel on the wire (docs/design.md §2).

A mode is a (main, sub) pair, encoded in HEARTBEAT.custom_mode and DO_SET_MODE as PX4 does it:
custom_mode = main << 16 | sub << 24 (px4_custom_mode.h). The names are PX4's, as QGroundControl
and MAVSDK show them.
"""

from __future__ import annotations

MAIN_MANUAL = 1
MAIN_ALTCTL = 2
MAIN_POSCTL = 3
MAIN_AUTO = 4
MAIN_ACRO = 5
MAIN_OFFBOARD = 6
MAIN_STABILIZED = 7
SUB_ORBIT = 1
"""POSCTL sub-mode of DO_ORBIT."""
SUB_TAKEOFF = 2
SUB_LOITER = 3
SUB_MISSION = 4
SUB_RTL = 5
SUB_LAND = 6
SUB_FOLLOW_TARGET = 8

MANUAL = (MAIN_MANUAL, 0)
ALTCTL = (MAIN_ALTCTL, 0)
POSCTL = (MAIN_POSCTL, 0)
ORBIT = (MAIN_POSCTL, SUB_ORBIT)
TAKEOFF = (MAIN_AUTO, SUB_TAKEOFF)
LOITER = (MAIN_AUTO, SUB_LOITER)
MISSION = (MAIN_AUTO, SUB_MISSION)
RTL = (MAIN_AUTO, SUB_RTL)
LAND = (MAIN_AUTO, SUB_LAND)
FOLLOW_TARGET = (MAIN_AUTO, SUB_FOLLOW_TARGET)
ACRO = (MAIN_ACRO, 0)
OFFBOARD = (MAIN_OFFBOARD, 0)
STABILIZED = (MAIN_STABILIZED, 0)

MODE_NAMES = {
    MANUAL: "MANUAL", ALTCTL: "ALTCTL", POSCTL: "POSCTL", ORBIT: "ORBIT",
    TAKEOFF: "AUTO.TAKEOFF", LOITER: "AUTO.LOITER", MISSION: "AUTO.MISSION", RTL: "AUTO.RTL",
    LAND: "AUTO.LAND", FOLLOW_TARGET: "AUTO.FOLLOW_TARGET", ACRO: "ACRO", OFFBOARD: "OFFBOARD",
    STABILIZED: "STABILIZED",
}
"""Every mode this vehicle flies, keyed by (main, sub)."""
STICK_MODES = frozenset((MANUAL, ALTCTL, POSCTL, ACRO, STABILIZED))
"""Modes flown from MANUAL_CONTROL sticks: they need a manual-control stream."""


def custom_mode(mode: tuple[int, int]) -> int:
    """PX4 custom_mode field of a (main, sub) mode."""
    return (mode[0] << 16) | (mode[1] << 24)


def mode_from_custom(custom: int) -> tuple[int, int]:
    """(main, sub) of a PX4 custom_mode."""
    return (custom >> 16) & 0xFF, (custom >> 24) & 0xFF


def mode_from_request(main: int, sub: int) -> tuple[int, int]:
    """The mode a DO_SET_MODE (main, sub) asks for: AUTO without a sub-mode is LOITER, and the
    sub-mode of a mode that has none is ignored, as PX4 does."""
    if main == MAIN_AUTO:
        return (main, sub or SUB_LOITER)
    if main == MAIN_POSCTL and sub == SUB_ORBIT:
        return ORBIT
    return (main, 0)


MODE_FLAG_CUSTOM = 1
"""MAV_MODE_FLAG_CUSTOM_MODE_ENABLED: param2/param3 of DO_SET_MODE carry the PX4 mode."""
MODE_FLAG_AUTO = 4
"""MAV_MODE_FLAG_AUTO_ENABLED."""
MODE_FLAG_GUIDED = 8
"""MAV_MODE_FLAG_GUIDED_ENABLED."""
MODE_FLAG_STABILIZE = 16
"""MAV_MODE_FLAG_STABILIZE_ENABLED."""
MODE_FLAG_MANUAL = 64
"""MAV_MODE_FLAG_MANUAL_INPUT_ENABLED."""


def mode_from_base(base_mode: int) -> tuple[int, int] | None:
    """The mode a DO_SET_MODE without the custom flag asks for, read from its base-mode flags as
    PX4's commander reads them (AUTO: the mission; manual input with GUIDED: POSCTL, with
    STABILIZE: STABILIZED, else MANUAL); None when the flags name no mode."""
    if base_mode & MODE_FLAG_AUTO:
        return MISSION
    if base_mode & MODE_FLAG_MANUAL:
        if base_mode & MODE_FLAG_GUIDED:
            return POSCTL
        if base_mode & MODE_FLAG_STABILIZE:
            return STABILIZED
        return MANUAL
    return None
