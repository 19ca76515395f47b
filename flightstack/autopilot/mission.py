"""The vehicle's plans (mission, geofence, rally points) and its side of the MAVLink mission
protocol (docs/mavlink-peers.md; https://mavlink.io/en/services/mission.html).

Upload: the client sends MISSION_COUNT, the vehicle asks for each item in turn with
MISSION_REQUEST_INT (again after REQUEST_RESEND_S of silence, giving up after TRANSFER_TIMEOUT_S)
and answers the last with MISSION_ACK; the plan replaces the old one only when complete and every
item is valid. Download: MISSION_REQUEST_LIST -> MISSION_COUNT, then MISSION_ITEM_INT for each
MISSION_REQUEST_INT (MISSION_ITEM for the legacy MISSION_REQUEST). MISSION_CLEAR_ALL clears,
MISSION_SET_CURRENT picks the next mission item. Mission and rally items are kept as they travel
(MISSION_ITEM_INT fields), so a download returns exactly what was uploaded; a fence item is kept as
PX4's mavlink_mission.cpp stores a fence point (``stored_item``).

A fence upload is checked item by item as PX4 checks it, and more strictly where PX4's
test/mavsdk_tests/test_fence_upload.py asks: a polygon arrives one vertex at a time, each with the
command and the vertex count (param1, rounded to the nearest integer as PX4 reads it) of its
first, 3 to MAX_ITEMS[FENCE] vertices; a circle or a return point may not come between them; a
plan may not end inside a polygon (``check_plan``). Any other command in a fence upload is
MAV_MISSION_UNSUPPORTED. A refused item ends the upload and leaves the active plan as it was.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

from flightstack.core import codec
from flightstack.core.codec import mavlink
from flightstack.core.paramslots import unsupported_slot

log = logging.getLogger(__name__)

REQUEST_RESEND_S = 0.5
"""Wall time without the requested item before the request goes out again."""
TRANSFER_TIMEOUT_S = 5.0
"""Wall time without progress after which an upload is abandoned."""

MISSION, FENCE, RALLY = (mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_FENCE,
                         mavlink.MAV_MISSION_TYPE_RALLY)
"""The plan types (MAV_MISSION_TYPE)."""
MAX_ITEMS = {MISSION: 500, FENCE: 64, RALLY: 32}
"""Largest plan of each type: PX4's dataman.h (DM_KEY_FENCE_POINTS_MAX, DM_KEY_SAFE_POINTS_MAX);
a larger MISSION_COUNT is answered MAV_MISSION_NO_SPACE."""
GLOBAL_FRAMES = frozenset((
    mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT))
"""Frames whose x, y are latitude and longitude."""
NAV_COMMANDS = frozenset((
    mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_NAV_LAND,
    mavlink.MAV_CMD_NAV_LOITER_TIME, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH))
"""Mission items that move the vehicle (a global frame)."""
DO_COMMANDS = frozenset((mavlink.MAV_CMD_DO_CHANGE_SPEED, mavlink.MAV_CMD_DO_JUMP,
                         mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_CMD_DO_SET_ACTUATOR))
"""Mission items that act at once (any frame; x and y unused, as PX4 leaves them)."""
WAIT_COMMANDS = frozenset((mavlink.MAV_CMD_NAV_DELAY,))
"""Mission items that hold where the vehicle is for param1 seconds (any frame, no position:
PX4's MissionBlock::item_contains_position is false for NAV_CMD_DELAY)."""
FENCE_COMMANDS = frozenset((
    mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
    mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
    mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT))
"""Geofence items."""
POLYGON_VERTICES = (mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                    mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)
"""The fence commands whose param1 is the vertex count of their polygon."""
RALLY_COMMANDS = frozenset((mavlink.MAV_CMD_NAV_RALLY_POINT,))
"""Rally items."""


@dataclass(frozen=True)
class Item:
    """One plan item as MISSION_ITEM_INT carries it."""

    frame: int
    """MAV_FRAME of x, y, z."""
    command: int
    """MAV_CMD."""
    params: tuple[float, float, float, float]
    """param1..param4."""
    x: int
    """Latitude in 1e-7 deg (global frames), else x * 1e4 (``codec.mission_xy_int``)."""
    y: int
    """Longitude in 1e-7 deg (global frames), else y * 1e4."""
    z: float
    """Altitude (m) in the frame."""
    autocontinue: bool = True
    """Go on to the next item when this one is done."""

    @property
    def lat_lon_deg(self) -> tuple[float, float]:
        """Latitude and longitude in degrees; NaN when unset (0, 0)."""
        if self.x == 0 and self.y == 0:
            return math.nan, math.nan
        return codec.degrees_from_e7(self.x), codec.degrees_from_e7(self.y)


def item_from_message(msg) -> Item:
    """MISSION_ITEM_INT or MISSION_ITEM -> Item (MISSION_ITEM's degrees scaled to 1e-7)."""
    x, y = msg.x, msg.y
    if msg.get_type() == "MISSION_ITEM":
        x, y = codec.mission_xy_int(msg.x, msg.y, msg.frame in GLOBAL_FRAMES)
    return Item(msg.frame, msg.command, (msg.param1, msg.param2, msg.param3, msg.param4),
                int(x), int(y), float(msg.z), bool(msg.autocontinue))


def vertex_count(param1: float) -> int | None:
    """A polygon vertex's param1 as PX4 reads it, rounded to the nearest integer
    (``(uint16_t)(param1 + 0.5f)``); None when it is no count of 3 to MAX_ITEMS[FENCE]."""
    if not math.isfinite(param1):
        return None
    count = math.floor(param1 + 0.5)
    return count if 3 <= count <= MAX_ITEMS[FENCE] else None


def open_polygon(items: tuple[Item, ...]) -> Item | None:
    """The first vertex of the polygon the (stored) fence items end inside; None when they end
    between areas."""
    first, have = None, 0
    for item in items:
        if item.command in POLYGON_VERTICES:
            if first is None:
                first, have = item, 0
            have += 1
            if have == int(first.params[0]):
                first = None
    return first


def stored_item(item: Item, mission_type: int) -> Item:
    """The item as the vehicle keeps it: a fence item as PX4 stores a fence point (param1 the
    rounded vertex count, or the circle's radius, or 0 for a return point; the other params 0,
    autocontinue off), any other item unchanged."""
    if mission_type != FENCE:
        return item
    if item.command in POLYGON_VERTICES:
        param1 = float(vertex_count(item.params[0]))
    elif item.command == mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT:
        param1 = 0.0
    else:
        param1 = float(item.params[0])
    return Item(item.frame, item.command, (param1, 0.0, 0.0, 0.0), item.x, item.y, item.z, False)


def check_item(item: Item, mission_type: int, previous: tuple[Item, ...] = ()) -> int:
    """MAV_MISSION_ACCEPTED, or the MAV_MISSION_RESULT that refuses this item after the
    ``previous`` (stored) items of its upload."""
    allowed = {MISSION: NAV_COMMANDS | DO_COMMANDS | WAIT_COMMANDS, FENCE: FENCE_COMMANDS,
               RALLY: RALLY_COMMANDS}[mission_type]
    if item.command not in allowed:
        return mavlink.MAV_MISSION_UNSUPPORTED
    slot = unsupported_slot(item.command, (*item.params, item.x, item.y, item.z))
    if slot:
        return mavlink.MAV_MISSION_INVALID_PARAM1 + slot - 1
    if item.command == mavlink.MAV_CMD_DO_JUMP:
        target, repeats = item.params[0], item.params[1]
        if not (math.isfinite(target) and target >= 0 and target == int(target)):
            return mavlink.MAV_MISSION_INVALID_PARAM1
        if not (math.isfinite(repeats) and repeats >= -1 and repeats == int(repeats)):
            return mavlink.MAV_MISSION_INVALID_PARAM2
    if item.command in DO_COMMANDS | WAIT_COMMANDS or (
            item.command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH):
        return mavlink.MAV_MISSION_ACCEPTED  # no position: any frame
    if item.frame not in GLOBAL_FRAMES:
        return mavlink.MAV_MISSION_UNSUPPORTED_FRAME
    if not (abs(item.x) <= 900_000_000 and abs(item.y) <= 1_800_000_000):
        return mavlink.MAV_MISSION_INVALID_PARAM5_X
    if not math.isfinite(item.z) and mission_type == MISSION:
        return mavlink.MAV_MISSION_INVALID_PARAM7
    if mission_type == FENCE:
        return _check_fence_item(item, previous)
    return mavlink.MAV_MISSION_ACCEPTED


def _check_fence_item(item: Item, previous: tuple[Item, ...]) -> int:
    """The fence grammar of the module docstring. A circle's radius may be 0 (PX4 accepts it,
    and MAVSDK's geofence example uploads one when it wants no circle), not negative or
    non-finite (PX4 takes any, and squares it)."""
    first = open_polygon(previous)
    if item.command in POLYGON_VERTICES:
        count = vertex_count(item.params[0])
        if count is None:
            return mavlink.MAV_MISSION_INVALID_PARAM1
        if first is not None and item.command != first.command:
            return mavlink.MAV_MISSION_INVALID
        if first is not None and count != int(first.params[0]):
            return mavlink.MAV_MISSION_INVALID_PARAM1
        return mavlink.MAV_MISSION_ACCEPTED
    if first is not None:
        return mavlink.MAV_MISSION_INVALID  # a circle or return point inside a polygon
    if item.command != mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT:
        if not (math.isfinite(item.params[0]) and item.params[0] >= 0):
            return mavlink.MAV_MISSION_INVALID_PARAM1
    return mavlink.MAV_MISSION_ACCEPTED


def check_plan(mission_type: int, items: tuple[Item, ...]) -> int:
    """A complete upload (stored items) judged as a whole: a fence may not end inside a
    polygon."""
    if mission_type == FENCE and open_polygon(items) is not None:
        return mavlink.MAV_MISSION_INVALID
    return mavlink.MAV_MISSION_ACCEPTED


@dataclass
class Plans:
    """The three plans of the vehicle."""

    items: dict[int, tuple[Item, ...]] = field(
        default_factory=lambda: {MISSION: (), FENCE: (), RALLY: ()})
    """Items by MAV_MISSION_TYPE."""


class PlanChange(NamedTuple):
    """A plan replaced by a completed upload, or cleared."""

    kind: int
    """MAV_MISSION_TYPE: mission, fence or rally."""
    items: tuple[Item, ...]
    """The new plan (empty: cleared)."""


class CurrentItem(NamedTuple):
    """MISSION_SET_CURRENT: the mission item to fly next."""

    seq: int
    """Its index."""


@dataclass
class _Upload:
    """An upload in progress."""

    mission_type: int
    count: int
    peer: tuple[int, int]
    """System and component id of the uploader."""
    items: list[Item] = field(default_factory=list)
    last_progress_s: float = field(default_factory=lambda: time.monotonic())
    last_request_s: float = field(default_factory=lambda: time.monotonic())


class MissionService:
    """The vehicle's side of the mission protocol on its links.

    Each item is judged as it arrives (``check_item``), a complete upload as a whole
    (``check_plan``); ``publish`` takes the ``PlanChange`` of a plan replaced or cleared and
    the ``CurrentItem`` of a MISSION_SET_CURRENT; ``current_item()`` is the mission item the
    vehicle flies next.
    """

    def __init__(self, publish: Callable[[PlanChange | CurrentItem], None],
                 current_item: Callable[[], int]) -> None:
        self.plans = Plans()
        """The plans as the last complete uploads left them."""
        self.publish = publish
        self.current_item = current_item
        self._uploads: dict[object, _Upload] = {}

    def handler(self, kind: str):
        """The method for a received mission message type, or None."""
        return {"MISSION_COUNT": self.on_count, "MISSION_ITEM_INT": self.on_item,
                "MISSION_ITEM": self.on_item, "MISSION_REQUEST_LIST": self.on_request_list,
                "MISSION_REQUEST_INT": self.on_request, "MISSION_REQUEST": self.on_request,
                "MISSION_CLEAR_ALL": self.on_clear_all,
                "MISSION_SET_CURRENT": self.on_set_current,
                "MISSION_ACK": self.on_ack}.get(kind)

    # ---- upload ------------------------------------------------------------------------------

    def on_count(self, link, msg) -> None:
        """MISSION_COUNT starts an upload (count 0 clears the plan)."""
        kind = msg.mission_type
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind not in self.plans.items:
            self._ack(link, peer, kind, mavlink.MAV_MISSION_UNSUPPORTED)
            return
        if msg.count > MAX_ITEMS[kind]:
            self._ack(link, peer, kind, mavlink.MAV_MISSION_NO_SPACE)
            return
        if msg.count == 0:
            self._replace(kind, ())
            self._ack(link, peer, kind, mavlink.MAV_MISSION_ACCEPTED)
            return
        self._uploads[link] = _Upload(kind, msg.count, peer)
        self._request(link, self._uploads[link])

    def on_item(self, link, msg) -> None:
        """MISSION_ITEM_INT (or MISSION_ITEM) of an upload: keep it, ask for the next one."""
        upload = self._uploads.get(link)
        if upload is None or msg.mission_type != upload.mission_type:
            return
        if msg.seq != len(upload.items):
            self._request(link, upload)  # a duplicate or a gap: ask again for the one we need
            return
        item = item_from_message(msg)
        result = check_item(item, upload.mission_type, tuple(upload.items))
        if result != mavlink.MAV_MISSION_ACCEPTED:
            self._refuse(link, upload, result, f"item {msg.seq}")
            return
        upload.items.append(stored_item(item, upload.mission_type))
        upload.last_progress_s = time.monotonic()
        if len(upload.items) < upload.count:
            self._request(link, upload)
            return
        result = check_plan(upload.mission_type, tuple(upload.items))
        if result != mavlink.MAV_MISSION_ACCEPTED:
            self._refuse(link, upload, result, "the plan")
            return
        del self._uploads[link]
        self._replace(upload.mission_type, tuple(upload.items))
        self._ack(link, upload.peer, upload.mission_type, result)

    def _refuse(self, link, upload: _Upload, result: int, what: str) -> None:
        """End the upload with the result that refuses it (logged); the active plan stays."""
        del self._uploads[link]
        log.warning("Upload of a %s plan refused at %s: %s",
                    mavlink.enums["MAV_MISSION_TYPE"][upload.mission_type].name, what,
                    mavlink.enums["MAV_MISSION_RESULT"][result].name)
        self._ack(link, upload.peer, upload.mission_type, result)

    def poll(self) -> None:
        """Resend a request that went unanswered; abandon a stalled upload."""
        now = time.monotonic()
        for link, upload in list(self._uploads.items()):
            if now - upload.last_progress_s > TRANSFER_TIMEOUT_S:
                del self._uploads[link]
                self._ack(link, upload.peer, upload.mission_type,
                          mavlink.MAV_MISSION_OPERATION_CANCELLED)
            elif now - upload.last_request_s > REQUEST_RESEND_S:
                self._request(link, upload)

    def _request(self, link, upload: _Upload) -> None:
        upload.last_request_s = time.monotonic()
        link.send(mavlink.MAVLink_mission_request_int_message(
            *upload.peer, len(upload.items), upload.mission_type))

    def _replace(self, kind: int, items: tuple[Item, ...]) -> None:
        self.plans.items[kind] = items
        self.publish(PlanChange(kind, items))

    # ---- download, clear, current ------------------------------------------------------------

    def on_request_list(self, link, msg) -> None:
        """MISSION_REQUEST_LIST -> MISSION_COUNT."""
        kind = msg.mission_type
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind not in self.plans.items:
            self._ack(link, peer, kind, mavlink.MAV_MISSION_UNSUPPORTED)
            return
        link.send(mavlink.MAVLink_mission_count_message(*peer, len(self.plans.items[kind]),
                                                        kind))

    def on_request(self, link, msg) -> None:
        """MISSION_REQUEST_INT -> MISSION_ITEM_INT (MISSION_REQUEST -> MISSION_ITEM)."""
        kind = msg.mission_type
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        items = self.plans.items.get(kind)
        if items is None or not 0 <= msg.seq < len(items):
            self._ack(link, peer, kind, mavlink.MAV_MISSION_INVALID_SEQUENCE)
            return
        item = items[msg.seq]
        current = int(kind == MISSION and msg.seq == self.current_item())
        if msg.get_type() == "MISSION_REQUEST":
            x, y = codec.mission_xy_float(item.x, item.y, item.frame in GLOBAL_FRAMES)
            link.send(mavlink.MAVLink_mission_item_message(
                *peer, msg.seq, item.frame, item.command, current, int(item.autocontinue),
                *item.params, x, y, item.z, kind))
        else:
            link.send(mavlink.MAVLink_mission_item_int_message(
                *peer, msg.seq, item.frame, item.command, current, int(item.autocontinue),
                *item.params, item.x, item.y, item.z, kind))

    def on_ack(self, link, msg) -> None:
        """The client's MISSION_ACK closes a download; nothing to do."""

    def on_clear_all(self, link, msg) -> None:
        """MISSION_CLEAR_ALL of one type (or all) -> MISSION_ACK."""
        kind = msg.mission_type
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        kinds = tuple(self.plans.items) if kind == mavlink.MAV_MISSION_TYPE_ALL else (kind,)
        if any(k not in self.plans.items for k in kinds):
            self._ack(link, peer, kind, mavlink.MAV_MISSION_UNSUPPORTED)
            return
        for k in kinds:
            self._replace(k, ())
        self._ack(link, peer, kind, mavlink.MAV_MISSION_ACCEPTED)

    def on_set_current(self, link, msg) -> None:
        """MISSION_SET_CURRENT: the next mission item (answered by MISSION_CURRENT)."""
        self.publish(CurrentItem(msg.seq))

    def _ack(self, link, peer: tuple[int, int], kind: int, result: int) -> None:
        link.send(mavlink.MAVLink_mission_ack_message(*peer, result, kind))
