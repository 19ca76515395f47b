"""What the vehicle's modules want announced on every link: STATUSTEXTs and other messages.

The commander, the navigator and the MAV_CMDs queue them as they happen; the server sends them
at the start of its next output (``SitlServer._publish``), texts first, as PX4's modules
publish ``mavlink_log`` and the mavlink module sends it.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

log = logging.getLogger(__name__)


@dataclass
class Events:
    """The queue of announcements: STATUSTEXTs and other messages, each in its order."""

    texts: list[tuple[int, str]] = field(default_factory=list)
    """Queued (severity, text) pairs."""
    messages: list = field(default_factory=list)
    """Queued messages for every link (MISSION_ITEM_REACHED, MISSION_CURRENT)."""

    def say(self, severity: int, text: str) -> None:
        """Queue a STATUSTEXT and log it."""
        self.texts.append((severity, text))
        log.info("%s", text)
