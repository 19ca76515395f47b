"""One instrumented lockstep episode against the real vehicle process (docs/design.md §2-3, §5)."""

from __future__ import annotations

import math
import os
import re
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from pymavlink import mavutil

from flightstack.core import codec, messages
from flightstack.core.codec import mavlink
from flightstack.core.params import iris_plus
from flightstack.core.wire import FastDecoder, rotor_speed_frame
from groundstation.client import (
    DECODED_IDS,
    VehicleClient,
    VehicleLost,
    VehicleTimeout,
)
from groundstation.episode import (
    HOLD_QUU,
    BuiltinHoldController,
    LinearGaussian,
    StartState,
    fly_episode,
    sample_control,
)
from groundstation.rollout import Rollout, RolloutMeta
from tests.vehicle_process import running_vehicle, start_vehicle, stop_vehicle

HOVER_RAD_S = iris_plus().hover_speed_rad_s
CYLINDER_START = StartState((0.0, 0.0, -1.5), 0.0, (0.0, 0.0, 0.0))
"""The cylinder world's start: 4.5 m in front of the cylinder's surface, nose towards it."""
GROUND_DOWN_M = -0.055
"""Down of the body's centre resting on its gear (half the 0.11 m body height)."""


class ConstantController:
    """u = k whatever the state (K = 0): open-loop constant rotor speeds."""

    def __init__(self, speed_rad_s: float, quu: float = HOLD_QUU):
        self.k = np.full(4, speed_rad_s)
        self.quu = quu * np.eye(4)
        self.started: list[StartState] = []

    def start(self, start: StartState) -> None:
        self.started.append(start)

    def policy(self, t_index: int, x: np.ndarray) -> LinearGaussian:
        return LinearGaussian(np.zeros((4, 13)), self.k, self.quu)


class FaultyController(BuiltinHoldController):
    """The hold controller, but NaN gains, NaN offsets, a bad shape or an exception on some
    steps."""

    FAULTS = {3: "nan_k", 4: "nan_K", 7: "raise", 8: "shape", 11: "nan_quu", 12: "inf_k"}

    def policy(self, t_index: int, x: np.ndarray) -> LinearGaussian:
        good = super().policy(t_index, x)
        fault = self.FAULTS.get(t_index % 15)
        if fault == "nan_k":
            return LinearGaussian(good.K, np.full(4, np.nan), good.Quu)
        if fault == "nan_K":
            return LinearGaussian(np.full((4, 13), np.nan), good.k, good.Quu)
        if fault == "raise":
            raise RuntimeError("solver diverged")
        if fault == "shape":
            return LinearGaussian(good.K[:3], good.k, good.Quu)
        if fault == "nan_quu":
            return LinearGaussian(good.K, good.k, np.full((4, 4), np.nan))
        if fault == "inf_k":
            return LinearGaussian(good.K, np.full(4, np.inf), good.Quu)
        return good


class KillingController(BuiltinHoldController):
    """Holds, and SIGKILLs the vehicle process while planning step ``kill_at``."""

    def __init__(self, pid: int, kill_at: int):
        super().__init__()
        self.pid, self.kill_at = pid, kill_at
        self.killed_at_s: float | None = None

    def policy(self, t_index: int, x: np.ndarray) -> LinearGaussian:
        if t_index == self.kill_at:
            os.kill(self.pid, signal.SIGKILL)
            self.killed_at_s = time.monotonic()
        return super().policy(t_index, x)


def resting_frame(vehicle: VehicleClient, steps: int = 40):
    """Answer frames with hover until a fresh HEARTBEAT arrives; that frame."""
    for _ in range(steps):
        frame = vehicle.next_frame()
        vehicle.send_rotor_speeds(frame.time_usec, np.full(4, HOVER_RAD_S))
        if frame.heartbeats:
            return frame
    raise AssertionError(f"no HEARTBEAT within {steps} frames")


def test_a_trainers_vehicle_waits_in_lockstep_however_long_its_controller_is_idle(tmp_path):
    """``--lockstep-silence 0`` (the trainer's vehicles, training/workers.py): 6 s without an
    answer, past the default 5 s, and the vehicle still waits at the same frame; the same seeds
    then fly the same episode, sensor noise included, as before the pause."""
    meta = RolloutMeta(condition=0, sample=0, iteration=1, world="cylinder", cost="hold")
    with running_vehicle(tmp_path, "--lockstep", "--lockstep-silence", "0", "--no-tlog") as proc, \
            VehicleClient.connect(proc.api_port, proc.system_id) as vehicle:

        def episode() -> Rollout:
            vehicle.drain()
            vehicle.set_parameter("SIM_SEED", 7, integer=True)
            return fly_episode(vehicle, BuiltinHoldController(), CYLINDER_START, 30,
                               np.random.default_rng(0), 1.0, meta)

        before = episode()
        waiting = vehicle.next_frame()
        time.sleep(6.0)
        vehicle.drain()
        vehicle.send_rotor_speeds(waiting.time_usec, np.zeros(4))
        resumed = vehicle.next_frame()
        assert resumed.time_usec == waiting.time_usec + 50_000, "no step meanwhile"
        vehicle.send_rotor_speeds(resumed.time_usec, np.zeros(4))
        after = episode()
    for name in ("x", "o", "u"):
        assert np.array_equal(getattr(before, name), getattr(after, name)), name


def test_hold_episode_stays_put_records_everything_and_lands(tmp_path):
    tlog = tmp_path / "gs.tlog"
    with running_vehicle(tmp_path, "--lockstep", "--no-tlog") as proc, \
            VehicleClient.connect(proc.api_port, proc.system_id, tlog_path=tlog) as vehicle:
        controller = BuiltinHoldController()
        meta = RolloutMeta(condition=1, sample=2, iteration=3, world="cylinder", cost="hold")
        rollout = fly_episode(vehicle, controller, CYLINDER_START, 60,
                              np.random.default_rng(0), 1.0, meta)
        assert not vehicle.state.armed, "the episode ends disarmed"
        after = resting_frame(vehicle)
        assert not after.armed and abs(after.x[2] - GROUND_DOWN_M) < 0.03, after.x[:3]
        stats = vehicle.stats
        assert stats.malformed == 0 and stats.incomplete_frames == 0, stats
        assert stats.skipped_frames == 0, "lockstep: never more than one frame outstanding"
    assert rollout.steps == 60 and rollout.complete and not rollout.crashed
    assert rollout.crash_text == ""
    shapes = {n: getattr(rollout, n).shape for n in ("t", "x", "o", "u", "K", "k", "Quu")}
    assert shapes == {"t": (60,), "x": (60, 13), "o": (60, 41), "u": (60, 4),
                      "K": (60, 4, 13), "k": (60, 4), "Quu": (60, 4, 4)}
    assert np.allclose(np.diff(rollout.t), 0.05), "one frame per control step"
    drift = np.linalg.norm(rollout.x[:, :3] - CYLINDER_START.p_ned_m, axis=1)
    assert drift.max() < 0.3, drift.max()
    assert np.allclose(rollout.x[0, :3], CYLINDER_START.p_ned_m, atol=0.02)
    # The fan sees the cylinder ahead: its surface is 4.5 m away, on the middle beams.
    ranges = rollout.o[:, :30]
    assert ranges.min() < 5.0 and np.all(ranges[:, 14:16] < 4.8), ranges[0]
    assert np.all(ranges[:, :5] == 5.0), "nothing to the left"
    assert np.allclose(rollout.o[:, 33], 1.0, atol=0.01), "level attitude, w >= 0"
    assert np.all(np.isfinite(rollout.u)) and not rollout.fallback.any()
    assert np.all((rollout.u >= 100) & (rollout.u <= 1100))
    assert np.all(rollout.K == 0) and np.allclose(rollout.u, rollout.k, atol=0.1)
    assert abs(rollout.u.mean() - HOVER_RAD_S) < 5.0
    assert (rollout.condition, rollout.sample, rollout.iteration) == (1, 2, 3)
    loaded = Rollout.load(rollout.save(tmp_path / "rollout.npz"))
    assert np.array_equal(loaded.x, rollout.x) and loaded.cost == "hold"
    # The ground station's own tlog holds what it received and what it sent.
    log = mavutil.mavlink_connection(str(tlog), dialect="common")
    kinds: dict[str, int] = {}
    while (msg := log.recv_match()) is not None:
        kinds[msg.get_type()] = kinds.get(msg.get_type(), 0) + 1
    assert kinds.get("ODOMETRY", 0) >= 60 and kinds.get("SET_ACTUATOR_CONTROL_TARGET", 0) >= 60
    assert kinds.get("COMMAND_LONG", 0) >= 4 and kinds.get("COMMAND_ACK", 0) >= 4


def test_a_failing_controller_never_sends_a_non_finite_command(tmp_path):
    with running_vehicle(tmp_path, "--lockstep", "--no-tlog") as proc, \
            VehicleClient.connect(proc.api_port, proc.system_id) as vehicle:
        rollout = fly_episode(vehicle, FaultyController(), CYLINDER_START, 45,
                              np.random.default_rng(1), 1.0)
        with pytest.raises(ValueError, match="finite"):
            vehicle.send_rotor_speeds(0, [np.nan, 800.0, 800.0, 800.0])
        texts = list(vehicle.recent_texts)
    assert rollout.steps == 45 and rollout.complete and not rollout.crashed
    expected = np.array([t % 15 in FaultyController.FAULTS for t in range(45)])
    assert np.array_equal(rollout.fallback, expected)
    assert np.all(np.isfinite(rollout.u))
    assert np.all(rollout.u[expected] == HOVER_RAD_S), "hover where the controller failed"
    assert np.all(rollout.k[expected] == HOVER_RAD_S) and np.all(rollout.K[expected] == 0)
    assert np.all(np.isfinite(rollout.K)) and np.all(np.isfinite(rollout.Quu))
    assert not any("non-finite" in t for t in texts), texts
    drift = np.linalg.norm(rollout.x[:, :3] - CYLINDER_START.p_ned_m, axis=1)
    assert drift.max() < 0.3


def test_flying_into_the_cylinder_is_a_crash_and_the_vehicle_is_reset(tmp_path):
    start = StartState((2.0, 0.0, -1.5), 0.0, (4.0, 0.0, 0.0))
    with running_vehicle(tmp_path, "--lockstep", "--no-tlog") as proc, \
            VehicleClient.connect(proc.api_port, proc.system_id) as vehicle:
        controller = ConstantController(HOVER_RAD_S)
        rollout = fly_episode(vehicle, controller, start, 60, np.random.default_rng(2), 0.0)
        after = resting_frame(vehicle)
    assert controller.started == [start]
    assert rollout.crashed and rollout.complete
    # 58 characters: two STATUSTEXT chunks, reassembled.
    assert re.fullmatch(r"CRASH: hit an obstacle at n=4\.\d\d e=-?0\.\d\d alt=1\.\d\d "
                        r"t=\d+\.\d\d s", rollout.crash_text), rollout.crash_text
    # 2.27 m from the nose to the surface at about 4 m/s: ~11 steps, well before 60.
    assert 8 <= rollout.steps <= 16, rollout.steps
    assert np.all(rollout.x[:, 0] < 4.3) and rollout.x[-1, 0] > 3.6, rollout.x[:, 0]
    assert np.all(rollout.u == HOVER_RAD_S), "noise scale 0 sends the mean"
    assert not after.armed and abs(after.x[2] - GROUND_DOWN_M) < 0.03, after.x[:3]
    assert np.allclose(after.x[:2], start.p_ned_m[:2], atol=0.05), "reset below the start"


class ModeSwitchingController(BuiltinHoldController):
    """Holds; at step ``switch_at`` a second ground station switches the vehicle to LOITER."""

    def __init__(self, gcs_port: int, system_id: int, switch_at: int):
        super().__init__()
        self.gcs_port, self.system_id, self.switch_at = gcs_port, system_id, switch_at

    def policy(self, t_index: int, x: np.ndarray) -> LinearGaussian:
        if t_index == self.switch_at:
            mav = mavlink.MAVLink(None, srcSystem=254, srcComponent=190)
            loiter = mavlink.MAVLink_command_long_message(
                self.system_id, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 4, 3, 0, 0, 0, 0)
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                s.sendto(loiter.pack(mav), ("127.0.0.1", self.gcs_port))
        return super().policy(t_index, x)


def test_leaving_offboard_ends_the_episode_incomplete_and_still_lands(tmp_path):
    with running_vehicle(tmp_path, "--lockstep", "--no-tlog") as proc, \
            VehicleClient.connect(proc.api_port, proc.system_id) as vehicle:
        controller = ModeSwitchingController(proc.gcs_local_port, proc.system_id, switch_at=10)
        rollout = fly_episode(vehicle, controller, CYLINDER_START, 100,
                              np.random.default_rng(5), 1.0)
        after = resting_frame(vehicle)
    assert not rollout.complete and not rollout.crashed
    # The switch is seen with the next HEARTBEAT (1 Hz of simulated time: within 20 steps).
    assert 11 <= rollout.steps <= 31, rollout.steps
    assert not after.armed and abs(after.x[2] - GROUND_DOWN_M) < 0.03, after.x[:3]


def test_a_vanishing_vehicle_ends_the_episode_incomplete_with_its_data(tmp_path):
    proc = start_vehicle(tmp_path, "--lockstep", "--no-tlog")
    try:
        with VehicleClient.connect(proc.api_port, proc.system_id) as vehicle:
            controller = KillingController(proc.pid, kill_at=20)
            rollout = fly_episode(vehicle, controller, CYLINDER_START, 100,
                                  np.random.default_rng(3), 1.0)
            ended_after_s = time.monotonic() - controller.killed_at_s
            with pytest.raises(VehicleLost, match="no datagram for 3"):
                vehicle.next_frame()
    finally:
        code = stop_vehicle(proc)
    assert code == -signal.SIGKILL
    assert not rollout.complete and not rollout.crashed
    assert rollout.steps == 21, "steps 0..20 were flown (20 answered just before the kill)"
    assert ended_after_s < 4.5, ended_after_s
    drift = np.linalg.norm(rollout.x[:, :3] - CYLINDER_START.p_ned_m, axis=1)
    assert drift.max() < 0.3 and np.all(np.isfinite(rollout.u))
    assert np.allclose(np.diff(rollout.t), 0.05)


def test_connect_without_a_vehicle_times_out_clearly():
    t0 = time.monotonic()
    with VehicleClient.bind(0, 1) as client, \
            pytest.raises(TimeoutError, match=f"no HEARTBEAT from system 1 .* port {client.port}"):
        client.wait_for_vehicle(0.5)
    assert time.monotonic() - t0 < 2.0


FLOOD = """
import socket, sys, time
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
deadline = time.monotonic() + 5.0
while time.monotonic() < deadline:
    for _ in range(50):
        s.sendto(bytes(20), ("127.0.0.1", int(sys.argv[1])))
"""
"""A process sending junk datagrams faster than a client drains them, for at most 5 s."""


def test_an_onboard_link_never_closes_a_frame_and_next_frame_times_out(tmp_path):
    """No ODOMETRY, no frame: a clear timeout, even while a flood of other datagrams arrives."""
    with running_vehicle(tmp_path, "--api-link", "onboard", "--speed", "1", "--no-tlog") as proc, \
            VehicleClient.connect(proc.api_port, proc.system_id) as vehicle:
        flood = subprocess.Popen([sys.executable, "-c", FLOOD, str(proc.api_port)])
        try:
            time.sleep(0.2)
            t0 = time.monotonic()
            with pytest.raises(VehicleTimeout, match="no frame before the timeout"):
                vehicle.next_frame(timeout_s=1.0)
            waited = time.monotonic() - t0
        finally:
            os.kill(flood.pid, signal.SIGKILL)
            flood.wait(5.0)
        assert vehicle.stats.datagrams > 100 and vehicle.stats.frames == 0
    assert 1.0 <= waited < 1.5, waited


def test_sampled_controls_have_the_covariance_of_quu_inverse():
    rng = np.random.default_rng(4)
    sigma = np.array([2.0, 5.0, 1.0, 3.0])
    a = rng.normal(size=(4, 4))
    rotation, _ = np.linalg.qr(a)
    cov = rotation @ np.diag(sigma**2) @ rotation.T
    policy = LinearGaussian(np.zeros((4, 13)), np.full(4, 600.0), np.linalg.inv(cov))
    x = np.zeros(13)
    u = np.array([sample_control(policy, x, rng.standard_normal(4), 0.5) for _ in range(20000)])
    assert np.allclose(u.mean(axis=0), 600.0, atol=0.1)
    assert np.allclose(np.cov(u.T), 0.25 * cov, rtol=0.1, atol=0.1)
    assert np.array_equal(sample_control(policy, x, rng.standard_normal(4), 0.0),
                          np.full(4, 600.0))
    wide = LinearGaussian(np.zeros((4, 13)), np.array([50.0, 2000.0, 500.0, math.inf]),
                          np.eye(4))
    with pytest.raises(ValueError, match="not finite"):
        sample_control(wide, x, np.zeros(4), 0.0)
    clipped = LinearGaussian(wide.K, np.array([50.0, 2000.0, 500.0, 700.0]), np.eye(4))
    assert np.array_equal(sample_control(clipped, x, np.zeros(4), 0.0), [100, 1100, 500, 700])


def test_the_client_drops_an_intruders_datagrams_unread_and_keeps_flying(tmp_path):
    x = np.zeros(13)
    x[6] = 1.0
    odometry = messages.build("ODOMETRY", messages.record(t_s=1.0, mocap_state=x))
    bad_crc = odometry.frame(0, 1, 1)[:-1] + bytes([odometry.frame(0, 1, 1)[-1] ^ 0xFF])
    foreign = odometry.frame(0, 7, 1)
    odometry = odometry.frame(0, 1, 1)
    datagrams = [os.urandom(300).replace(b"\xfd", b"\x00"), odometry[:40], bad_crc, foreign]
    with running_vehicle(tmp_path, "--lockstep", "--no-tlog") as proc, \
            VehicleClient.connect(proc.api_port, proc.system_id) as vehicle, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as intruder:
        frame = vehicle.next_frame()
        for datagram in datagrams:
            intruder.sendto(datagram, ("127.0.0.1", proc.api_port))
        stamps = []
        for _ in range(10):
            vehicle.send_rotor_speeds(frame.time_usec, np.full(4, HOVER_RAD_S))
            frame = vehicle.next_frame()
            stamps.append(frame.time_usec)
        stats = vehicle.stats
    assert stats.foreign_datagrams == len(datagrams), stats  # not the vehicle's address
    assert stats.malformed == 0 and stats.incomplete_frames == 0, stats
    assert np.all(np.diff(stamps) == 50_000), "every step still arrives, none invented"


def test_the_client_parser_counts_hostile_input_and_never_raises():
    """100,000 hostile datagrams straight into the client's frame walker (as from the
    vehicle's own address): random bytes, valid frames mutated, truncated, concatenated, from
    other systems; every one counted, none raises, and a real frame after them still reads."""
    rng = np.random.default_rng(5)
    x = np.zeros(13)
    x[6] = 1.0
    valid = [messages.build("ODOMETRY", messages.record(t_s=1.0, mocap_state=x)).frame(0, 1, 1),
             messages.build("OBSTACLE_DISTANCE", messages.record(
                 t_s=1.0, ranges_m=np.full(30, 2.0))).frame(1, 1, 1),
             messages.build("ATTITUDE_QUATERNION", messages.record(t_s=1.0)).frame(2, 1, 1),
             mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 0, 3).pack(
                 mavlink.MAVLink(None, srcSystem=1, srcComponent=1))]
    client = VehicleClient(socket.socket(socket.AF_INET, socket.SOCK_DGRAM), 1, 255, 190)
    try:
        for k in range(100_000):
            kind = k % 5
            if kind == 0:
                data = rng.bytes(int(rng.integers(1, 600)))
            else:
                data = bytearray(valid[int(rng.integers(len(valid)))])
                if kind == 1:
                    for _ in range(int(rng.integers(1, 6))):
                        data[int(rng.integers(len(data)))] = int(rng.integers(256))
                elif kind == 2:
                    data = data[:int(rng.integers(1, len(data)))]
                elif kind == 3:
                    data[1] = int(rng.integers(256))  # a lying length byte
                else:
                    data = data + rng.bytes(int(rng.integers(1, 40))) + data
                data = bytes(data)
            client._walk(data, ("127.0.0.1", 1))
        stats = client.stats
        assert stats.malformed > 10_000 and stats.decoded > 10_000, stats
        decoded = stats.decoded
        client._walk(valid[0], ("127.0.0.1", 1))
        assert client.stats.decoded == decoded + 1
    finally:
        client.close()


@pytest.mark.parametrize("msg_id", sorted(i for i in DECODED_IDS if i in (
    mavlink.MAVLINK_MSG_ID_ODOMETRY, mavlink.MAVLINK_MSG_ID_OBSTACLE_DISTANCE,
    mavlink.MAVLINK_MSG_ID_VISION_SPEED_ESTIMATE, mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION)))
def test_fast_decoder_matches_pymavlink(msg_id):
    rng = np.random.default_rng(msg_id)
    x = np.concatenate([rng.normal(size=6), [0.6, 0.0, 0.8, 0.0], rng.normal(size=3)])
    record = messages.record(t_s=3.25, mocap_state=x, ranges_m=rng.uniform(0.2, 6.0, size=30),
                             v_est_ned_m_s=rng.normal(size=3), q_est_wxyz=x[6:10],
                             gyro_frd_rad_s=x[10:13])
    frame = messages.build(messages.MESSAGE_NAMES[msg_id], record).frame(17, 1, 1)
    reference = mavlink.MAVLink(None).decode(bytearray(frame))
    fast = FastDecoder(type(reference)).decode(frame)
    for name in reference.fieldnames:
        ours, theirs = getattr(fast, name), getattr(reference, name)
        assert np.array_equal(np.asarray(ours), np.asarray(theirs), equal_nan=True), name
    with pytest.raises(ValueError, match="bad CRC"):
        FastDecoder(type(reference)).decode(frame[:-2] + bytes([frame[-2] ^ 1, frame[-1]]))


def test_rotor_speed_frame_is_what_pymavlink_packs():
    speeds = np.array([100.0, 793.7, 1100.0, 455.5])
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    mav.seq = 42
    expected = codec.actuator_control_target(123_450_000, speeds, 3).pack(mav)
    assert rotor_speed_frame(123_450_000, speeds, 3, 42, 255, 190) == expected
