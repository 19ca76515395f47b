"""What a PX4 SITL user's MAVSDK script does beyond takeoff and land, against the real vehicle
process in the ``empty`` world (issue H; docs/design.md §2).

Each test starts ``python -m flightstack --world empty`` on free loopback ports at 6x real time,
connects MAVSDK-Python's bundled ``mavsdk_server`` to the API link, flies as a user would and
asserts where the vehicle went from its own telemetry (LOCAL_POSITION_NED through MAVSDK's
``position_velocity_ned``), within the tolerances stated at each check.
"""

from __future__ import annotations

import asyncio
import contextlib
import math

import numpy as np
from mavsdk_grpc.action import ActionError, OrbitYawBehavior
from mavsdk_grpc.failure import FailureError, FailureType, FailureUnit
from mavsdk_grpc.follow_me import Config, TargetLocation
from mavsdk_grpc.geofence import FenceType, GeofenceData, Point, Polygon
from mavsdk_grpc.mission import MissionItem, MissionPlan
from mavsdk_grpc.offboard import (
    Attitude,
    PositionNedYaw,
    VelocityBodyYawspeed,
    VelocityNedYaw,
)
from mavsdk_grpc.telemetry import FlightMode

from flightstack.core import codec
from tests.mavsdk_harness import (
    HOME_ALT_M,
    HOME_LAT_DEG,
    HOME_LON_DEG,
    first,
    mavsdk_drone,
    samples_for,
    vehicle_up,
)
from tests.vehicle_process import running_vehicle

SPEED = "6"
"""Real-time factor of the vehicle in these tests (MAVSDK streams setpoints at 20 Hz of wall
time: 3 Hz simulated, within COM_OF_LOSS_T)."""
STICK_SPEED = "4"
"""Real-time factor of the stick test."""
STICK_LOSS_S = "1.5"
"""COM_RC_LOSS_T of the stick test (PX4's 0.5 s is 125 ms of wall time at 4x, which a busy
machine's MAVSDK client has been seen to miss): MANUAL_CONTROL at 20 Hz of wall time stays well
within it, and the loss is still found within a second of wall time."""
FOLLOW_SPEED = "3"
"""Real-time factor of the follow-me test: a target silent for STALE_S (3 s) is lost, which at
SPEED is 0.5 s of wall time, less than a busy machine's client has been seen to leave between
two FOLLOW_TARGETs; at 3x it is 1 s, five of the test's sending intervals."""
HOME = (HOME_LAT_DEG, HOME_LON_DEG, HOME_ALT_M)


def ned(sample) -> np.ndarray:
    """North, east, down (m) of an MAVSDK PositionVelocityNed sample."""
    p = sample.position
    return np.array([p.north_m, p.east_m, p.down_m])


def velocity(sample) -> np.ndarray:
    """North, east, down velocity (m/s) of an MAVSDK PositionVelocityNed sample."""
    v = sample.velocity
    return np.array([v.north_m_s, v.east_m_s, v.down_m_s])


async def reach(drone, target_ned_m, tolerance_m: float, timeout_s: float, what: str):
    """The first position sample within tolerance_m of target_ned_m (else AssertionError)."""
    target = np.asarray(target_ned_m, dtype=float)
    return await first(drone.telemetry.position_velocity_ned(), timeout_s, what,
                       lambda s: np.linalg.norm(ned(s) - target) < tolerance_m)


async def take_off(drone, altitude_m: float) -> None:
    """Arm, take off to altitude_m and wait for HOLD there."""
    tel, action = drone.telemetry, drone.action
    await first(tel.health(), 15.0, "armable", lambda h: h.is_armable)
    await asyncio.wait_for(action.set_takeoff_altitude(altitude_m), 5.0)
    await asyncio.wait_for(action.arm(), 5.0)
    await asyncio.wait_for(action.takeoff(), 5.0)
    await first(tel.position(), 30.0, f"climb to {altitude_m} m",
                lambda p: p.relative_altitude_m > altitude_m - 0.3)
    await first(tel.flight_mode(), 10.0, "HOLD after takeoff", lambda m: m == FlightMode.HOLD)


def fly(tmp_path, session, timeout_s: float = 240.0, *extra: str, speed: str = SPEED) -> None:
    """Run an async MAVSDK session against a fresh vehicle in the empty world."""
    with running_vehicle(tmp_path, "--world", "empty", "--speed", speed, *extra) as vehicle:
        vehicle_up(vehicle)

        async def main():
            async with mavsdk_drone(vehicle, tmp_path / "mavsdk_server.log") as drone:
                await session(drone)

        asyncio.run(asyncio.wait_for(main(), timeout_s))
        assert vehicle.alive()


async def offboard_session(drone) -> None:
    tel, off = drone.telemetry, drone.offboard
    await take_off(drone, 5.0)

    # Position NED with a heading: to (8, -4) at 6 m, facing east.
    await off.set_position_ned(PositionNedYaw(0.0, 0.0, -5.0, 0.0))
    await asyncio.wait_for(off.start(), 5.0)
    await first(tel.flight_mode(), 5.0, "OFFBOARD", lambda m: m == FlightMode.OFFBOARD)
    await off.set_position_ned(PositionNedYaw(8.0, -4.0, -6.0, 90.0))
    await reach(drone, (8.0, -4.0, -6.0), 0.3, 30.0, "offboard position (8, -4, -6)")
    await first(tel.heading(), 10.0, "heading east", lambda h: abs(h.heading_deg - 90.0) < 5.0)

    # Velocity NED: 2 m/s east, holding the heading.
    start = ned(await first(tel.position_velocity_ned(), 5.0, "position"))
    await off.set_velocity_ned(VelocityNedYaw(0.0, 2.0, 0.0, 90.0))
    moving = await first(tel.position_velocity_ned(), 15.0, "2 m/s east",
                         lambda s: abs(velocity(s)[1] - 2.0) < 0.2
                         and abs(velocity(s)[0]) < 0.2)
    assert ned(moving)[1] > start[1], "did not move east"

    # Velocity body: 1.5 m/s forward while facing east is 1.5 m/s east.
    await off.set_velocity_body(VelocityBodyYawspeed(1.5, 0.0, 0.0, 0.0))
    await first(tel.position_velocity_ned(), 15.0, "1.5 m/s forward = east",
                lambda s: abs(velocity(s)[1] - 1.5) < 0.2 and abs(velocity(s)[0]) < 0.2)

    # Position and velocity together: back to (0, 0) at 5 m, facing north.
    await off.set_position_velocity_ned(PositionNedYaw(0.0, 0.0, -5.0, 0.0),
                                        VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
    await reach(drone, (0.0, 0.0, -5.0), 0.3, 40.0, "offboard position+velocity (0, 0, -5)")
    await first(tel.heading(), 10.0, "heading north",
                lambda h: min(h.heading_deg, 360.0 - h.heading_deg) < 5.0)

    # Attitude: 10 degrees of right roll at about hover thrust accelerates east.
    before = await first(tel.position_velocity_ned(), 5.0, "position before the roll")
    await off.set_attitude(Attitude(10.0, 0.0, 0.0, 0.53))
    rolled = await first(tel.position_velocity_ned(), 10.0, "east from a right roll",
                         lambda s: velocity(s)[1] > 1.0)
    assert ned(rolled)[1] > ned(before)[1] + 0.3, "the roll did not move the vehicle east"
    await off.set_position_ned(PositionNedYaw(0.0, 0.0, -5.0, 0.0))
    await reach(drone, (0.0, 0.0, -5.0), 0.5, 40.0, "back at (0, 0, -5) after the roll")

    await asyncio.wait_for(off.stop(), 5.0)
    await first(tel.flight_mode(), 5.0, "HOLD after offboard", lambda m: m == FlightMode.HOLD)


def test_mavsdk_offboard_position_velocity_body_and_attitude(tmp_path):
    """Offboard position NED, velocity NED, velocity body, position+velocity and attitude each
    move the vehicle where they say (positions within 0.3 m, speeds within 0.2 m/s)."""
    fly(tmp_path, offboard_session)


async def goto_orbit_return_session(drone) -> None:
    tel, action = drone.telemetry, drone.action
    await take_off(drone, 5.0)

    lat, lon, alt = codec.geodetic_from_ned((15.0, 10.0, -8.0), *HOME)
    await asyncio.wait_for(action.goto_location(lat, lon, alt, 0.0), 5.0)
    await reach(drone, (15.0, 10.0, -8.0), 0.5, 40.0, "goto (15, 10) at 8 m")

    centre = (15.0, 15.0)
    lat, lon, _ = codec.geodetic_from_ned((*centre, -8.0), *HOME)
    await asyncio.wait_for(action.do_orbit(5.0, 2.0, OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER,
                                           lat, lon, alt), 5.0)
    circling = await samples_for(tel.position_velocity_ned(), 3.0)  # ~18 s simulated
    assert len(circling) > 20
    radii = [math.hypot(s.position.north_m - centre[0], s.position.east_m - centre[1])
             for s in circling[5:]]
    assert all(abs(r - 5.0) < 0.6 for r in radii), f"radius {min(radii):.2f}..{max(radii):.2f}"
    heights = [-s.position.down_m for s in circling[5:]]  # do_orbit's AMSL altitude: 8 m
    assert all(abs(h - 8.0) < 0.5 for h in heights), (min(heights), max(heights))
    angles = np.unwrap([math.atan2(s.position.east_m - centre[1], s.position.north_m - centre[0])
                        for s in circling])
    assert angles[-1] - angles[0] > math.radians(180.0), "orbited less than half a turn"

    await asyncio.wait_for(action.set_return_to_launch_altitude(12.0), 5.0)
    await asyncio.wait_for(action.return_to_launch(), 5.0)
    await first(tel.flight_mode(), 5.0, "RETURN_TO_LAUNCH",
                lambda m: m == FlightMode.RETURN_TO_LAUNCH)
    await first(tel.position(), 20.0, "climb to the return altitude",
                lambda p: p.relative_altitude_m > 11.5)
    await first(tel.in_air(), 60.0, "landed", lambda in_air: not in_air)
    await first(tel.armed(), 15.0, "disarmed after the return", lambda armed: not armed)
    landed = ned(await first(tel.position_velocity_ned(), 5.0, "position after the return"))
    assert math.hypot(landed[0], landed[1]) < 0.5 and landed[2] > -0.2, landed


def test_mavsdk_goto_orbit_and_return_to_launch(tmp_path):
    """goto_location reaches its point (0.5 m); do_orbit circles at its radius (±0.6 m) and
    altitude (±0.5 m) more than half a turn; return_to_launch climbs to the RTL altitude, lands
    at home (0.5 m) and disarms."""
    fly(tmp_path, goto_orbit_return_session)


@contextlib.asynccontextmanager
async def streaming(manual, sticks: list[float]):
    """MANUAL_CONTROL from ``sticks`` (pitch, roll, throttle, yaw; changed in place by the
    session) every 0.05 s of wall time while the block runs."""
    async def stream():
        while True:
            await manual.set_manual_control_input(*sticks)
            await asyncio.sleep(0.05)

    streamer = asyncio.create_task(stream())
    try:
        yield
    finally:
        streamer.cancel()


async def manual_session(drone) -> None:
    tel, manual = drone.telemetry, drone.manual_control
    sticks = [0.0, 0.0, 0.5, 0.0]  # pitch, roll, throttle, yaw: centred
    async with streaming(manual, sticks):
        await take_off(drone, 5.0)
        await asyncio.wait_for(manual.start_position_control(), 5.0)
        await first(tel.flight_mode(), 5.0, "POSCTL", lambda m: m == FlightMode.POSCTL)
        start = ned(await first(tel.position_velocity_ned(), 5.0, "position"))
        sticks[0] = 0.5  # half forward: 5 m/s north (MPC_VEL_MANUAL 10 m/s)
        await first(tel.position_velocity_ned(), 10.0, "north at half stick",
                    lambda s: ned(s)[0] > start[0] + 5.0 and velocity(s)[0] > 3.0)
        sticks[0] = 0.0
        held = await first(tel.position_velocity_ned(), 10.0, "stopped with sticks centred",
                           lambda s: np.linalg.norm(velocity(s)) < 0.2)
        await asyncio.sleep(1.0)
        still = ned(await first(tel.position_velocity_ned(), 5.0, "position held"))
        assert np.linalg.norm(still - ned(held)) < 0.5, (still, ned(held))
        assert abs(still[2] - start[2]) < 0.5, "altitude not held"
        sticks[2] = 0.8  # throttle up: climb
        await first(tel.position(), 10.0, "climb on throttle",
                    lambda p: p.relative_altitude_m > 7.0)
        sticks[2] = 0.5
        await asyncio.wait_for(manual.start_altitude_control(), 5.0)
        await first(tel.flight_mode(), 5.0, "ALTCTL", lambda m: m == FlightMode.ALTCTL)
        level = ned(await first(tel.position_velocity_ned(), 5.0, "position in ALTCTL"))
        sticks[0] = 0.3  # forward stick tilts forward: it accelerates north, altitude held
        tilted = await first(tel.position_velocity_ned(), 10.0, "north in ALTCTL",
                             lambda s: velocity(s)[0] > 2.0)
        assert abs(ned(tilted)[2] - level[2]) < 0.7, (ned(tilted), level)
        sticks[0] = 0.0
    await first(tel.flight_mode(), 10.0, "RTL when the sticks stop",
                lambda m: m == FlightMode.RETURN_TO_LAUNCH)


def test_mavsdk_manual_position_control_and_stick_loss(tmp_path):
    """POSCTL from MANUAL_CONTROL: half stick flies north, centred sticks hold the position
    (0.5 m), throttle climbs; ALTCTL: the forward stick accelerates north with the altitude
    held (0.7 m); losing the sticks starts the return."""
    fly(tmp_path, manual_session, 240.0, "--param", f"COM_RC_LOSS_T={STICK_LOSS_S}",
        speed=STICK_SPEED)


async def ground_sticks_session(drone) -> None:
    tel, manual = drone.telemetry, drone.manual_control
    sticks = [1.0, 1.0, 0.5, 0.0]  # full forward and right, throttle centred
    async with streaming(manual, sticks):
        await first(tel.health(), 15.0, "armable", lambda h: h.is_armable)
        await asyncio.wait_for(manual.start_position_control(), 5.0)
        await first(tel.flight_mode(), 5.0, "POSCTL", lambda m: m == FlightMode.POSCTL)
        await asyncio.wait_for(drone.action.arm(), 5.0)
        angles = await samples_for(tel.attitude_euler(), 1.0)  # 4 s simulated
        assert len(angles) > 10
        tilt = max(max(abs(a.roll_deg), abs(a.pitch_deg)) for a in angles)
        assert tilt < 2.0, f"tilted {tilt:.1f} deg on the ground"
        assert not await first(tel.in_air(), 5.0, "in air", lambda _: True)
        sticks[:] = [0.0, 0.0, 1.0, 0.0]  # full throttle: take off
        await first(tel.position(), 15.0, "take off on the throttle",
                    lambda p: p.relative_altitude_m > 1.5)


def test_mavsdk_position_control_idles_on_the_ground_until_the_throttle_rises(tmp_path):
    """Armed in POSCTL on the ground with full forward and right sticks and the throttle
    centred, the vehicle stays level on the ground (under 2 deg), as PX4's takeoff state
    machine holds it; the throttle above 65 % takes it off."""
    fly(tmp_path, ground_sticks_session, 120.0, speed=STICK_SPEED)


async def motor_failure_session(drone) -> None:
    await take_off(drone, 6.0)
    await asyncio.wait_for(drone.failure.inject(FailureUnit.SYSTEM_MOTOR, FailureType.OFF, 1),
                           5.0)
    await first(drone.telemetry.position(), 15.0, "falls with motor 1 off",
                lambda p: p.relative_altitude_m < 1.0)


def test_mavsdk_motor_failure_injection(tmp_path):
    """With SYS_FAILURE_EN=1 set at boot (``--param``), motor 1 off brings a hovering
    quadrotor down from 6 m to below 1 m."""
    fly(tmp_path, motor_failure_session, 120.0, "--param", "SYS_FAILURE_EN=1")


async def refusals_session(drone) -> None:
    lat, lon, alt = codec.geodetic_from_ned((5.0, 0.0, -5.0), *HOME)
    try:
        await asyncio.wait_for(drone.action.goto_location(lat, lon, alt, 0.0), 5.0)
    except ActionError as exc:
        assert "DENIED" in str(exc).upper() or "REJECTED" in str(exc).upper(), str(exc)
    else:
        raise AssertionError("goto accepted on the ground")
    try:
        await asyncio.wait_for(drone.failure.inject(FailureUnit.SYSTEM_MOTOR, FailureType.OFF, 1),
                               5.0)
    except FailureError as exc:  # MAVSDK's own check of SYS_FAILURE_EN, or the vehicle's
        assert str(exc).startswith(("DISABLED", "DENIED")), str(exc)
    else:
        raise AssertionError("failure injected although SYS_FAILURE_EN is 0")
    position = await first(drone.telemetry.position(), 5.0, "position")
    assert abs(position.relative_altitude_m) < 0.2, "the vehicle moved"


def test_mavsdk_refusals_on_the_ground(tmp_path):
    """goto while landed is refused (not flying), and failure injection while SYS_FAILURE_EN
    is 0, as PX4 refuses both; the vehicle stays on the ground."""
    fly(tmp_path, refusals_session, 60.0)


MISSION_POINTS_NED_M = ((12.0, 0.0, -5.0), (12.0, 12.0, -6.0), (0.0, 12.0, -5.0), (4.0, 4.0, -7.0))
"""The four waypoints of the mission test (local NED)."""


def mission_item(p_ned_m, speed_m_s: float = math.nan) -> MissionItem:
    """A MAVSDK mission waypoint at a local NED point, flown through."""
    lat, lon, _ = codec.geodetic_from_ned(p_ned_m, *HOME)
    nan = math.nan
    return MissionItem(lat, lon, -p_ned_m[2], speed_m_s, True, nan, nan,
                       MissionItem.CameraAction.NONE, nan, nan, 1.0, nan, nan,
                       MissionItem.VehicleAction.NONE)


async def mission_session(drone) -> None:
    tel, mission = drone.telemetry, drone.mission
    items = [mission_item(p, 4.0) for p in MISSION_POINTS_NED_M]
    await asyncio.wait_for(mission.set_return_to_launch_after_mission(True), 5.0)
    await asyncio.wait_for(mission.upload_mission(MissionPlan(items)), 20.0)
    downloaded = await asyncio.wait_for(mission.download_mission(), 20.0)
    assert len(downloaded.mission_items) == 4
    for sent, got in zip(items, downloaded.mission_items, strict=True):
        assert abs(sent.latitude_deg - got.latitude_deg) < 1e-7
        assert abs(sent.longitude_deg - got.longitude_deg) < 1e-7
        assert abs(sent.relative_altitude_m - got.relative_altitude_m) < 1e-3

    await first(tel.health(), 15.0, "armable", lambda h: h.is_armable)
    await asyncio.wait_for(drone.action.arm(), 5.0)
    await asyncio.wait_for(mission.start_mission(), 5.0)
    await first(tel.flight_mode(), 5.0, "MISSION", lambda m: m == FlightMode.MISSION)

    track: list[np.ndarray] = []
    progress: list[tuple[int, int]] = []

    async def record_track():
        async for sample in tel.position_velocity_ned():
            track.append(ned(sample))

    recorder = asyncio.create_task(record_track())
    try:
        async def until_finished():
            async for p in mission.mission_progress():
                progress.append((p.current, p.total))
                if p.current == p.total:
                    return

        await asyncio.wait_for(until_finished(), 60.0)
        assert await mission.is_mission_finished()
        await first(tel.flight_mode(), 10.0, "RTL after the mission",
                    lambda m: m == FlightMode.RETURN_TO_LAUNCH)
        await first(tel.in_air(), 60.0, "landed at home", lambda in_air: not in_air)
    finally:
        recorder.cancel()
    assert [c for c, _ in progress] == sorted(c for c, _ in progress), progress
    assert progress[-1] == (4, 4), progress
    for point in MISSION_POINTS_NED_M:
        closest = min(np.linalg.norm(p - np.array(point)) for p in track)
        assert closest < 1.5, f"passed {closest:.2f} m from waypoint {point}"
    landed = track[-1]
    assert math.hypot(landed[0], landed[1]) < 0.5 and landed[2] > -0.2, landed
    await first(tel.armed(), 15.0, "disarmed after landing", lambda armed: not armed)


def test_mavsdk_mission_upload_download_fly_and_return(tmp_path):
    """A 4-waypoint mission (with DO_CHANGE_SPEED items, MAVSDK's RTL at its end): uploaded and
    downloaded unchanged, flown from the ground through every waypoint (1.5 m) with progress
    1..4 of 4, then the return lands at home (0.5 m) and disarms."""
    fly(tmp_path, mission_session, 300.0)


def fence_square(half_side_m: float) -> Polygon:
    """An inclusion square about the origin."""
    corners = ((half_side_m, -half_side_m), (half_side_m, half_side_m),
               (-half_side_m, half_side_m), (-half_side_m, -half_side_m))
    points = []
    for n, e in corners:
        lat, lon, _ = codec.geodetic_from_ned((n, e, 0.0), *HOME)
        points.append(Point(lat, lon))
    return Polygon(points, FenceType.INCLUSION)


async def held_north(tel, why: str, stop_north_m: tuple[float, float], hold_s: float) -> None:
    """The vehicle flying north switches to HOLD within hold_s and comes to rest between
    stop_north_m's bounds."""
    await first(tel.flight_mode(), hold_s, why, lambda m: m == FlightMode.HOLD)
    stopped = await first(tel.position_velocity_ned(), 15.0, "stopped",
                          lambda s: np.linalg.norm(velocity(s)) < 0.2)
    low, high = stop_north_m
    assert low < ned(stopped)[0] < high, f"stopped at {ned(stopped)}, not in {stop_north_m}"


async def geofence_session(drone) -> None:
    tel = drone.telemetry
    await asyncio.wait_for(drone.geofence.upload_geofence(GeofenceData([fence_square(10.0)], [])),
                           20.0)
    fence_back = await asyncio.wait_for(drone.geofence.download_geofence(), 20.0)
    assert len(fence_back.polygons) == 1 and len(fence_back.polygons[0].points) == 4
    await take_off(drone, 5.0)
    lat, lon, alt = codec.geodetic_from_ned((30.0, 0.0, -5.0), *HOME)
    await asyncio.wait_for(drone.action.goto_location(lat, lon, alt, 0.0), 5.0)  # left out
    await asyncio.sleep(3.0)
    held = await first(tel.position_velocity_ned(), 5.0, "position after the goto")
    assert abs(ned(held)[0]) < 1.0, f"flew toward a goto outside the fence: {ned(held)}"
    await drone.offboard.set_velocity_ned(VelocityNedYaw(2.0, 0.0, 0.0, 0.0))
    await asyncio.wait_for(drone.offboard.start(), 5.0)
    await first(tel.position_velocity_ned(), 30.0, "beyond the fence line",
                lambda s: ned(s)[0] > 10.0)
    await held_north(tel, "HOLD on the breach (GF_ACTION 2)", (10.0, 14.0), 10.0)


def test_mavsdk_geofence_breach_holds(tmp_path):
    """An inclusion square (±10 m) uploaded and downloaded; a goto to 30 m north is left out
    (PX4's "Reposition is outside geofence": the vehicle holds where it is); 2 m/s north in
    OFFBOARD breaches the fence and the vehicle holds (GF_ACTION 2) within 4 m past it."""
    fly(tmp_path, geofence_session)


async def contingency_session(drone) -> None:
    tel = drone.telemetry
    await asyncio.wait_for(drone.param.set_param_float("GF_CONT_H_MARGIN", 10.0), 10.0)
    await asyncio.wait_for(drone.geofence.upload_geofence(GeofenceData([fence_square(25.0)], [])),
                           20.0)
    await take_off(drone, 5.0)
    await drone.offboard.set_velocity_ned(VelocityNedYaw(2.0, 0.0, 0.0, 0.0))
    await asyncio.wait_for(drone.offboard.start(), 5.0)
    await held_north(tel, "HOLD within the margin (GF_CONT_ACTION 2)", (15.0, 19.0), 30.0)


def test_mavsdk_contingency_geofence_holds_at_its_margin(tmp_path):
    """GF_CONT_H_MARGIN 10 m inside an inclusion square (±25 m): 2 m/s north in OFFBOARD holds
    the vehicle (GF_CONT_ACTION's default, Hold) once it is within 10 m of the edge, short of
    the fence."""
    fly(tmp_path, contingency_session)


async def follow_me_session(drone) -> None:
    tel, follow = drone.telemetry, drone.follow_me
    await take_off(drone, 8.0)
    await asyncio.wait_for(follow.set_config(Config(
        follow_height_m=8.0, follow_distance_m=6.0, responsiveness=0.1,
        altitude_mode=Config.FollowAltitudeMode.CONSTANT, max_tangential_vel_m_s=8.0,
        follow_angle_deg=180.0)), 10.0)
    await asyncio.wait_for(follow.start(), 5.0)
    await first(tel.flight_mode(), 5.0, "FOLLOW_ME", lambda m: m == FlightMode.FOLLOW_ME)
    lat, lon, _ = codec.geodetic_from_ned((20.0, 0.0, 0.0), *HOME)
    target = TargetLocation(lat, lon, HOME_ALT_M, 0.0, 0.0, 0.0)

    async def keep_sending() -> None:
        while True:
            await follow.set_target_location(target)
            await asyncio.sleep(0.2)

    sender = asyncio.create_task(keep_sending())
    try:  # a still target's course stays north: 6 m behind it is 6 m south of it
        await reach(drone, (14.0, 0.0, -8.0), 1.0, 60.0, "6 m behind the target")
    finally:
        sender.cancel()
    await asyncio.wait_for(follow.stop(), 5.0)
    await first(tel.flight_mode(), 5.0, "HOLD after follow-me", lambda m: m == FlightMode.HOLD)


def test_mavsdk_follow_me_flies_behind_the_target(tmp_path):
    """MAVSDK's FollowMe (classic binding): its FLW_TGT_* configuration and FOLLOW_TARGET
    stream put the vehicle FLW_TGT_DST behind the target at FLW_TGT_HT; stop holds."""
    fly(tmp_path, follow_me_session, speed=FOLLOW_SPEED)
