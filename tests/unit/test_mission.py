"""The mission protocol's vehicle side, message by message, against a recording link; a fence
upload checked as PX4 checks it (its test/mavsdk_tests/test_fence_upload.py cases); the fence
geometry and which areas PX4's navigator keeps; PROTOCOL_VERSION's framing."""

from __future__ import annotations

import math
import os

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from flightstack.autopilot import fence, mission  # noqa: E402
from flightstack.autopilot.mission import (  # noqa: E402
    FENCE,
    MISSION,
    CurrentItem,
    Item,
    MissionService,
    PlanChange,
)
from flightstack.core import codec, messages  # noqa: E402

ORIGIN = (47.397742, 8.545594, 488.0)


class RecordingLink:
    """Keeps what the service sends (the link interface it uses: send)."""

    def __init__(self) -> None:
        self.sent: list = []

    def send(self, msg) -> None:
        self.sent.append(msg)

    def last(self, kind: str):
        matches = [m for m in self.sent if m.get_type() == kind]
        return matches[-1] if matches else None


def from_client(msg):
    """A message as received from the client 255/190 (pymavlink sets the ids when packing)."""
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    return mav.parse_char(msg.pack(mav))


def waypoint(seq: int, n: float, e: float, alt: float, kind: int = MISSION,
             command: int = mavlink.MAV_CMD_NAV_WAYPOINT, param1: float = 0.0):
    lat, lon, _ = codec.geodetic_from_ned((n, e, 0.0), *ORIGIN)
    return from_client(mavlink.MAVLink_mission_item_int_message(
        1, 1, seq, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command, 0, 1, param1, 0.0, 0.0,
        math.nan, codec.degrees_e7(lat), codec.degrees_e7(lon), alt, kind))


@pytest.fixture
def service():
    published = []
    svc = MissionService(published.append, lambda: 0)
    svc.published = published
    return svc


def upload(svc, link, items, kind=MISSION):
    svc.on_count(link, from_client(mavlink.MAVLink_mission_count_message(1, 1, len(items),
                                                                         kind)))
    for item in items:
        svc.on_item(link, item)


def test_upload_requests_each_item_in_turn_and_acks_at_the_end(service):
    link = RecordingLink()
    items = [waypoint(i, 10.0 * i, 0.0, 5.0) for i in range(3)]
    upload(service, link, items)
    requests = [m.seq for m in link.sent if m.get_type() == "MISSION_REQUEST_INT"]
    assert requests == [0, 1, 2]
    assert all(m.target_system == 255 and m.target_component == 190 for m in link.sent)
    ack = link.last("MISSION_ACK")
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED and ack.mission_type == MISSION
    assert len(service.plans.items[MISSION]) == 3
    assert service.published == [PlanChange(MISSION, service.plans.items[MISSION])]


def test_download_returns_exactly_what_was_uploaded(service):
    link = RecordingLink()
    items = [waypoint(i, 3.0 * i, -2.0 * i, 4.0 + i) for i in range(4)]
    upload(service, link, items)
    service.on_request_list(link, from_client(mavlink.MAVLink_mission_request_list_message(
        1, 1, MISSION)))
    assert link.last("MISSION_COUNT").count == 4
    for i, sent in enumerate(items):
        service.on_request(link, from_client(mavlink.MAVLink_mission_request_int_message(
            1, 1, i, MISSION)))
        got = link.last("MISSION_ITEM_INT")
        assert (got.seq, got.x, got.y, got.z, got.command, got.frame) == (
            i, sent.x, sent.y, sent.z, sent.command, sent.frame)
        assert got.current == (1 if i == 0 else 0)


def test_set_current_is_published_and_a_download_marks_the_vehicles_current_item(service):
    link = RecordingLink()
    upload(service, link, [waypoint(i, 2.0 * i, 0.0, 3.0) for i in range(3)])
    service.on_set_current(link, from_client(mavlink.MAVLink_mission_set_current_message(
        1, 1, 2)))
    assert service.published[-1] == CurrentItem(2) and not link.last("MISSION_CURRENT")
    service.current_item = lambda: 2  # the vehicle's status says item 2 is next
    for seq in range(3):
        service.on_request(link, from_client(mavlink.MAVLink_mission_request_int_message(
            1, 1, seq, MISSION)))
        assert link.last("MISSION_ITEM_INT").current == (seq == 2)


def test_out_of_order_item_is_asked_for_again_and_bad_items_abort(service):
    link = RecordingLink()
    service.on_count(link, from_client(mavlink.MAVLink_mission_count_message(1, 1, 2, MISSION)))
    service.on_item(link, waypoint(1, 5.0, 0.0, 5.0))  # seq 1 before 0
    assert link.last("MISSION_REQUEST_INT").seq == 0
    bad = from_client(mavlink.MAVLink_mission_item_int_message(
        1, 1, 0, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_NAV_GUIDED_ENABLE, 0, 1,
        0, 0, 0, 0, 0, 0, 5.0, MISSION))
    service.on_item(link, bad)
    assert link.last("MISSION_ACK").type == mavlink.MAV_MISSION_UNSUPPORTED
    assert service.plans.items[MISSION] == ()  # the old (empty) plan stays


def test_stalled_upload_is_re_requested_then_cancelled(service, monkeypatch):
    link = RecordingLink()
    clock = [100.0]
    monkeypatch.setattr(mission.time, "monotonic", lambda: clock[0])
    service.on_count(link, from_client(mavlink.MAVLink_mission_count_message(1, 1, 2, MISSION)))
    clock[0] += mission.REQUEST_RESEND_S + 0.01
    service.poll()
    assert [m.seq for m in link.sent if m.get_type() == "MISSION_REQUEST_INT"] == [0, 0]
    clock[0] += mission.TRANSFER_TIMEOUT_S
    service.poll()
    assert link.last("MISSION_ACK").type == mavlink.MAV_MISSION_OPERATION_CANCELLED


def test_count_zero_and_clear_all_empty_the_plan(service):
    link = RecordingLink()
    upload(service, link, [waypoint(0, 1.0, 1.0, 3.0)])
    service.on_clear_all(link, from_client(mavlink.MAVLink_mission_clear_all_message(
        1, 1, mavlink.MAV_MISSION_TYPE_ALL)))
    assert all(items == () for items in service.plans.items.values())
    assert link.last("MISSION_ACK").type == mavlink.MAV_MISSION_ACCEPTED
    service.on_count(link, from_client(mavlink.MAVLink_mission_count_message(1, 1, 0, FENCE)))
    assert link.last("MISSION_ACK").mission_type == FENCE


def test_request_beyond_the_plan_is_an_invalid_sequence(service):
    link = RecordingLink()
    service.on_request(link, from_client(mavlink.MAVLink_mission_request_int_message(
        1, 1, 3, MISSION)))
    assert link.last("MISSION_ACK").type == mavlink.MAV_MISSION_INVALID_SEQUENCE


def fence_items(vertices_ne, command=mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION):
    out = []
    for n, e in vertices_ne:
        lat, lon, _ = codec.geodetic_from_ned((n, e, 0.0), *ORIGIN)
        out.append(Item(mavlink.MAV_FRAME_GLOBAL_INT, command, (len(vertices_ne), 0, 0, 0),
                        codec.degrees_e7(lat), codec.degrees_e7(lon), 0.0))
    return tuple(out)


def test_fence_polygon_inclusion_and_circle_exclusion():
    square = fence_items([(10, -10), (10, 10), (-10, 10), (-10, -10)])
    lat, lon, _ = codec.geodetic_from_ned((5.0, 5.0, 0.0), *ORIGIN)
    circle = Item(mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
                  (2.0, 0, 0, 0), codec.degrees_e7(lat), codec.degrees_e7(lon), 0.0)
    areas = fence.areas_from_items(square + (circle,), ORIGIN)
    home = np.zeros(3)
    assert fence.breached(areas, (0.0, 0.0, -5.0), home, 0, 0) == ""
    assert fence.breached(areas, (9.9, -9.9, -5.0), home, 0, 0) == ""
    assert "inclusion" in fence.breached(areas, (10.2, 0.0, -5.0), home, 0, 0)
    assert "exclusion" in fence.breached(areas, (5.5, 4.5, -5.0), home, 0, 0)
    assert "HOR" in fence.breached((), (30.0, 0.0, -5.0), home, 25.0, 0)
    assert "VER" in fence.breached((), (0.0, 0.0, -31.0), home, 0, 30.0)


def test_a_leg_breaches_the_fence_where_a_point_of_it_would():
    """PX4's emergency-geofence case: a 20 m exclusion square across the line north of home,
    inside an inclusion square; a leg across the exclusion breaches although both its ends are
    allowed, one short of it does not; a leg out of the inclusion, or across its boundary of a
    concave polygon, breaches; a leg passing an exclusion circle closer than its radius does."""
    inclusion = fence_items([(80, -80), (80, 80), (-80, 80), (-80, -80)])
    exclusion = fence_items([(40, -10), (40, 10), (20, 10), (20, -10)],
                            mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)
    areas = fence.areas_from_items(inclusion + exclusion, ORIGIN)
    assert fence.leg_breached(areas, (0, 0), (50, 0)) == "crosses an exclusion fence"
    assert fence.leg_breached(areas, (0, 0), (15, 0)) == ""
    assert fence.leg_breached(areas, (15, -20), (45, -20)) == ""  # beside it
    assert fence.leg_breached(areas, (0, 0), (100, 0)) == "leaves an inclusion fence"
    concave = fence.areas_from_items(fence_items(
        [(50, -50), (50, 50), (-50, 50), (-50, 10), (40, 0), (-50, -10), (-50, -50)]), ORIGIN)
    assert fence.breached(concave, (-40, -30, 0), np.zeros(3), 0, 0) == ""
    assert fence.breached(concave, (-40, 30, 0), np.zeros(3), 0, 0) == ""
    assert fence.leg_breached(concave, (-40, -30), (-40, 30)) == "leaves an inclusion fence"
    lat, lon, _ = codec.geodetic_from_ned((30.0, 0.0, 0.0), *ORIGIN)
    circle = fence.areas_from_items((Item(
        mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
        (5.0, 0, 0, 0), codec.degrees_e7(lat), codec.degrees_e7(lon), 0.0),), ORIGIN)
    assert fence.leg_breached(circle, (0, 4), (60, 4)) == "crosses an exclusion fence"
    assert fence.leg_breached(circle, (0, 6), (60, 6)) == ""


def test_fence_polygon_cut_short_is_refused():
    square = fence_items([(10, -10), (10, 10), (-10, 10), (-10, -10)])
    with pytest.raises(ValueError, match="fewer vertices"):
        fence.areas_from_items(square[:3], ORIGIN)


def test_protocol_version_frames_as_mavlink_300():
    frame = messages.build("PROTOCOL_VERSION", messages.record()).frame(7, 1, 1)
    assert frame[0] == 0xFD and frame[7:10] == (300).to_bytes(3, "little")
    payload = frame[10:-2] + bytes(22 - len(frame[10:-2]))
    assert payload[:6] == (200).to_bytes(2, "little") + (100).to_bytes(2, "little") + \
        (200).to_bytes(2, "little")


def fence_vertex(seq: int, n: float, e: float, count: float,
                 command=mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION):
    lat, lon, _ = codec.geodetic_from_ned((n, e, 0.0), *ORIGIN)
    return from_client(mavlink.MAVLink_mission_item_int_message(
        1, 1, seq, mavlink.MAV_FRAME_GLOBAL_INT, command, 0, 0, count, 0.0, 0.0, 0.0,
        codec.degrees_e7(lat), codec.degrees_e7(lon), 0.0, FENCE))


def fence_circle(seq: int, n: float, e: float, radius_m: float,
                 command=mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION):
    return fence_vertex(seq, n, e, radius_m, command)


def triangle(count: float = 3.0, **changes):
    """PX4's test_fence_upload.py triangle about home; ``changes`` = {index: message}."""
    vertices = [fence_vertex(i, 3000.0 * math.cos(a), 3000.0 * math.sin(a), count)
                for i, a in enumerate((0.0, 2.0 * math.pi / 3.0, 4.0 * math.pi / 3.0))]
    for index, msg in changes.items():
        vertices[int(index)] = msg
    return vertices


def test_fence_upload_keeps_rounded_vertex_counts_as_px4_stores_them(service):
    link = RecordingLink()
    for count in (3.0, 2.5, 3.4):
        upload(service, link, triangle(count), FENCE)
        assert link.last("MISSION_ACK").type == mavlink.MAV_MISSION_ACCEPTED, count
        stored = service.plans.items[FENCE]
        assert [item.params for item in stored] == [(3.0, 0.0, 0.0, 0.0)] * 3, count
        assert not any(item.autocontinue for item in stored)


@pytest.mark.parametrize(("label", "items", "result"), [
    ("vertex of the other command", lambda: triangle(**{"1": fence_vertex(
        1, 0.0, 3000.0, 3.0, mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)}),
     mavlink.MAV_MISSION_INVALID),
    ("vertex of another count", lambda: triangle(**{"1": fence_vertex(1, 0.0, 3000.0, 4.0)}),
     mavlink.MAV_MISSION_INVALID_PARAM1),
    ("circle inside a polygon", lambda: triangle(**{"1": fence_circle(1, 500.0, -500.0, 50.0)}),
     mavlink.MAV_MISSION_INVALID),
    ("polygon cut short", lambda: triangle(4.0), mavlink.MAV_MISSION_INVALID),
    *[(f"vertex count {c}", lambda c=c: triangle(c), mavlink.MAV_MISSION_INVALID_PARAM1)
      for c in (math.nan, math.inf, -math.inf, -1.0, 2.0, 2.49, 64.5, 65536.0)],
    ("negative radius", lambda: [fence_circle(0, 0.0, 0.0, -1.0)],
     mavlink.MAV_MISSION_INVALID_PARAM1),
    ("NaN radius", lambda: [fence_circle(0, 0.0, 0.0, math.nan)],
     mavlink.MAV_MISSION_INVALID_PARAM1),
    ("waypoint in a fence", lambda: [waypoint(0, 1.0, 1.0, 5.0, FENCE)],
     mavlink.MAV_MISSION_UNSUPPORTED),
])
def test_refused_fence_upload_leaves_the_active_fence(service, label, items, result):
    link = RecordingLink()
    upload(service, link, triangle(), FENCE)
    active = service.plans.items[FENCE]
    upload(service, link, items(), FENCE)
    assert link.last("MISSION_ACK").type == result, label
    assert service.plans.items[FENCE] == active, label
    assert service.published == [PlanChange(FENCE, active)], label
    upload(service, link, triangle(), FENCE)  # the next upload starts afresh
    assert link.last("MISSION_ACK").type == mavlink.MAV_MISSION_ACCEPTED, label


def test_fence_storage_is_px4s(service):
    link = RecordingLink()
    service.on_count(link, from_client(mavlink.MAVLink_mission_count_message(
        1, 1, mission.MAX_ITEMS[FENCE] + 1, FENCE)))
    assert link.last("MISSION_ACK").type == mavlink.MAV_MISSION_NO_SPACE
    polygon = [fence_vertex(i, 100.0 * math.cos(2 * math.pi * i / 64),
                            100.0 * math.sin(2 * math.pi * i / 64), 64.0) for i in range(64)]
    upload(service, link, polygon, FENCE)
    assert link.last("MISSION_ACK").type == mavlink.MAV_MISSION_ACCEPTED
    assert len(service.plans.items[FENCE]) == 64


def test_return_point_and_radius_0_circle_are_kept(service):
    link = RecordingLink()
    items = [*triangle(),
             fence_circle(3, 0.0, 0.0, 0.0, mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION),
             fence_vertex(4, 10.0, 10.0, 7.0, mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT)]
    upload(service, link, items, FENCE)
    assert link.last("MISSION_ACK").type == mavlink.MAV_MISSION_ACCEPTED
    stored = service.plans.items[FENCE]
    assert [item.command for item in stored][3:] == [
        mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT]
    assert stored[3].params[0] == 0.0 and stored[4].params[0] == 0.0


def circle_item(n: float, e: float, radius_m: float, inclusion: bool) -> Item:
    lat, lon, _ = codec.geodetic_from_ned((n, e, 0.0), *ORIGIN)
    command = (mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION if inclusion
               else mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION)
    return Item(mavlink.MAV_FRAME_GLOBAL_INT, command, (radius_m, 0, 0, 0),
                codec.degrees_e7(lat), codec.degrees_e7(lon), 0.0)


def test_areas_that_do_not_allow_home_or_the_flying_vehicle_are_dropped():
    square = fence_items([(10, -10), (10, 10), (-10, 10), (-10, -10)])
    null_island = Item(mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                       (0.0, 0, 0, 0), 0, 0, 0.0)  # MAVSDK's geofence example's "no circle"
    home_circle_0 = circle_item(0.0, 0.0, 0.0, True)  # radius 0 holds no point, home neither
    far = circle_item(0.0, 30.0, 5.0, True)
    near_exclusion = circle_item(8.0, 0.0, 3.0, False)
    areas = fence.areas_from_items(square + (null_island, home_circle_0, far, near_exclusion),
                                   ORIGIN)
    home = np.zeros(3)
    kept, dropped = fence.usable(areas, home)
    assert kept == (areas[0], areas[4])
    assert dropped == (fence.HOME_OUTSIDE,) * 3
    kept, dropped = fence.usable(areas, home, np.array([8.0, 1.0, -5.0]))
    assert kept == (areas[0],) and dropped == (fence.HOME_OUTSIDE,) * 3 + (
        fence.POSITION_OUTSIDE,)
    assert fence.breached(kept, (0.0, 0.0, -5.0), home, 0, 0) == ""


def test_every_inclusion_area_must_contain_the_vehicle():
    """PX4's Geofence::isInsidePolygonOrCircle: each area's check, all of them."""
    areas = fence.areas_from_items((circle_item(0.0, 0.0, 20.0, True),
                                    circle_item(0.0, 10.0, 20.0, True)), ORIGIN)
    home = np.zeros(3)
    assert fence.breached(areas, (0.0, 5.0, -5.0), home, 0, 0) == ""
    assert "inclusion" in fence.breached(areas, (0.0, -15.0, -5.0), home, 0, 0)


def test_a_value_in_a_slot_px4_does_not_support_refuses_the_item():
    """As PX4's test_mavlink_param_validation.py: the slot's MAV_MISSION_INVALID_PARAMn for a
    waypoint's pass radius, an RTL's param1, a delay's x and a takeoff's param2; the same
    items with those slots 0 or NaN are accepted, and so is a takeoff's pitch (QGC's -1)."""
    nan, lat, lon = math.nan, 473_977_420, 85_456_060
    position = mavlink.MAV_FRAME_GLOBAL_INT
    cases = [(Item(position, mavlink.MAV_CMD_NAV_WAYPOINT, (0.0, 2.0, 1.0, nan), lat, lon,
                   50.0, True), mavlink.MAV_MISSION_INVALID_PARAM3),
             (Item(position, mavlink.MAV_CMD_NAV_WAYPOINT, (0.0, 2.0, nan, nan), lat, lon,
                   50.0, True), mavlink.MAV_MISSION_ACCEPTED),
             (Item(position, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, (1.0, nan, nan, nan), lat,
                   lon, 50.0, True), mavlink.MAV_MISSION_INVALID_PARAM1),
             (Item(position, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, (nan,) * 4, lat, lon, 50.0,
                   True), mavlink.MAV_MISSION_ACCEPTED),
             (Item(mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_NAV_DELAY, (10.0, nan, nan, nan),
                   42, 0, 0.0, True), mavlink.MAV_MISSION_INVALID_PARAM5_X),
             (Item(mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_NAV_DELAY, (10.0, nan, nan, nan),
                   0, 0, 0.0, True), mavlink.MAV_MISSION_ACCEPTED),
             (Item(position, mavlink.MAV_CMD_NAV_TAKEOFF, (nan, 5.0, nan, nan), lat, lon, 50.0,
                   True), mavlink.MAV_MISSION_INVALID_PARAM2),
             (Item(position, mavlink.MAV_CMD_NAV_TAKEOFF, (-1.0, 0.0, 0.0, nan), lat, lon,
                   50.0, True), mavlink.MAV_MISSION_ACCEPTED)]
    for item, expected in cases:
        assert mission.check_item(item, MISSION) == expected, item
