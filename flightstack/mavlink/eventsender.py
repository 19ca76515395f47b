"""The events interface's sending side, as PX4's mavlink module keeps it (mavlink_events.cpp).

Each event said gets the next 16-bit sequence number (wrapping) and goes out as EVENT to every
component (destination 0/0), stamped with the vehicle's clock; the latest BUFFER_EVENTS stay
in a buffer shared by the links, as PX4's EventBuffer is. A receiver (libevents'
ReceiveProtocol, MAVSDK's and QGroundControl's) that sees a gap asks again with REQUEST_EVENT:
each sequence of the range is sent again from the buffer, or answered RESPONSE_EVENT_ERROR
(UNAVAILABLE) with the oldest buffered sequence after it. CURRENT_EVENT_SEQUENCE says the
latest sequence every CURRENT_SEQUENCE_INTERVAL_S of the vehicle's clock, flagged RESET
until the first event (PX4 flags it while its buffer is empty), so a receiver learns what it
missed.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

from flightstack.autopilot.eventtable import Said
from flightstack.core import codec

BUFFER_EVENTS = 20
"""Events kept for REQUEST_EVENT (PX4's EventBuffer capacity)."""
CURRENT_SEQUENCE_INTERVAL_S = 3.0
"""Period of CURRENT_EVENT_SEQUENCE (PX4's SendProtocol::current_sequence_interval)."""
MAX_REQUESTED = BUFFER_EVENTS + 1
"""Sequences of one REQUEST_EVENT answered at most: the buffer and the one before it (PX4
answers every sequence of the range, up to 65536 for a reversed one)."""


@dataclass(frozen=True)
class BufferedEvent:
    """One event sent: what EVENT carries."""

    sequence: int
    """Its sequence number."""
    id: int
    """Event id (flightstack/autopilot/eventtable.py)."""
    log_levels: int
    """Internal << 4 | external log level."""
    arguments: bytes
    """EVENT.arguments, packed."""
    time_boot_ms: int
    """When it was said, on the vehicle's clock."""

    def message(self):
        """The EVENT."""
        return codec.EVENT(0, 0, self.id, self.time_boot_ms, self.sequence, self.log_levels,
                           list(self.arguments))


@dataclass
class EventSender:
    """The vehicle's events: sequence numbers, the buffer, the answers (module docstring)."""

    buffer: deque[BufferedEvent] = field(default_factory=lambda: deque(maxlen=BUFFER_EVENTS))
    """The latest events sent, oldest first."""
    latest: int = 0
    """The latest sequence number used (the first event's is 1)."""
    _next_current_s: float = 0.0

    def publish(self, said: Said, t_s: float) -> BufferedEvent:
        """An event said at t_s: numbered and buffered; the caller sends its ``message()``."""
        self.latest = (self.latest + 1) & 0xFFFF
        event = BufferedEvent(self.latest, said.definition.id, said.definition.log_levels,
                              said.definition.pack(said.values), codec.time_boot_ms(t_s))
        self.buffer.append(event)
        return event

    def current_sequence_due(self, t_s: float) -> bool:
        """Whether CURRENT_EVENT_SEQUENCE is due at t_s (then it is next due an interval on)."""
        if t_s < self._next_current_s:
            return False
        self._next_current_s = t_s + CURRENT_SEQUENCE_INTERVAL_S
        return True

    def current_sequence(self):
        """CURRENT_EVENT_SEQUENCE: the latest sequence, RESET while nothing was sent."""
        return codec.CURRENT_EVENT_SEQUENCE(
            self.latest, 0 if self.buffer else codec.MAV_EVENT_CURRENT_SEQUENCE_FLAGS_RESET)

    def answer(self, first: int, last: int, sender: tuple[int, int]) -> list:
        """The answers to REQUEST_EVENT of first..last (inclusive, wrapping) from sender
        (system, component): each buffered event again, RESPONSE_EVENT_ERROR for the rest."""
        by_sequence = {event.sequence: event for event in self.buffer}
        count = min(((last - first) & 0xFFFF) + 1, MAX_REQUESTED)
        answers = []
        for sequence in ((first + k) & 0xFFFF for k in range(count)):
            event = by_sequence.get(sequence)
            answers.append(event.message() if event is not None else codec.RESPONSE_EVENT_ERROR(
                *sender, sequence, self._oldest_after(sequence),
                codec.MAV_EVENT_ERROR_REASON_UNAVAILABLE))
        return answers

    def _oldest_after(self, sequence: int) -> int:
        """The buffered sequence nearest after ``sequence`` (wrapping); the latest when none
        is (PX4's EventBuffer::get_oldest_sequence_after)."""
        after = [event.sequence for event in self.buffer if event.sequence != sequence]
        return min(after, key=lambda s: (s - sequence) & 0xFFFF, default=self.latest)
