"""Real MAVLink clients against the real vehicle process (docs/design.md §1: "MAVSDK-Python,
MAVProxy and pymavlink must connect without configuration").

Each test starts ``python -m flightstack`` on free loopback ports (tests/vehicle_process.py)
and talks to it with an unmodified client, as a PX4 SITL user would:

- MAVSDK-Python (``mavsdk_grpc`` 4.0.5 with its bundled ``mavsdk_server`` v4.0.5) on the API
  link: connect, one sample of each telemetry stream, healthy ``health()``, then arm, take off,
  hold, land and auto-disarm.
- MAVProxy 1.8.75 headless on the GCS link: detects the vehicle and downloads every parameter
  quickly over MAVLink FTP (``@PARAM/param.pck``; an FTP the vehicle ignored would cost an
  ~11 s timeout before the PARAM fallback), saves them with the right values (INT32 as
  integers), and never reports a "fence breach".
- pymavlink 2.4.50 on the GCS link: PARAM_SET / PARAM_REQUEST_READ round trips for a REAL32
  and a PX4-bytewise INT32 parameter, and refused out-of-range values.

Every wait is bounded; a timeout fails the test. Helper processes are stopped by their pid.
"""

from __future__ import annotations

import asyncio
import math
import os
import struct
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")  # before mavutil is imported: MAVLink 2 framing

from mavsdk_grpc import System  # noqa: E402
from mavsdk_grpc.telemetry import FlightMode  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from flightstack.autopilot.paramtable import param_specs, speed_scaled_timeouts  # noqa: E402
from flightstack.core import codec  # noqa: E402
from tests.mavsdk_harness import (  # noqa: E402
    HOME_ALT_M,
    HOME_LAT_DEG,
    HOME_LON_DEG,
    MAVSDK_SERVER,
    first,
    free_tcp_port,
    samples_for,
    vehicle_up,
)
from tests.vehicle_process import (  # noqa: E402
    MAVPROXY,
    LineReader,
    recv_until,
    running_vehicle,
    stop_process,
    wait_heartbeat,
)

MAV_PARAM_TYPE_REAL32 = mavutil.mavlink.MAV_PARAM_TYPE_REAL32
MAV_PARAM_TYPE_INT32 = mavutil.mavlink.MAV_PARAM_TYPE_INT32


def quaternion_norm(q) -> float:
    """Norm of an MAVSDK Quaternion."""
    return math.sqrt(q.w ** 2 + q.x ** 2 + q.y ** 2 + q.z ** 2)


async def mavsdk_session(grpc_port: int) -> None:
    """Telemetry checks and one takeoff-hold-land flight through MAVSDK's gRPC API."""
    drone = System(mavsdk_server_address="localhost", port=grpc_port)
    # mavsdk_server opens its gRPC service only once it has found the autopilot (compid 1).
    await asyncio.wait_for(drone.connect(), 20.0)
    tel, action = drone.telemetry, drone.action

    state = await first(drone.core.connection_state(), 15.0, "connection_state",
                        lambda s: s.is_connected)
    assert state.is_connected

    position = await first(tel.position(), 15.0, "position")
    assert abs(position.latitude_deg - HOME_LAT_DEG) < 1e-5, str(position)
    assert abs(position.longitude_deg - HOME_LON_DEG) < 1e-5, str(position)
    assert abs(position.relative_altitude_m) < 0.2, str(position)  # body centre ~5 cm up
    assert abs(position.absolute_altitude_m - HOME_ALT_M) < 0.2, str(position)

    velocity = await first(tel.velocity_ned(), 15.0, "velocity_ned")
    speed_m_s = max(abs(velocity.north_m_s), abs(velocity.east_m_s), abs(velocity.down_m_s))
    assert speed_m_s < 0.1, str(velocity)

    attitude = await first(tel.attitude_quaternion(), 15.0, "attitude_quaternion")
    assert abs(quaternion_norm(attitude) - 1.0) < 1e-3, str(attitude)
    assert attitude.w > 0.99, str(attitude)  # level on the ground, nose north

    rangefinder = await first(tel.distance_sensor(), 15.0, "distance_sensor")
    assert 0.05 - 1e-6 <= rangefinder.current_distance_m <= 0.12, str(rangefinder)
    assert abs(rangefinder.minimum_distance_m - 0.05) < 1e-6, str(rangefinder)  # float32
    assert abs(rangefinder.maximum_distance_m - 8.0) < 1e-6, str(rangefinder)
    assert rangefinder.orientation.pitch_deg == 270, str(rangefinder)  # PITCH_270: downward

    odometry = await first(tel.odometry(), 15.0, "odometry")
    body = odometry.position_body
    assert abs(body.x_m) < 0.05 and abs(body.y_m) < 0.05 and -0.2 < body.z_m <= 0.0, str(odometry)
    assert abs(quaternion_norm(odometry.q) - 1.0) < 1e-3, str(odometry)

    health_fields = ("is_gyrometer_calibration_ok", "is_accelerometer_calibration_ok",
                     "is_magnetometer_calibration_ok", "is_local_position_ok",
                     "is_global_position_ok", "is_home_position_ok", "is_armable")
    await first(tel.health(), 15.0, "health all True",
                lambda h: all(getattr(h, name) for name in health_fields))

    await asyncio.wait_for(action.set_takeoff_altitude(3.0), 5.0)
    assert abs(await asyncio.wait_for(action.get_takeoff_altitude(), 5.0) - 3.0) < 1e-6

    await asyncio.wait_for(action.arm(), 5.0)
    await first(tel.armed(), 5.0, "armed", lambda armed: armed)
    await asyncio.wait_for(action.takeoff(), 5.0)
    await first(tel.flight_mode(), 5.0, "TAKEOFF mode", lambda mode: mode == FlightMode.TAKEOFF)
    await first(tel.in_air(), 10.0, "in_air", lambda in_air: in_air)
    await first(tel.position(), 20.0, "climb above 2 m", lambda p: p.relative_altitude_m > 2.0)
    # The vehicle switches itself to AUTO.LOITER (MAVSDK: HOLD) at the takeoff altitude.
    await first(tel.flight_mode(), 15.0, "takeoff done (HOLD)",
                lambda mode: mode == FlightMode.HOLD)

    await asyncio.wait_for(action.hold(), 5.0)
    reference = await first(tel.position(), 5.0, "position at hold")
    assert abs(reference.relative_altitude_m - 3.0) < 0.3, str(reference)
    held = await samples_for(tel.position(), 2.0)
    assert len(held) >= 5, f"only {len(held)} position samples in 2 s"
    drift_m = max(abs(p.relative_altitude_m - reference.relative_altitude_m) for p in held)
    assert drift_m < 0.3, f"altitude drifted {drift_m:.2f} m in hold"

    await asyncio.wait_for(action.land(), 5.0)
    await first(tel.flight_mode(), 5.0, "LAND mode", lambda mode: mode == FlightMode.LAND)
    await first(tel.in_air(), 30.0, "landed (in_air False)", lambda in_air: not in_air)
    await first(tel.armed(), 15.0, "auto-disarmed", lambda armed: not armed)
    landed = await first(tel.position(), 5.0, "position after landing")
    assert abs(landed.relative_altitude_m) < 0.2, str(landed)


def test_mavsdk_connects_reads_telemetry_and_flies(tmp_path):
    """MAVSDK-Python on the API link: connected, every stream, healthy, takeoff-hold-land."""
    with running_vehicle(tmp_path, "--speed", "2", "--api-link", "instrumented") as vehicle:
        vehicle_up(vehicle)
        grpc_port = free_tcp_port()
        server_log = tmp_path / "mavsdk_server.log"
        with open(server_log, "wb") as out:
            server = subprocess.Popen(
                [str(MAVSDK_SERVER), "-p", str(grpc_port), f"udpin://0.0.0.0:{vehicle.api_port}"],
                stdout=out, stderr=subprocess.STDOUT)
        try:
            asyncio.run(asyncio.wait_for(mavsdk_session(grpc_port), 120.0))
        except BaseException:
            print(server_log.read_text(errors="replace")[-4000:])
            raise
        finally:
            stop_process(server)
        assert vehicle.alive()


# ---- MAVProxy --------------------------------------------------------------------------------


def test_mavproxy_headless_detects_vehicle_and_downloads_parameters(tmp_path):
    """MAVProxy on the GCS link: detected, online, all parameters fast (MAVLink FTP), no
    breach."""
    state_dir = tmp_path / "mavproxy"
    state_dir.mkdir()
    env = dict(os.environ, PYTHONUNBUFFERED="1", HOME=str(tmp_path))  # no ~/.mavinit.scr
    seed = 7  # SIM_SEED = 7: a denormal float unless MAVProxy reads INT32 as an integer
    defaults = {spec.name: float(spec.default) for spec in param_specs(1, seed)}
    defaults.update(speed_scaled_timeouts(4.0))  # set at boot at 4x, as PX4 SITL's rcS
    with running_vehicle(tmp_path, "--speed", "4", "--seed", str(seed)) as vehicle:
        vehicle_up(vehicle)
        proc = subprocess.Popen(
            [sys.executable, str(MAVPROXY), f"--master=udpin:127.0.0.1:{vehicle.gcs_port}",
             "--non-interactive", f"--state-basedir={state_dir}"],
            cwd=tmp_path, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT)
        reader = LineReader(proc.stdout).start()
        try:
            deadline = time.monotonic() + 40.0  # MAVProxy's own imports take a few seconds
            detected_t, _ = reader.wait_for(r"Detected vehicle 1:1", deadline)
            reader.wait_for(r"online system 1\b", deadline)
            received_t, match = reader.wait_for(r"Received (\d+) parameters \(ftp\)", deadline)
            assert int(match.group(1)) == len(defaults), match.group(0)
            took_s = received_t - detected_t
            assert took_s < 8.0, f"parameters took {took_s:.1f} s (MAVLink FTP timeout?)"
            _, saved = reader.wait_for(r"Saved (\d+) parameters to (\S+)", deadline)
            assert int(saved.group(1)) == len(defaults), saved.group(0)
            reader.drain(1.5)  # several SYS_STATUS more: the fence module judges each one
        finally:
            code = stop_process(proc, 10.0)
            reader.join(5.0)
        output = "\n".join(reader.seen)
        assert code == 1, f"MAVProxy exited {code} (1 by design):\n{output[-3000:]}"
        breaches = [line for line in reader.seen if "fence breach" in line.lower()]
        assert not breaches, breaches
        parm_file = Path(saved.group(2))
        if not parm_file.is_absolute():
            parm_file = tmp_path / parm_file
        saved_values = {name: float(value) for name, value in
                        (line.split()[:2] for line in parm_file.read_text().splitlines()
                         if line.strip() and not line.startswith("#"))}
        assert set(saved_values) == set(defaults), set(saved_values) ^ set(defaults)
        for name, value in saved_values.items():
            # float32 on the wire, six decimals in the file
            assert math.isclose(value, defaults[name], rel_tol=1e-6, abs_tol=1e-6), (
                name, value, defaults[name])
        assert vehicle.alive()


# ---- pymavlink -------------------------------------------------------------------------------


def int32_as_float(value: int) -> float:
    """PX4 bytewise encoding of an INT32 parameter in param_value (docs/mavlink-peers.md §5)."""
    return struct.unpack("<f", struct.pack("<i", value))[0]


def float_as_int32(value: float) -> int:
    """Inverse of int32_as_float."""
    return struct.unpack("<i", struct.pack("<f", value))[0]


def param_value(conn, name: str, timeout_s: float = 5.0):
    """The next PARAM_VALUE for name (AssertionError on timeout)."""
    msg = recv_until(conn, lambda m: m.param_id == name, timeout_s, types="PARAM_VALUE")
    assert msg is not None, f"no PARAM_VALUE for {name} within {timeout_s} s"
    return msg


def refusal(conn, name: str, timeout_s: float = 5.0):
    """(STATUSTEXT naming the parameter, PARAM_VALUE echo) after a refused PARAM_SET."""
    text = echo = None
    deadline = time.monotonic() + timeout_s
    while (text is None or echo is None) and time.monotonic() < deadline:
        msg = conn.recv_match(type=["STATUSTEXT", "PARAM_VALUE"], blocking=True, timeout=0.5)
        if msg is None:
            continue
        if msg.get_type() == "STATUSTEXT" and name in msg.text:
            text = msg
        elif msg.get_type() == "PARAM_VALUE" and msg.param_id == name:
            echo = msg
    assert text is not None, f"no STATUSTEXT about {name} within {timeout_s} s"
    assert echo is not None, f"no PARAM_VALUE echo for {name} within {timeout_s} s"
    return text, echo


def mission_file(path: Path, points_ned_m) -> Path:
    """A QGC WPL 110 file (MAVProxy's format): home, a takeoff to 5 m, then waypoints with a
    1 m acceptance radius (param2; the takeoff's is empty, which PX4 checks)."""
    rows = [(0, 1, 0, 16, 1, HOME_LAT_DEG, HOME_LON_DEG, HOME_ALT_M),
            (1, 0, 3, 22, 0, 0.0, 0.0, 5.0)]
    for i, p in enumerate(points_ned_m):
        lat, lon, _ = codec.geodetic_from_ned(p, HOME_LAT_DEG, HOME_LON_DEG, HOME_ALT_M)
        rows.append((2 + i, 0, 3, 16, 1, lat, lon, -p[2]))
    lines = ["QGC WPL 110"] + [
        f"{seq}\t{current}\t{frame}\t{command}\t0\t{radius}\t0\t0\t{lat:.7f}\t{lon:.7f}\t"
        f"{alt:.2f}\t1" for seq, current, frame, command, radius, lat, lon, alt in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_mavproxy_loads_lists_and_flies_a_mission_then_returns(tmp_path):
    """MAVProxy 1.8.75 on the GCS link: ``wp load`` uploads a mission, ``wp list`` reads it back,
    ``arm throttle`` and ``mode 4`` (base-mode AUTO: MAVProxy's own PX4 mode names fail in
    MAVProxy itself with a tuple error, against PX4 too) fly it, ``long NAV_RETURN_TO_LAUNCH``
    brings the vehicle home; the API link's LOCAL_POSITION_NED shows both waypoints visited
    (1.5 m) and the landing at home (0.5 m)."""
    points = [(10.0, 0.0, -5.0), (10.0, 10.0, -5.0)]
    plan = mission_file(tmp_path / "mission.txt", points)
    env = dict(os.environ, PYTHONUNBUFFERED="1", HOME=str(tmp_path))
    with running_vehicle(tmp_path, "--world", "empty", "--speed", "4", "--param",
                         "RTL_RETURN_ALT=8", "--param", "RTL_DESCEND_ALT=4") as vehicle:
        vehicle_up(vehicle)
        watcher = vehicle.api()
        proc = subprocess.Popen(
            [sys.executable, str(MAVPROXY), f"--master=udpin:127.0.0.1:{vehicle.gcs_port}",
             f"--state-basedir={tmp_path}"], cwd=tmp_path, env=env, stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        reader = LineReader(proc.stdout).start()

        def say(command: str) -> None:
            proc.stdin.write(command.encode() + b"\n")
            proc.stdin.flush()

        track = []
        try:
            deadline = time.monotonic() + 40.0
            reader.wait_for(r"Received \d+ parameters", deadline)
            say(f"wp load {plan}")
            reader.wait_for(r"MISSION_ACK: TYPE_MISSION: ACCEPTED", time.monotonic() + 10.0)
            say("wp list")
            _, listed = reader.wait_for(r"Saved (\d+) waypoints", time.monotonic() + 10.0)
            assert int(listed.group(1)) == 2 + len(points)
            say("arm throttle")
            reader.wait_for(r"ARMED", time.monotonic() + 10.0)
            say("mode 4")
            reader.wait_for(r"Mode MISSION", time.monotonic() + 10.0)
            deadline = time.monotonic() + 60.0
            while time.monotonic() < deadline:
                msg = watcher.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5)
                if msg is not None:
                    track.append((msg.x, msg.y, msg.z))
                if track and math.dist(track[-1], points[-1]) < 1.0:
                    break
            say("long NAV_RETURN_TO_LAUNCH")
            reader.wait_for(r"NAV_RETURN_TO_LAUNCH: ACCEPTED", time.monotonic() + 10.0)
            reader.wait_for(r"Mode RTL", time.monotonic() + 10.0)
            landed = recv_until(watcher, lambda m: math.hypot(m.x, m.y) < 0.5 and m.z > -0.2,
                                90.0, types="LOCAL_POSITION_NED")
            assert landed is not None, "did not land at home"
        finally:
            watcher.close()
            stop_process(proc, 10.0)
            reader.join(5.0)
        for point in points:
            closest = min(math.dist(p, point) for p in track)
            assert closest < 1.5, f"passed {closest:.2f} m from {point}"


def test_pymavlink_sets_and_reads_parameters(tmp_path):
    """PARAM_SET echo and PARAM_REQUEST_READ (by name and by index); out-of-range refused.
    COM_OF_LOSS_T reads 2 s at 4x: PX4 SITL's rcS sets it to 0.5 s x the speed."""
    specs = param_specs(1, 0)
    index = {spec.name: i for i, spec in enumerate(specs)}
    with running_vehicle(tmp_path, "--speed", "4") as vehicle:
        gcs = vehicle.gcs()
        try:
            wait_heartbeat(gcs)
            gcs.target_system, gcs.target_component = vehicle.system_id, 1

            gcs.param_fetch_one("COM_OF_LOSS_T")
            msg = param_value(gcs, "COM_OF_LOSS_T")
            assert msg.param_value == 2.0 and msg.param_type == MAV_PARAM_TYPE_REAL32, str(msg)
            assert msg.param_count == len(specs) and msg.param_index == index["COM_OF_LOSS_T"]

            gcs.param_set_send("COM_OF_LOSS_T", 2.5, MAV_PARAM_TYPE_REAL32)
            assert param_value(gcs, "COM_OF_LOSS_T").param_value == 2.5
            gcs.param_fetch_one("COM_OF_LOSS_T")
            assert param_value(gcs, "COM_OF_LOSS_T").param_value == 2.5

            gcs.param_set_send("SIM_SEED", int32_as_float(12345), MAV_PARAM_TYPE_INT32)
            echo = param_value(gcs, "SIM_SEED")
            assert echo.param_type == MAV_PARAM_TYPE_INT32, str(echo)
            assert float_as_int32(echo.param_value) == 12345, str(echo)
            gcs.param_fetch_one(index["SIM_SEED"])  # by index this time
            assert float_as_int32(param_value(gcs, "SIM_SEED").param_value) == 12345

            refused = [("COM_OF_LOSS_T", 100.0, MAV_PARAM_TYPE_REAL32, 2.5),
                       ("SIM_SEED", int32_as_float(-1), MAV_PARAM_TYPE_INT32, 12345),
                       ("MAV_SYS_ID", int32_as_float(7), MAV_PARAM_TYPE_INT32, 1)]
            for name, wire, kind, unchanged in refused:
                gcs.param_set_send(name, wire, kind)
                text, echo = refusal(gcs, name)
                assert "refused" in text.text, str(text)
                gcs.param_fetch_one(name)
                for msg in (echo, param_value(gcs, name)):  # the echo, then a fresh read
                    value = (float_as_int32(msg.param_value) if kind == MAV_PARAM_TYPE_INT32
                             else msg.param_value)
                    assert value == unchanged, (name, str(msg))
        finally:
            gcs.close()
        assert vehicle.alive()
