"""The vehicle's events, declared once: what PX4's events interface says of them.

PX4 says what happens twice: a STATUSTEXT (``mavlink_log_*``) and an event (``events::send``,
src/lib/events; docs.px4.io "Events Interface"), an id and binary arguments that a ground
station renders with the event's definition, which the vehicle serves as component metadata
(flightstack/mavlink/metadata.py). Each row of ``EVENTS`` is one event: its name, log level,
message template in libevents' format (``{1}`` the first argument; mavlink/libevents
README "Message and description") and its arguments, an argument of a fixed set of phrases an
enum of ``ENUMS``. The template's wording is the vehicle's STATUSTEXT, so a text the modules
say (flightstack/autopilot/events.py) is its event when it fits a row's template (``said``):
the modules keep saying texts, and a text fits at most one row (tests/unit/test_events.py).

An event's id is PX4's: the component id (1, the autopilot) in the top 8 bits and the low 24
bits of the 32-bit FNV-1a hash of its name (PX4's px4_platform_common/events.h ``ID`` and
Tools/px4events/srcparser.py). Its log levels byte is PX4's: internal level in the high
nibble, external in the low one, both MAV_SEVERITY numbers (libevents' Log: Emergency 0 ..
Debug 7).
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass
from functools import cached_property

COMPONENT_ID = 1
"""The events' component (the autopilot, MAV_COMP_ID_AUTOPILOT1): the ids' top 8 bits."""
NAMESPACE = "px4"
"""The namespace PX4's autopilot events are defined in (PX4's src/lib/events/enums.json)."""
ARGUMENTS_BYTES = 40
"""EVENT.arguments' length: an event's arguments, packed little-endian in order."""
EMERGENCY, ALERT, CRITICAL, ERROR, WARNING, NOTICE, INFO, DEBUG = range(8)
"""libevents' log levels (the MAV_SEVERITY numbers)."""
BASE_TYPES = {"uint8_t": "B", "uint16_t": "H", "uint32_t": "I"}
"""The libevents argument types the table uses, and their struct codes."""


def fnv1a_32(text: str) -> int:
    """The 32-bit FNV-1a hash of a name, as PX4 hashes event names."""
    value = 0x811C9DC5
    for ch in text.encode():
        value = ((value ^ ch) * 0x01000193) & 0xFFFFFFFF
    return value


@dataclass(frozen=True)
class Enum:
    """An argument type of fixed phrases: value i is ``phrases[i]``."""

    name: str
    """libevents enum name (ends in ``_t``)."""
    description: str
    """What the enum is."""
    phrases: tuple[str, ...]
    """The phrase each value renders as, in value order (what the texts say)."""

    type: str = "uint8_t"
    """Its base type."""


@dataclass(frozen=True)
class Argument:
    """One argument of an event."""

    type: str
    """A base type of BASE_TYPES or an enum's name."""
    name: str
    """Its name in the definition."""


@dataclass(frozen=True)
class EventDefinition:
    """One event: PX4's definition as libevents reads it."""

    name: str
    """Event name, unique, as PX4 names its events (module prefix)."""
    log_level: int
    """External and internal log level (``EMERGENCY`` .. ``DEBUG``)."""
    message: str
    """Single-line template, each argument once and in order (argument i+1 at ``{i+1}``); the
    vehicle's STATUSTEXT wording."""
    arguments: tuple[Argument, ...] = ()
    """The arguments in order."""
    description: str = ""
    """Longer explanation (optional)."""

    @property
    def sub_id(self) -> int:
        """The id's low 24 bits: the name's FNV-1a hash."""
        return fnv1a_32(self.name) & 0xFFFFFF

    @property
    def id(self) -> int:
        """The 32-bit event id (EVENT.id)."""
        return COMPONENT_ID << 24 | self.sub_id

    @property
    def log_levels(self) -> int:
        """EVENT.log_levels: internal << 4 | external."""
        return self.log_level << 4 | self.log_level

    @cached_property
    def pattern(self) -> re.Pattern:
        """The texts this event renders as: the template with each argument a group."""
        parts = re.split(r"\{(\d+)\}", self.message)
        regex = "".join(re.escape(part) if i % 2 == 0 else
                        _argument_regex(self.arguments[int(part) - 1].type)
                        for i, part in enumerate(parts))
        return re.compile(regex)

    def render(self, values: tuple[int, ...]) -> str:
        """The message with the argument values in place (enums as their phrase)."""
        return re.sub(r"\{(\d+)\}", lambda m: _phrase(self.arguments[int(m[1]) - 1].type,
                                                      values[int(m[1]) - 1]), self.message)

    def pack(self, values: tuple[int, ...]) -> bytes:
        """EVENT.arguments: the values little-endian in order, zero-padded."""
        codes = "".join(BASE_TYPES[ENUMS[a.type].type if a.type in ENUMS else a.type]
                        for a in self.arguments)
        return struct.pack("<" + codes, *values).ljust(ARGUMENTS_BYTES, b"\0")


@dataclass(frozen=True)
class Said:
    """An event as it happened: its definition and argument values."""

    definition: EventDefinition
    """Which event."""
    values: tuple[int, ...]
    """Its arguments' values (an enum's value its phrase's index)."""


ENUMS = {e.name: e for e in (
    Enum("arming_denied_reason_t", "Why the commander refused to arm", (
        "crashed, reset the vehicle", "switch out of LAND first", "no offboard signal",
        "no manual control input", "Emergency geofence breach")),
    Enum("disarm_reason_t", "Why the vehicle disarmed", (
        "disarmed by command", "not taken off", "landed", "mission item")),
    Enum("geofence_breach_t", "Which part of the geofence the vehicle breached "
         "(flightstack/autopilot/fence.py)", (
             "outside an inclusion fence", "inside an exclusion fence", "beyond GF_MAX_HOR_DIST",
             "above GF_MAX_VER_DIST")),
    Enum("leg_breach_t", "How a mission leg breaches the geofence", (
        "leaves an inclusion fence", "crosses an exclusion fence")),
)}
"""The enums the events' arguments use, by name."""

EVENTS = (
    EventDefinition("commander_armed", INFO, "Armed"),
    EventDefinition("commander_disarmed", INFO, "Disarmed ({1})",
                    (Argument("disarm_reason_t", "reason"),)),
    EventDefinition("commander_arm_denied", CRITICAL, "Arming denied: {1}",
                    (Argument("arming_denied_reason_t", "reason"),),
                    "The commander refused to arm (PX4's Commander::arm and its arming checks)."),
    EventDefinition("commander_arm_denied_mission_geofence", CRITICAL,
                    "Arming denied: Geofence violation for waypoint {1}: its leg {2}",
                    (Argument("uint16_t", "waypoint"), Argument("leg_breach_t", "breach")),
                    "The mission's leg to this waypoint leaves the geofence (PX4's mission "
                    "feasibility check)."),
    EventDefinition("commander_disarm_denied_in_air", WARNING,
                    "Disarming denied: vehicle in the air"),
    EventDefinition("navigator_geofence_breached", WARNING, "Geofence breached: {1}",
                    (Argument("geofence_breach_t", "breach"),)),
    EventDefinition("navigator_reposition_outside_geofence", CRITICAL,
                    "Reposition is outside geofence",
                    description="A DO_REPOSITION target the geofence does not allow is "
                    "acknowledged and left out; the vehicle holds as it was (PX4's navigator)."),
    EventDefinition("navigator_reposition_outside_cont_geofence", CRITICAL,
                    "Reposition is outside contingency geofence",
                    description="A DO_REPOSITION target within GF_CONT_H_MARGIN of the emergency "
                    "geofence is acknowledged and left out; the vehicle holds as it was."),
    EventDefinition("commander_failsafe_geofence_warn", WARNING,
                    "Failsafe warning: Emergency geofence breach",
                    description="GF_ACTION is Warning: no action is triggered (PX4's failsafe "
                    "framework, commander_failsafe_enter_generic_warn)."),
    EventDefinition("commander_failsafe_offboard_lost", WARNING,
                    "Failsafe: offboard control lost, landing"),
    EventDefinition("commander_landing_detected", INFO, "Landing detected"),
    EventDefinition("commander_flight_termination", EMERGENCY, "Flight termination: motors off"),
)
"""Every event the vehicle says (module docstring)."""


def said(text: str) -> Said | None:
    """The event a STATUSTEXT is, with its argument values; None for a text no event
    renders as."""
    for definition in EVENTS:
        match = definition.pattern.fullmatch(text)
        if match:
            return Said(definition, tuple(_value(a.type, g) for a, g in zip(
                definition.arguments, match.groups(), strict=True)))
    return None


def _argument_regex(kind: str) -> str:
    """A group matching what an argument of this type renders as."""
    if kind in ENUMS:
        phrases = sorted(ENUMS[kind].phrases, key=len, reverse=True)
        return "(" + "|".join(map(re.escape, phrases)) + ")"
    return r"(-?\d+)"


def _phrase(kind: str, value: int) -> str:
    """What a value renders as: an enum's phrase, a number's digits."""
    return ENUMS[kind].phrases[value] if kind in ENUMS else str(value)


def _value(kind: str, text: str) -> int:
    """An argument's value from what it rendered as."""
    return ENUMS[kind].phrases.index(text) if kind in ENUMS else int(text)
