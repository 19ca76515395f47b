"""The telemetry kernel frames the same bytes as the telemetry builders and the codec's framing.

For random states, readings and status (quaternions of both signs, beams without return, NaN,
stamps on a rounding half, zeros that MAVLink 2 truncates, headings across north, negative
speeds, a battery from full to empty, commands outside [0, 1]), every message the kernel
encodes, alone and in the runs the vehicle sends, is compared byte for byte with
``telemetry.build`` framed by ``codec.frame_v2``; signed frames pass the vehicle's verifier.
"""

import math
import struct

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from flightstack import telemetry
from flightstack.core import codec, signing, wire
from flightstack.sensors import (
    O_DOWN,
    O_MOCAP,
    O_PRESSURE,
    O_PRESSURE_ALT,
    O_Q,
    O_RANGES,
    O_SIZE,
    RANGEFINDER_MAX_M,
    RANGEFINDER_MIN_M,
    SensorFrame,
)
from flightstack.telemetrykernel import KINDS, TelemetryKernel, status

SYSTEM_ID, COMPONENT_ID = 3, 1


def random_step(rng: np.random.Generator):
    """(t_s, sensor frame, 17-D state) with awkward values mixed in."""
    readings = rng.normal(0.0, 3.0, O_SIZE)
    readings[O_RANGES:O_RANGES + 30] = rng.uniform(-0.1, 6.0, 30)
    readings[O_RANGES + rng.integers(30)] = math.nan
    readings[O_RANGES + rng.integers(30)] = 1.005  # a half centimetre: rounding to even
    readings[O_RANGES + 29] = 0.0  # a zero in the last beam's bin
    readings[O_DOWN] = rng.uniform(RANGEFINDER_MIN_M, RANGEFINDER_MAX_M)
    for at in (O_Q, O_MOCAP + 6):
        q = rng.normal(size=4)
        readings[at:at + 4] = q / np.linalg.norm(q) * rng.choice([-1.0, 1.0])
    readings[O_PRESSURE] = rng.uniform(900.0, 1013.0)
    readings[O_PRESSURE_ALT] = rng.uniform(0.0, 600.0)
    state = rng.normal(0.0, 2.0, 17)
    q = rng.normal(size=4)
    state[6:10] = q / np.linalg.norm(q)
    t_s = round(rng.integers(0, 10**6) * 0.05 + rng.choice([0.0, 0.0000005, 0.0005]), 9)
    if rng.random() < 0.2:  # at rest at the origin at boot: payloads of zeros, cut to one byte
        state[:13] = 0.0
        state[6] = 1.0
        t_s = 0.0
    return t_s, SensorFrame(t_s, readings), state


def snapshot(t_s, frame, state, rng=None) -> telemetry.Snapshot:
    """What the builders read at this step: the status fields random if rng is given."""
    snap = telemetry.Snapshot(
        t_s=t_s, x=state[:13].copy(), frame=frame, command=[0.0] * 4, armed=True,
        custom_mode=0, base_mode_extra=0, system_status=0, landed_state=0, health=0,
        errors_comm=0, consumed_mah=0.0, origin=(47.0, 8.0, 488.0), home_ned_m=np.zeros(3))
    if rng is not None:
        snap.command = rng.uniform(-0.2, 1.2, 4).tolist()
        snap.armed = bool(rng.random() < 0.8)
        snap.landed_state = int(rng.integers(0, 5))
        snap.health = int(telemetry.SENSOR_BITS & ~int(rng.integers(0, 2**31)))
        snap.errors_comm = int(rng.choice([0, rng.integers(0, 70000)]))
        snap.consumed_mah = float(rng.uniform(0.0, 6000.0))
        snap.origin = (float(rng.uniform(-80, 80)), float(rng.uniform(-180, 180)),
                       float(rng.uniform(-100, 3000)))
        snap.home_ned_m = rng.normal(0.0, 5.0, 3)
    return snap


def status_of(snap: telemetry.Snapshot) -> np.ndarray:
    """The kernel's status vector of a snapshot."""
    return status(snap.origin, float(snap.home_ned_m[2]), snap.health, snap.landed_state,
                  snap.errors_comm, snap.command, snap.armed, snap.consumed_mah)


def built_frames(names, snap, seq0, signer=None) -> list[bytes]:
    """The frames the builders and ``codec.frame_v2`` make."""
    return [telemetry.build(name, snap).frame((seq0 + i) % 256, SYSTEM_ID, COMPONENT_ID, signer)
            for i, name in enumerate(names)]


def kernel_frames(kernel, names, t_s, frame, state, mav, signer=None,
                  status_vector=None) -> list[bytes]:
    """The kernel's frames of ``names``, split where it says each ends."""
    data, ends = kernel.encode(names, t_s, frame, state, mav, signer, status_vector)
    return [data[a:b] for a, b in zip([0, *ends[:-1]], ends, strict=True)]


RUNS = [(name,) for name in KINDS] + [
    wire.INSTRUMENTED_FRAME, wire.ONBOARD_FRAME,
    ("ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED"), ("ATTITUDE", "LOCAL_POSITION_NED"),
    ("HIGHRES_IMU", "DISTANCE_SENSOR", "OBSTACLE_DISTANCE"),
    ("SYS_STATUS", "EXTENDED_SYS_STATE", "ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"),
    ("GLOBAL_POSITION_INT", "SERVO_OUTPUT_RAW"),
]


@pytest.mark.parametrize("names", RUNS, ids=lambda names: "+".join(names))
def test_kernel_frames_the_builders_bytes(names):
    rng = np.random.default_rng(len(names) * 1000 + KINDS.index(names[0]))
    kernel = TelemetryKernel(wire.INSTRUMENTED_FRAME)
    mav = mavlink.MAVLink(None, srcSystem=SYSTEM_ID, srcComponent=COMPONENT_ID)
    mav.seq = 250  # the sequence wraps inside a run
    for _ in range(300):
        t_s, frame, state = random_step(rng)
        snap = snapshot(t_s, frame, state, rng)
        seq0 = mav.seq
        got = kernel_frames(kernel, names, t_s, frame, state, mav, None, status_of(snap))
        assert got == built_frames(names, snap, seq0)
        assert mav.seq == (seq0 + len(names)) % 256


def test_the_status_messages_need_the_status_vector():
    t_s, frame, state = random_step(np.random.default_rng(1))
    with pytest.raises(ValueError, match="SYS_STATUS need the status vector"):
        TelemetryKernel(wire.INSTRUMENTED_FRAME).encode(("ATTITUDE", "SYS_STATUS"), t_s, frame,
                                                        state, mavlink.MAVLink(None))


def test_kernel_frames_decode_as_the_readings():
    """What a client decodes: stamps, the quaternion with w >= 0, beams in cm, 501 for none."""
    rng = np.random.default_rng(7)
    t_s, frame, state = random_step(rng)
    mav = mavlink.MAVLink(None, srcSystem=SYSTEM_ID, srcComponent=COMPONENT_ID)
    frames = kernel_frames(TelemetryKernel(wire.INSTRUMENTED_FRAME), wire.INSTRUMENTED_FRAME,
                           t_s, frame, state, mav)
    parser = mavlink.MAVLink(None)
    msgs = {m.get_type(): m for m in parser.parse_buffer(b"".join(frames))}
    assert list(msgs) == list(wire.INSTRUMENTED_FRAME)
    assert msgs["ODOMETRY"].time_usec == codec.time_usec(t_s)
    q = msgs["ATTITUDE_QUATERNION"]
    assert q.q1 >= 0 and q.time_boot_ms == codec.time_boot_ms(t_s)
    assert np.allclose(codec.decode_obstacle_distance(msgs["OBSTACLE_DISTANCE"]),
                       np.where(np.isnan(frame.ranges_m), 5.0,
                                np.clip(np.round(frame.ranges_m, 2), 0.0, 5.0)), atol=0.006)
    assert np.allclose(codec.decode_odometry(msgs["ODOMETRY"]), frame.mocap_state, atol=1e-5)


def test_signed_kernel_frames_pass_the_verifier():
    key = bytes(range(32))
    signer, verifier = signing.Signer(key), signing.Verifier(key)
    rng = np.random.default_rng(3)
    kernel = TelemetryKernel(wire.INSTRUMENTED_FRAME)
    mav = mavlink.MAVLink(None, srcSystem=SYSTEM_ID, srcComponent=COMPONENT_ID)
    for _ in range(20):
        t_s, frame, state = random_step(rng)
        seq0 = mav.seq
        got = kernel_frames(kernel, wire.INSTRUMENTED_FRAME, t_s, frame, state, mav, signer)
        built = built_frames(wire.INSTRUMENTED_FRAME, snapshot(t_s, frame, state), seq0, signer)
        for mine, theirs in zip(got, built, strict=True):
            tail = wire.SIGNATURE_LEN
            assert mine[:-tail] == theirs[:-tail]  # the signatures' timestamps differ
            assert verifier.check(mine) == ""


def test_a_float_beyond_float32_goes_as_infinity():
    """Where the builders refuse the message (the server then skips and reports it), the
    kernel sends ±inf, which MAVLink's float fields may carry."""
    rng = np.random.default_rng(5)
    t_s, frame, state = random_step(rng)
    state[0], state[4] = 1e300, -1e300
    mav = mavlink.MAVLink(None, srcSystem=SYSTEM_ID, srcComponent=COMPONENT_ID)
    (frame_bytes,) = kernel_frames(TelemetryKernel(wire.ONBOARD_FRAME), ("LOCAL_POSITION_NED",),
                                   t_s, frame, state, mav)
    msg = mavlink.MAVLink(None).decode(bytearray(frame_bytes))
    assert msg.x == math.inf and msg.vy == -math.inf
    with pytest.raises(OverflowError):
        telemetry.build("LOCAL_POSITION_NED", snapshot(t_s, frame, state)).frame(0, 1, 1)


def test_an_integer_field_beyond_its_range_saturates():
    """A speed beyond int16's cm/s and a NaN altitude, which the builders refuse: saturated
    and 0."""
    rng = np.random.default_rng(6)
    t_s, frame, state = random_step(rng)
    state[2], state[3], state[4] = math.nan, 400.0, -400.0
    snap = snapshot(t_s, frame, state, rng)
    mav = mavlink.MAVLink(None, srcSystem=SYSTEM_ID, srcComponent=COMPONENT_ID)
    (frame_bytes,) = kernel_frames(TelemetryKernel(wire.ONBOARD_FRAME), ("GLOBAL_POSITION_INT",),
                                   t_s, frame, state, mav, None, status_of(snap))
    msg = mavlink.MAVLink(None).decode(bytearray(frame_bytes))
    assert (msg.vx, msg.vy, msg.alt, msg.relative_alt) == (32767, -32768, 0, 0)
    with pytest.raises((struct.error, ValueError)):
        telemetry.build("GLOBAL_POSITION_INT", snap).frame(0, 1, 1)


def test_sensor_frame_names_views_of_its_readings():
    readings = np.arange(O_SIZE, dtype=float)
    frame = SensorFrame(1.5, readings)
    assert np.shares_memory(frame.ranges_m, readings) and len(frame.ranges_m) == 30
    assert frame.range_down_m == O_DOWN and frame.pressure_hpa == O_PRESSURE
    assert frame.pressure_alt_m == O_PRESSURE_ALT
    assert list(frame.mocap_state) == list(range(O_MOCAP, O_MOCAP + 13))


def test_the_servers_status_vector_is_its_snapshots():
    """What the kernel reads (SitlServer.status) and what the builders read (its snapshot)
    agree, resting disarmed and flying armed with a rejected input counted."""
    from flightstack.core import modes
    from flightstack.core.params import iris_plus
    from flightstack.server import SitlConfig, SitlServer

    hover = (iris_plus().hover_speed_rad_s - 100.0) / 1000.0  # codec's command of hover speed

    config = SitlConfig(lockstep=True, log_dir=None, gcs_local_port=0, gcs_remote_port=0,
                        api_local_port=0, api_remote_port=0)  # ports the OS picks; nothing sent
    with SitlServer(config) as server:
        np.testing.assert_array_equal(server.status(), status_of(server.snapshot()))
        server.vehicle.reset([0.0, 0.0, -1.5], 0.0)
        server.autopilot.on_reset()
        ap = server.autopilot
        ap.motor_command(server.t_s, np.full(4, hover))
        assert ap.request_mode(modes.OFFBOARD, server.t_s, server.vehicle) == ""
        assert ap.request_arm(True, False, server.t_s, server.vehicle) == ""
        server.rejects.add("unencodable_test")
        for _ in range(20):
            ap.motor_command(server.t_s, np.full(4, hover))
            server.tick()
        snap = server.snapshot()
        assert snap.armed and snap.errors_comm >= 1 and min(snap.command) > 0.3
        np.testing.assert_array_equal(server.status(), status_of(snap))
