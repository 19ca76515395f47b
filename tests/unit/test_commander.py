"""The vehicle's modules on their own, without a link: the inbox keeps its order, the
commander arms, switches and fails safe from the records it is given and publishes its
status, and a MAV_CMD runs on a context whose requests a test can stand in for."""

from __future__ import annotations

import math

import numpy as np

from flightstack.autopilot import eventtable, fence
from flightstack.autopilot.commander import CONTINGENCY_BREACH, MOTORS, Commander, VehicleState
from flightstack.autopilot.events import Events
from flightstack.autopilot.mission import FENCE, MISSION, Item
from flightstack.autopilot.navigator import (
    REPOSITION_OUTSIDE_CONT_FENCE,
    REPOSITION_OUTSIDE_FENCE,
    Navigator,
)
from flightstack.autopilot.paramtable import ParameterTable, param_specs
from flightstack.core import codec, modes
from flightstack.core.codec import mavlink
from flightstack.mavlink import commands
from flightstack.mavlink.inbox import ParameterUpdate
from flightstack.sim.simulation import DEFAULT_HOME

HOVER_X = np.array([2.0, -1.0, -1.5, 0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0])
"""Level at 1.5 m, at rest, facing north."""


def commander() -> Commander:
    params = ParameterTable(param_specs(1, 0))
    events = Events()
    return Commander(params, Navigator(params, DEFAULT_HOME, 4.0, events), events)


def airborne(t_s: float) -> VehicleState:
    return VehicleState(t_s, HOVER_X.copy(), True, False)


def test_a_record_put_while_draining_is_applied_after_those_before_it():
    """The server drains its inbox oldest first; a record put while it drains waits behind
    those already there."""
    from flightstack.server import SitlConfig, SitlServer

    server = SitlServer(SitlConfig(log_dir=None))
    applied = []

    def apply(record: ParameterUpdate) -> bool:
        applied.append(record.name)
        if record.name == "first":
            server.inbox.put(ParameterUpdate("third"))
        return False

    server._apply = {ParameterUpdate: apply}
    server.inbox.put(ParameterUpdate("first"))
    server.inbox.put(ParameterUpdate("second"))
    server.drain()
    assert applied == ["first", "second", "third"]
    assert server.inbox.records == []


def test_offboard_needs_a_signal_and_loses_it_to_land():
    c = commander()
    assert c.request_mode(modes.OFFBOARD, airborne(0.0)) == (
        "Switching to OFFBOARD denied: no offboard signal")
    assert c.offboard_signal(0.0, MOTORS)  # a new kind of signal: the status changes
    assert not c.offboard_signal(0.05, MOTORS)
    assert c.request_mode(modes.OFFBOARD, airborne(0.05)) == ""
    assert c.request_arm(True, False, airborne(0.05)) == ""
    status = c.publish()
    assert status.armed and status.mode == modes.OFFBOARD and status.flies_motors
    loss_s = c.params["COM_OF_LOSS_T"]
    assert not c.check_failsafe(0.04 + loss_s, lambda: airborne(0.04 + loss_s))
    assert c.check_failsafe(0.06 + loss_s, lambda: airborne(0.06 + loss_s))
    status = c.publish()
    assert status.mode == modes.LAND and status.landing and not status.flies_motors
    assert (4, "Failsafe: offboard control lost, landing") in c.events.texts


def test_the_published_status_is_a_snapshot():
    """What telemetry and the step read does not change under them: a request changes the
    commander, and the status only when it publishes again."""
    c = commander()
    before = c.publish()
    c.offboard_signal(0.0, MOTORS)
    assert c.request_mode(modes.OFFBOARD, airborne(0.0)) == ""
    assert before.mode == modes.LOITER and c.status is before
    assert c.publish().mode == modes.OFFBOARD


class Requests:
    """Stands in for the commander: records each request it is given."""

    def __init__(self) -> None:
        self.calls: list[tuple] = []

    def __getattr__(self, name):
        def request(*args):
            self.calls.append((name, *args))
            return ""
        return request


def context(requests: Requests, x: np.ndarray) -> commands.CommandContext:
    return commands.CommandContext(VehicleState(3.0, x, True, False), DEFAULT_HOME, np.zeros(3),
                                   requests, lambda *a: "", lambda *a: "", lambda *a: "")


def test_a_command_reads_its_context_and_makes_its_request():
    """DO_REPOSITION 10 m north of the origin at 2 m above home: the request carries the local
    NED target; no server, no link."""
    requests = Requests()
    lat, lon, _ = codec.geodetic_from_ned(np.array([10.0, 0.0, 0.0]), *DEFAULT_HOME)
    p = (1.5, 0.0, 0.0, math.nan, lat, lon, DEFAULT_HOME[2] + 2.0)
    result = commands.execute(context(requests, HOVER_X), mavlink.MAV_CMD_DO_REPOSITION, p,
                              mavlink.MAV_FRAME_GLOBAL)
    assert result == commands.CommandResult(mavlink.MAV_RESULT_ACCEPTED, "", False)
    (name, target, speed, yaw, state), = requests.calls
    assert name == "request_reposition" and (speed, state.t_s) == (1.5, 3.0)
    np.testing.assert_allclose(target, [10.0, 0.0, -2.0], atol=1e-6)
    assert math.isnan(yaw)


def test_unusable_params_and_unknown_commands_make_no_request():
    requests = Requests()
    ctx = context(requests, HOVER_X)
    bad = commands.execute(ctx, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (2.0,) + (0.0,) * 6, 0)
    assert bad.result == mavlink.MAV_RESULT_DENIED and bad.malformed
    unknown = commands.execute(ctx, mavlink.MAV_CMD_DO_SET_SERVO, (0.0,) * 7, 0)
    assert unknown == commands.CommandResult(mavlink.MAV_RESULT_UNSUPPORTED, "", False)
    assert requests.calls == []


def test_a_refused_arming_disarming_or_mode_change_is_temporarily_rejected():
    """PX4's commander answers a transition it denies TEMPORARILY_REJECTED (what PX4's
    geofence and manual-control tests expect of a refused arming); unusable params stay
    DENIED, and the reason goes with the answer."""
    c = commander()
    ctx = commands.CommandContext(airborne(0.0), DEFAULT_HOME, np.zeros(3), c,
                                  lambda *a: "", lambda *a: "", lambda *a: "")
    rejected = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    offboard = (float(modes.MODE_FLAG_CUSTOM), float(modes.MAIN_OFFBOARD), 0.0, 0, 0, 0, 0)
    mode = commands.execute(ctx, mavlink.MAV_CMD_DO_SET_MODE, offboard, 0)
    assert mode == commands.CommandResult(
        rejected, "Switching to OFFBOARD denied: no offboard signal", False)
    assert commands.execute(ctx, mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                            (1.0,) + (0.0,) * 6, 0).result == mavlink.MAV_RESULT_ACCEPTED
    disarm = commands.execute(ctx, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (0.0,) * 7, 0)
    assert disarm == commands.CommandResult(rejected, "Disarming denied: vehicle in the air",
                                            False)
    bad = commands.execute(ctx, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (2.0,) + (0.0,) * 6, 0)
    assert bad.result == mavlink.MAV_RESULT_DENIED and bad.malformed


def test_a_value_in_a_slot_px4_does_not_support_is_denied_first():
    """As PX4's test_mavlink_param_validation.py: an arm with param3 set, an RTL with param1
    set and a NAV_WAYPOINT (no command otherwise) with param3 set are DENIED and request
    nothing; with those slots 0 or NaN the arm is requested and the waypoint UNSUPPORTED."""
    requests = Requests()
    ctx = context(requests, HOVER_X)
    nan = math.nan
    for command, p in ((mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (0.0, 0.0, 1.0, 0, 0, 0, 0)),
                       (mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, (1.0,) + (0.0,) * 6),
                       (mavlink.MAV_CMD_NAV_WAYPOINT, (0.0, 2.0, 1.0, 0, 0, 0, 0))):
        result = commands.execute(ctx, command, p, 0)
        assert result.result == mavlink.MAV_RESULT_DENIED, command
        assert "is not supported" in result.reason, result
    assert requests.calls == []
    arm = commands.execute(ctx, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0, 0.0) + (nan,) * 5,
                           0)
    assert arm.result == mavlink.MAV_RESULT_ACCEPTED and requests.calls
    waypoint = commands.execute(ctx, mavlink.MAV_CMD_NAV_WAYPOINT, (0.0, 2.0, nan, 0, 0, 0, 0),
                                0)
    assert waypoint.result == mavlink.MAV_RESULT_UNSUPPORTED


def test_do_orbit_reads_its_altitude_as_amsl_in_any_frame():
    """MAVSDK's do_orbit sends an AMSL altitude in frame GLOBAL_RELATIVE_ALT; PX4 takes param7
    as AMSL whatever the frame, so the orbit is 10 m above home (not home's AMSL + 10 m)."""
    lat, lon, _ = codec.geodetic_from_ned(np.array([20.0, 5.0, 0.0]), *DEFAULT_HOME)
    p = (10.0, 2.0, 0.0, math.nan, lat, lon, DEFAULT_HOME[2] + 10.0)
    for frame in (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_INT):
        requests = Requests()
        result = commands.execute(context(requests, HOVER_X), mavlink.MAV_CMD_DO_ORBIT, p, frame)
        assert result.result == mavlink.MAV_RESULT_ACCEPTED, result
        (name, centre, radius, speed, down, _state), = requests.calls
        assert (name, radius, speed) == ("request_orbit", 10.0, 2.0)
        np.testing.assert_allclose(centre, (20.0, 5.0), atol=1e-6)
        assert math.isclose(down, -10.0, abs_tol=1e-6), (frame, down)


def _plan_item(command: int, north_m: float, east_m: float, param1: float = 0.0) -> Item:
    """A plan item at a point north and east of the origin (20 m above home)."""
    lat, lon, _ = codec.geodetic_from_ned((north_m, east_m, 0.0), *DEFAULT_HOME)
    return Item(mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command, (param1, 0.0, 0.0, 0.0),
                codec.degrees_e7(lat), codec.degrees_e7(lon), 20.0)


def _square(command: int, north: tuple[float, float], east: tuple[float, float]) -> list[Item]:
    return [_plan_item(command, n, e, 4.0)
            for n, e in ((north[1], east[0]), (north[1], east[1]), (north[0], east[1]),
                         (north[0], east[0]))]


def test_the_fence_refuses_a_mission_across_it_a_goto_into_it_and_arming_outside_it():
    """PX4's emergency-geofence flights, GF_ACTION Hold: a mission whose leg from home crosses
    an exclusion, both its waypoints allowed, cannot be armed in Mission mode; one short of it
    can. A goto into the exclusion is acknowledged and held where the vehicle was, with PX4's
    critical message. Landed outside the fence, the vehicle refuses to arm."""
    c = commander()
    assert c.params.set("GF_ACTION", fence.GF_HOLD) == ""
    ground = VehicleState(0.0, np.zeros(13), False, False)
    ground.x[6] = 1.0
    c.plan_changed(FENCE, tuple(
        _square(mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, (-80, 80), (-80, 80))
        + _square(mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, (20, 40), (-10, 10))),
        ground.x)
    wp = mavlink.MAV_CMD_NAV_WAYPOINT
    c.plan_changed(MISSION, (_plan_item(wp, 0, 0), _plan_item(wp, 50, 0)), ground.x)
    assert c.request_mode(modes.MISSION, ground) == ""
    assert c.request_arm(True, False, ground) == (
        "Arming denied: Geofence violation for waypoint 2: its leg crosses an exclusion fence")
    c.plan_changed(MISSION, (_plan_item(wp, 0, 0), _plan_item(wp, 15, 0)), ground.x)
    assert c.request_mode(modes.MISSION, ground) == ""
    assert c.request_arm(True, False, ground) == ""

    flying = airborne(1.0)
    c.request_mode(modes.LOITER, flying)
    held = c.navigator.setpoint.p_ned_m.copy()
    into = np.array([30.0, 0.0, -20.0])
    assert c.request_reposition(into, math.nan, math.nan, flying) == ""
    assert c.mode == modes.LOITER
    np.testing.assert_array_equal(c.navigator.setpoint.p_ned_m, held)
    assert (mavlink.MAV_SEVERITY_CRITICAL, REPOSITION_OUTSIDE_FENCE) in c.events.texts
    # PX4's geofence flights wait for this event by its name.
    assert (eventtable.said(REPOSITION_OUTSIDE_FENCE).definition.name
            == "navigator_reposition_outside_geofence")

    c.disarm("landed")
    outside = VehicleState(2.0, ground.x.copy(), False, False)
    outside.x[0] = 100.0
    c.navigator.check_fence(outside.x)
    c.request_mode(modes.LOITER, outside)
    assert c.request_arm(True, False, outside) == "Arming denied: Emergency geofence breach"


def test_a_breach_with_gf_action_warning_is_a_failsafe_warning_and_its_event():
    """GF_ACTION Warning: the breach is said, then PX4's "Failsafe warning" (an event of
    flightstack/autopilot/eventtable.py, as PX4's tests observe it), and the mode stays."""
    c = commander()
    assert c.params.set("GF_ACTION", fence.GF_WARNING) == ""
    ground = VehicleState(0.0, np.zeros(13), False, False)
    ground.x[6] = 1.0
    c.plan_changed(FENCE, tuple(_square(mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                                        (-10, 10), (-10, 10))), ground.x)
    assert c.request_arm(True, False, ground) == ""
    flying = airborne(1.0)
    flying.x[0] = 20.0
    mode = c.mode
    assert c.check_failsafe(1.0, lambda: flying)
    texts = [text for _, text in c.events.texts]
    assert texts[-2:] == ["Geofence breached: outside an inclusion fence",
                          "Failsafe warning: Emergency geofence breach"]
    event = eventtable.said(texts[-1])
    assert event.definition.name == "commander_failsafe_geofence_warn"
    assert "Failsafe warning" in event.definition.message and c.mode == mode


def test_the_contingency_geofence_acts_once_within_its_margin_and_refuses_targets_there():
    """PX4's contingency geofence flights: GF_CONT_H_MARGIN 40 m inside an 80 m inclusion
    square. Flying north, the vehicle holds (GF_CONT_ACTION's default) on coming within 40 m of
    the edge, not before; a Go-to back out of the margin is flown from within it without acting
    again; one into the margin is acknowledged and left out, the Hold staying where it was, as
    PX4's navigator_reposition_outside_cont_geofence."""
    c = commander()
    ground = VehicleState(0.0, np.zeros(13), False, False)
    ground.x[6] = 1.0
    c.plan_changed(FENCE, tuple(_square(mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                                        (-80, 80), (-80, 80))), ground.x)
    assert c.params.set("GF_CONT_H_MARGIN", 40.0) == ""
    assert c.params["GF_CONT_ACTION"] == fence.GF_HOLD
    assert c.request_arm(True, False, ground) == ""
    flying = airborne(1.0)
    c.request_mode(modes.RTL, flying)
    flying.x[0] = 39.0
    assert not c.check_failsafe(1.0, lambda: flying) and c.mode == modes.RTL
    flying.x[0] = 41.0
    assert c.check_failsafe(1.1, lambda: flying) and c.mode == modes.LOITER
    assert c.events.texts[-2][1] == CONTINGENCY_BREACH

    home = np.array([0.0, 0.0, -2.0])
    assert c.request_reposition(home, math.nan, math.nan, flying) == ""
    np.testing.assert_array_equal(c.navigator.setpoint.p_ned_m, home)
    assert not c.check_failsafe(1.2, lambda: flying)
    flying.x[0] = 0.0
    assert not c.check_failsafe(1.3, lambda: flying)
    assert c.request_reposition(np.array([70.0, 0.0, -2.0]), math.nan, math.nan, flying) == ""
    np.testing.assert_array_equal(c.navigator.setpoint.p_ned_m, home)
    assert c.events.texts[-1] == (mavlink.MAV_SEVERITY_CRITICAL, REPOSITION_OUTSIDE_CONT_FENCE)
    assert (eventtable.said(REPOSITION_OUTSIDE_CONT_FENCE).definition.name
            == "navigator_reposition_outside_cont_geofence")


def test_the_contingency_margin_of_gf_max_hor_dist_starts_a_return_that_leaves_it():
    """GF_CONT_ACTION Return within GF_CONT_H_MARGIN of GF_MAX_HOR_DIST: the return starts
    inside the margin and is not taken over again on its way out."""
    c = commander()
    for name, value in (("GF_MAX_HOR_DIST", 300.0), ("GF_CONT_H_MARGIN", 150.0),
                        ("GF_CONT_ACTION", fence.GF_RETURN)):
        assert c.params.set(name, value) == ""
    ground = VehicleState(0.0, np.zeros(13), False, False)
    ground.x[6] = 1.0
    assert c.request_arm(True, False, ground) == ""
    flying = airborne(1.0)
    c.request_mode(modes.LOITER, flying)
    flying.x[0] = 149.0
    assert not c.check_failsafe(1.0, lambda: flying)
    flying.x[0] = 151.0
    assert c.check_failsafe(1.1, lambda: flying) and c.mode == modes.RTL
    flying.x[0] = 140.0
    assert not c.check_failsafe(1.2, lambda: flying) and c.mode == modes.RTL
