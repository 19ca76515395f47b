"""The telemetry kernel frames what pymavlink packs of the message table's values.

For random status records (quaternions of both signs, beams without return, NaN, stamps on a
rounding half, zeros that MAVLink 2 truncates, headings across north, negative speeds, a
battery from full to empty, motor outputs outside [0, 1]), every message of the table, alone
and in the runs the vehicle sends, is compared byte for byte with pymavlink's own message of
the table's field values, packed by pymavlink: the kernel's offsets, types, truncation, header
and checksum against pymavlink's. Signed frames pass the vehicle's verifier. Over 400 steps
of a motor-level OFFBOARD flight in the forest, in both API-link modes, every datagram of both
links is what pymavlink packs of the vehicle's status record at that step, and the mode,
arming and landed state both links send are those of the commander's published status.
"""

import math
import socket
import struct
from contextlib import contextmanager

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from flightstack.autopilot.cascade import CascadedController, Setpoint
from flightstack.core import codec, messages, modes, signing, wire
from flightstack.core.layout import MOTORS_MAX, RANGEFINDER_MAX_M, RANGEFINDER_MIN_M, STATUS
from flightstack.core.messages import LAYOUTS, MESSAGE_NAMES, MESSAGES, SENSOR_BITS
from flightstack.mavlink.inbox import MotorCommand
from flightstack.mavlink.telemetrykernel import KINDS, TelemetryKernel
from flightstack.sim.sensors import O_DOWN, O_MOCAP, O_PRESSURE, O_PRESSURE_ALT, O_SIZE, SensorFrame

SYSTEM_ID, COMPONENT_ID = 3, 1


def unit_quaternion(rng) -> np.ndarray:
    """A random unit quaternion of either sign."""
    q = rng.normal(size=4)
    return q / np.linalg.norm(q) * rng.choice([-1.0, 1.0])


def random_record(rng: np.random.Generator) -> np.ndarray:
    """A status record with awkward values mixed in."""
    r = np.zeros(STATUS.size)
    r[STATUS.readings] = rng.normal(0.0, 3.0, O_SIZE)
    ranges = rng.uniform(-0.1, 6.0, 30)
    ranges[rng.integers(30)] = math.nan
    ranges[rng.integers(30)] = 1.005  # a half centimetre: rounding to even
    ranges[29] = 0.0  # a zero in the last beam's bin
    r[STATUS.ranges_m] = ranges
    r[STATUS.range_down_m] = rng.uniform(RANGEFINDER_MIN_M - 0.1, RANGEFINDER_MAX_M + 1.0)
    r[STATUS.q_est_wxyz] = unit_quaternion(rng)
    r[STATUS.mocap_q_wxyz] = unit_quaternion(rng)
    r[STATUS.pressure_hpa] = rng.uniform(900.0, 1013.0)
    r[STATUS.pressure_alt_m] = rng.uniform(0.0, 600.0)
    r[STATUS.t_s] = round(rng.integers(0, 10**6) * 0.05 + rng.choice([0.0, 0.0000005, 0.0005]),
                          9)
    r[STATUS.state] = rng.normal(0.0, 2.0, 13)
    r[STATUS.q_wxyz] = unit_quaternion(rng)
    if rng.random() < 0.2:  # at rest at the origin at boot: payloads of zeros, cut to one byte
        r[STATUS.state] = 0.0
        r[STATUS.q_wxyz.start] = 1.0
        r[STATUS.t_s] = 0.0
    r[STATUS.base_mode] = rng.integers(0, 256)
    r[STATUS.custom_mode] = rng.integers(0, 2**32)
    r[STATUS.system_status] = rng.integers(0, 9)
    r[STATUS.landed_state] = rng.integers(0, 5)
    r[STATUS.health] = SENSOR_BITS & ~int(rng.integers(0, 2**31))
    r[STATUS.errors_comm] = rng.choice([0, rng.integers(0, 70000)])
    motors = int(rng.choice([4, 6]))  # the quad's, the hexarotor's; NaN beyond them
    r[STATUS.motor_outputs] = np.concatenate([rng.uniform(-0.2, 1.2, motors),
                                              np.full(MOTORS_MAX - motors, np.nan)])
    r[STATUS.mav_type] = rng.choice([mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_TYPE_HEXAROTOR])
    r[STATUS.battery_voltage_v] = rng.uniform(10.0, 13.0)
    r[STATUS.battery_current_a] = rng.uniform(0.0, 30.0)
    r[STATUS.battery_remaining] = rng.uniform(0.0, 1.0)
    r[STATUS.battery_consumed_mah] = rng.uniform(0.0, 6000.0)
    r[STATUS.origin_lat_deg] = rng.uniform(-80, 80)
    r[STATUS.origin_lon_deg] = rng.uniform(-180, 180)
    r[STATUS.origin_alt_m] = rng.uniform(-100, 3000)
    r[STATUS.home_ned_m] = rng.normal(0.0, 5.0, 3)
    r[STATUS.gps_fix_type], r[STATUS.gps_satellites] = rng.choice([(3, 10), (0, 0)])
    r[STATUS.mission_seq] = rng.integers(0, 100)
    r[STATUS.mission_total] = rng.integers(0, 100)
    r[STATUS.mission_state] = rng.integers(0, 6)
    r[STATUS.mission_mode] = rng.integers(1, 3)
    r[STATUS.throttle] = rng.uniform(-0.2, 1.2)
    r[STATUS.position_target_valid] = rng.integers(0, 2)
    target = rng.normal(0.0, 20.0, 11)
    target[rng.random(11) < 0.3] = math.nan  # parts not set
    r[STATUS.position_target] = target
    r[STATUS.attitude_target_valid] = rng.integers(0, 2)
    r[STATUS.attitude_target_q_wxyz] = (unit_quaternion(rng) if rng.random() < 0.7
                                        else math.nan)  # body rates only
    r[STATUS.attitude_target_w_frd_rad_s] = rng.normal(0.0, 1.0, 3)
    r[STATUS.attitude_target_thrust] = rng.uniform(0.0, 1.0)
    r[STATUS.orbit_active] = rng.integers(0, 2)
    r[STATUS.orbit_centre_ned_m] = rng.normal(0.0, 50.0, 3)
    r[STATUS.orbit_radius_m] = rng.uniform(-100.0, 100.0)
    r[STATUS.unix_time_s] = 1.7e9 + rng.uniform(0.0, 1e8)
    return r


def pymavlink_frames(names, r, seq0, signer=None) -> list[bytes]:
    """What pymavlink packs of the table's field values of record r (PROTOCOL_VERSION, which
    pymavlink lacks: the table's builder), framed from sequence number seq0 on."""
    messages.derive(r, messages.DERIVE_AT)
    mav = mavlink.MAVLink(None, srcSystem=SYSTEM_ID, srcComponent=COMPONENT_ID)
    if signer is not None:
        return [messages.build(name, r).frame((seq0 + i) % 256, SYSTEM_ID, COMPONENT_ID, signer)
                for i, name in enumerate(names)]
    out = []
    for i, name in enumerate(names):
        mav.seq = (seq0 + i) % 256
        cls = MESSAGES[name].msg_class
        if cls is codec.ProtocolVersionMessage:
            out.append(messages.build(name, r).pack(mav))
        else:
            out.append(cls(**LAYOUTS[name].values(r)).pack(mav))
    return out


def kernel_frames(kernel, names, r, mav, signer=None) -> list[bytes]:
    """The kernel's frames of ``names``, split where it says each ends."""
    data, ends = kernel.encode(names, r, mav, signer)
    return [data[a:b] for a, b in zip([0, *ends[:-1]], ends, strict=True)]


RUNS = [(name,) for name in KINDS] + [
    wire.INSTRUMENTED_FRAME, wire.ONBOARD_FRAME,
    ("ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED"), ("ATTITUDE", "LOCAL_POSITION_NED"),
    ("HIGHRES_IMU", "DISTANCE_SENSOR", "OBSTACLE_DISTANCE"),
    ("SYS_STATUS", "EXTENDED_SYS_STATE", "ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"),
    ("HEARTBEAT", "GPS_RAW_INT", "HOME_POSITION", "SERVO_OUTPUT_RAW", "BATTERY_STATUS",
     "SYSTEM_TIME", "MISSION_CURRENT") + wire.INSTRUMENTED_FRAME,
]


@pytest.mark.parametrize("names", RUNS, ids=lambda names: "+".join(names))
def test_kernel_frames_what_pymavlink_packs(names):
    rng = np.random.default_rng(len(names) * 1000 + KINDS.index(names[0]))
    kernel = TelemetryKernel(wire.INSTRUMENTED_FRAME)
    mav = mavlink.MAVLink(None, srcSystem=SYSTEM_ID, srcComponent=COMPONENT_ID)
    mav.seq = 250  # the sequence wraps inside a run
    for _ in range(300):
        r = random_record(rng)
        seq0 = mav.seq
        got = kernel_frames(kernel, names, r, mav)
        assert got == pymavlink_frames(names, r, seq0)
        assert mav.seq == (seq0 + len(names)) % 256


def test_kernel_frames_decode_as_the_record():
    """What a client decodes: stamps, the quaternion with w >= 0, beams in cm, 501 for none."""
    r = random_record(np.random.default_rng(7))
    mav = mavlink.MAVLink(None, srcSystem=SYSTEM_ID, srcComponent=COMPONENT_ID)
    frames = kernel_frames(TelemetryKernel(wire.INSTRUMENTED_FRAME), wire.INSTRUMENTED_FRAME,
                           r, mav)
    msgs = {m.get_type(): m for m in mavlink.MAVLink(None).parse_buffer(b"".join(frames))}
    assert list(msgs) == list(wire.INSTRUMENTED_FRAME)
    t_s, ranges = float(r[STATUS.t_s]), r[STATUS.ranges_m]
    assert msgs["ODOMETRY"].time_usec == codec.time_usec(t_s)
    q = msgs["ATTITUDE_QUATERNION"]
    assert q.q1 >= 0 and q.time_boot_ms == codec.time_boot_ms(t_s)
    assert np.allclose(codec.decode_obstacle_distance(msgs["OBSTACLE_DISTANCE"]),
                       np.where(np.isnan(ranges), 5.0, np.clip(np.round(ranges, 2), 0.0, 5.0)),
                       atol=0.006)
    assert np.allclose(codec.decode_odometry(msgs["ODOMETRY"]), r[STATUS.mocap_state], atol=1e-5)


def test_signed_kernel_frames_pass_the_verifier():
    key = bytes(range(32))
    signer, verifier = signing.Signer(key), signing.Verifier(key)
    rng = np.random.default_rng(3)
    kernel = TelemetryKernel(wire.INSTRUMENTED_FRAME)
    mav = mavlink.MAVLink(None, srcSystem=SYSTEM_ID, srcComponent=COMPONENT_ID)
    for _ in range(20):
        r = random_record(rng)
        seq0 = mav.seq
        got = kernel_frames(kernel, wire.INSTRUMENTED_FRAME, r, mav, signer)
        built = pymavlink_frames(wire.INSTRUMENTED_FRAME, r, seq0, signer)
        for mine, theirs in zip(got, built, strict=True):
            tail = wire.SIGNATURE_LEN
            assert mine[:-tail] == theirs[:-tail]  # the signatures' timestamps differ
            assert verifier.check(mine) == ""


def test_a_float_beyond_float32_goes_as_infinity():
    """Where the builders refuse the message, the kernel sends ±inf, which MAVLink's float
    fields may carry."""
    r = random_record(np.random.default_rng(5))
    r[STATUS.p_ned_m.start], r[STATUS.v_ned_m_s.start + 1] = 1e300, -1e300
    mav = mavlink.MAVLink(None, srcSystem=SYSTEM_ID, srcComponent=COMPONENT_ID)
    (frame_bytes,) = kernel_frames(TelemetryKernel(wire.ONBOARD_FRAME), ("LOCAL_POSITION_NED",),
                                   r, mav)
    msg = mavlink.MAVLink(None).decode(bytearray(frame_bytes))
    assert msg.x == math.inf and msg.vy == -math.inf
    with pytest.raises(OverflowError):
        messages.build("LOCAL_POSITION_NED", r)


def test_an_integer_field_beyond_its_range_saturates():
    """A speed beyond int16's cm/s and a NaN altitude, which the builders refuse: saturated
    and 0."""
    r = random_record(np.random.default_rng(6))
    v = STATUS.v_ned_m_s.start
    r[STATUS.p_ned_m.start + 2], r[v], r[v + 1] = math.nan, 400.0, -400.0
    mav = mavlink.MAVLink(None, srcSystem=SYSTEM_ID, srcComponent=COMPONENT_ID)
    (frame_bytes,) = kernel_frames(TelemetryKernel(wire.ONBOARD_FRAME), ("GLOBAL_POSITION_INT",),
                                   r, mav)
    msg = mavlink.MAVLink(None).decode(bytearray(frame_bytes))
    assert (msg.vx, msg.vy, msg.alt, msg.relative_alt) == (32767, -32768, 0, 0)
    with pytest.raises((struct.error, ValueError)):
        messages.build("GLOBAL_POSITION_INT", r)


def test_sensor_frame_names_views_of_its_readings():
    readings = np.arange(O_SIZE, dtype=float)
    frame = SensorFrame(1.5, readings)
    assert np.shares_memory(frame.ranges_m, readings) and len(frame.ranges_m) == 30
    assert frame.range_down_m == O_DOWN and frame.pressure_hpa == O_PRESSURE
    assert frame.pressure_alt_m == O_PRESSURE_ALT
    assert list(frame.mocap_state) == list(range(O_MOCAP, O_MOCAP + 13))
    assert (STATUS.readings, STATUS.mocap_state) == (slice(0, O_SIZE),
                                                     slice(O_MOCAP, O_MOCAP + 13))


@contextmanager
def forest_vehicle(api_link: str):
    """An in-process lockstep vehicle in the first test forest whose links send to two sinks
    of ours (GCS 0, API 1), read without blocking: (server, sinks)."""
    from flightstack.core.scenario import resolve_scenario
    from flightstack.server import SitlConfig, SitlServer

    sinks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
    try:
        for sink in sinks:
            sink.bind(("127.0.0.1", 0))
            sink.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
            sink.setblocking(False)
        config = SitlConfig(scenario=resolve_scenario(world="forest"), seed=100000,
                            api_link=api_link, lockstep=True, log_dir=None, gcs_local_port=0,
                            api_local_port=0, gcs_remote_port=sinks[0].getsockname()[1],
                            api_remote_port=sinks[1].getsockname()[1])
        with SitlServer(config) as server:
            yield server, sinks
    finally:
        for sink in sinks:
            sink.close()


def fly(server, steps: int, sinks, check) -> None:
    """Fly the in-process ``server`` ``steps`` motor-level OFFBOARD steps north through its
    world, weaving, from 1.5 m up; after each step call check(datagrams), datagrams the
    (link index, bytes) the two links sent (GCS 0, API 1)."""
    controller = CascadedController(server.control.controller.params)
    assert server.reset_episode([0.0, 0.0, -1.5], 0.0) == ""
    server.inbox.put(MotorCommand((0.5,) * 4, codec.time_usec(server.t_s), "api"))
    server.drain()
    assert server.command(mavlink.MAV_CMD_DO_SET_MODE, modes.MODE_FLAG_CUSTOM,
                          modes.MAIN_OFFBOARD).reason == ""
    assert server.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).reason == ""
    for k in range(steps):
        setpoint = Setpoint(np.array([math.nan, math.nan, -1.5]), 0.2 * math.sin(0.05 * k),
                            v_ned_m_s=np.array([0.7, 0.6 * math.sin(0.15 * k), math.nan]))
        speeds = controller.rotor_speeds(server.vehicle.x, setpoint)
        server.inbox.put(MotorCommand(tuple(codec.command_from_rotor_speed(speeds).tolist()),
                                      codec.time_usec(server.t_s), "api"))
        server.tick()
        datagrams = []
        for index, sink in enumerate(sinks):
            while True:
                try:
                    datagrams.append((index, sink.recv(65535)))
                except BlockingIOError:
                    break
        check(datagrams)


@pytest.mark.parametrize("api_link", ["instrumented", "onboard"])
def test_every_datagram_of_a_flight_is_what_pymavlink_packs_of_the_record(api_link,
                                                                          monkeypatch):
    """400 forest steps of motor-level OFFBOARD flight: each frame of each datagram of both
    links (its sequence number and ids as sent) is pymavlink's packing of the table's values
    of the vehicle's whole status record at that step, written afresh; the API link in
    ``onboard`` mode carries only its allowed set. The record's vehicle part, which the
    vehicle writes only on the steps where a message reads it, is then never stale."""
    monkeypatch.setattr("time.time", lambda: 1_800_000_000.25)  # SYSTEM_TIME's unix time
    seen: dict[str, int] = {}

    def check(datagrams) -> None:
        as_left = server._record.copy()  # the vehicle's own record as its step left it
        record = server.status_record().copy()  # every part written now
        server._record[:] = as_left
        for index, datagram in datagrams:
            for frame in wire.split_frames(datagram):
                name = MESSAGE_NAMES.get(frame[7] | frame[8] << 8 | frame[9] << 16)
                if name is None:  # STATUSTEXT, COMMAND_ACK: not the table's
                    continue
                if index == 1 and api_link == "onboard":
                    assert name in wire.ONBOARD_ALLOWED
                mav = mavlink.MAVLink(None, srcSystem=frame[5], srcComponent=frame[6])
                mav.seq = frame[4]
                cls = MESSAGES[name].msg_class
                expected = (messages.build(name, record).pack(mav)
                            if cls is codec.ProtocolVersionMessage
                            else cls(**LAYOUTS[name].values(record)).pack(mav))
                assert frame == expected, name
                seen[name] = seen.get(name, 0) + 1

    with forest_vehicle(api_link) as (server, sinks):
        fly(server, 400, sinks, check)
        assert not server.vehicle.crashed
    streamed = {"HEARTBEAT", "SYS_STATUS", "EXTENDED_SYS_STATE", "ATTITUDE",
                "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT",
                "GPS_RAW_INT", "HOME_POSITION", "HIGHRES_IMU", "DISTANCE_SENSOR",
                "OBSTACLE_DISTANCE", "SERVO_OUTPUT_RAW", "BATTERY_STATUS", "SYSTEM_TIME",
                "MISSION_CURRENT", "VISION_SPEED_ESTIMATE"}
    assert streamed <= set(seen), streamed - set(seen)
    assert ("ODOMETRY" in seen) == (api_link == "instrumented")
    assert seen["OBSTACLE_DISTANCE"] >= 400


@pytest.mark.parametrize("api_link", ["instrumented", "onboard"])
def test_both_links_say_what_the_commander_published(api_link):
    """300 forest steps: motor-level OFFBOARD, then LOITER at step 100, then LAND at step 200
    (in process, as a ground station's commands would run). Every HEARTBEAT and
    EXTENDED_SYS_STATE either link sent after a step says the mode, the arming and the landed
    state of the ``VehicleStatus`` the commander published at that step; each of the three
    modes is seen on both links."""
    from flightstack.autopilot.commander import VehicleStatus

    seen: set[tuple[int, str, tuple[int, int]]] = set()
    steps = []

    def landed_state(status: VehicleStatus) -> int:
        if status.landed:
            return mavlink.MAV_LANDED_STATE_ON_GROUND
        if status.landing:
            return mavlink.MAV_LANDED_STATE_LANDING
        return mavlink.MAV_LANDED_STATE_IN_AIR

    def check(datagrams) -> None:
        status = server.commander.status
        for index, datagram in datagrams:
            for frame in wire.split_frames(datagram):
                name = MESSAGE_NAMES.get(frame[7] | frame[8] << 8 | frame[9] << 16)
                if name not in ("HEARTBEAT", "EXTENDED_SYS_STATE"):
                    continue
                msg = mavlink.MAVLink(None).decode(bytearray(frame))
                if name == "HEARTBEAT":
                    assert modes.mode_from_custom(msg.custom_mode) == status.mode
                    assert bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED) == \
                        status.armed
                else:
                    assert msg.landed_state == landed_state(status), len(steps)
                seen.add((index, name, status.mode))
        steps.append(status.mode)
        if len(steps) == 100:
            assert server.command(mavlink.MAV_CMD_DO_SET_MODE, modes.MODE_FLAG_CUSTOM,
                                  modes.MAIN_AUTO, modes.SUB_LOITER).reason == ""
        if len(steps) == 200:
            assert server.command(mavlink.MAV_CMD_NAV_LAND).reason == ""

    with forest_vehicle(api_link) as (server, sinks):
        fly(server, 300, sinks, check)
        assert not server.vehicle.crashed
    assert (steps[99], steps[199], steps[299]) == (modes.OFFBOARD, modes.LOITER, modes.LAND)
    assert {(index, mode) for index, name, mode in seen if name == "HEARTBEAT"} == {
        (index, mode) for index in (0, 1) for mode in (modes.OFFBOARD, modes.LOITER, modes.LAND)}
    assert (0, "EXTENDED_SYS_STATE", modes.LAND) in seen
