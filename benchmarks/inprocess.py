"""In-process benchmarks: the vehicle's per-step work and the controllers' model, no MAVLink.

``physics_sensors`` times what ``SitlServer.tick`` spends on simulation for an offboard step
(one ``Vehicle.step`` over 0.05 s: 400 Hz RK4, 4 collision checks) plus ``Sensors.sample`` (the
30-beam laser fan, downward rangefinder, IMU, attitude, velocity, motion capture), with the
vehicle hovering under constant rotor targets, noise on. ``server_tick`` times the whole
``SitlServer.tick`` (physics, sensors, the telemetry kernel's frames, sendto on loopback);
``ulog_tick`` the same tick with the .tlogs written, of one vehicle whose blocks of ticks
alternate between writing its .ulg and not (its log detached, as --no-ulog runs), so that the
pair's ratio is what the ULog costs the step.
``model`` times ``model_step`` and ``model_step_jacobians`` at 20 and 4 substeps.
"""

from __future__ import annotations

import gc
import math
import socket
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from benchmarks.hover_controller import HoverController
from benchmarks.stats import Row
from flightstack.core import codec, messages, wire
from flightstack.core.codec import mavlink
from flightstack.core.dynamics import (
    jacobian,
    model_step,
    model_step_jacobians,
)
from flightstack.core.layout import CONTROL_PERIOD_S
from flightstack.core.modes import MAIN_OFFBOARD, MODE_FLAG_CUSTOM
from flightstack.core.params import QuadrotorParams, iris_plus
from flightstack.core.world import World
from flightstack.core.worlds import make_world
from flightstack.mavlink.inbox import MotorCommand
from flightstack.mavlink.telemetrykernel import TelemetryKernel
from flightstack.server import SitlConfig, SitlServer
from flightstack.sim.airframe import Vehicle
from flightstack.sim.sensors import NoiseStd, Sensors

HOVER_ALTITUDE_M = 1.5
"""Reset altitude of the hovering vehicle (the tasks' altitude)."""
HOME_ALT_M = 488.0
"""Home altitude AMSL for the barometer (PX4 SITL's default)."""
SECTION = "in-process (one core, no MAVLink)"
ULOG_BLOCK_STEPS = 50
"""Ticks per block of the .ulg pair (``ulog_tick``): with the .ulg, then without."""
ULOG_FLIGHT_S = 120.0
"""Issue N: the .ulg of a 120 s flight ..."""
ULOG_SIZE_TARGET_MB = 5.0
"""... is at most 5 MB ..."""
ULOG_TICK_TARGET = 1.05
"""... and writing it costs at most 5 % of SitlServer.tick (the tick with it over without)."""


@dataclass(frozen=True)
class InProcessConfig:
    """Sizes of the in-process measurements."""

    reps: int = 9
    """Repetitions of each measurement (the row's samples)."""
    steps: int = 1000
    """Control steps per repetition of the physics/sensors loops."""
    model_calls: int = 1000
    """Calls per repetition of model_step (model_step_jacobians at 20 substeps: a tenth)."""
    worlds: tuple[str, ...] = ("cylinder", "forest")
    """Worlds of the physics/sensors rows (make_world, seed 0)."""


def per_call_s(fn: Callable[[], object], calls: int) -> float:
    """Wall seconds per call of fn over ``calls`` back-to-back calls (time.perf_counter)."""
    t0 = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - t0) / calls


class HoverRig:
    """A vehicle released at hover altitude above a world's start, with its sensors.

    ``step()`` is one offboard control step as ``SitlServer.tick`` does it (``Vehicle.step``
    with the default 4 checks, then ``Sensors.sample`` with contact on).
    """

    def __init__(self, world: World, params: QuadrotorParams, seed: int = 0):
        self.world = world
        self.params = params
        self.vehicle = Vehicle(params, world)
        self.sensors = Sensors(np.random.default_rng(seed), NoiseStd(), HOME_ALT_M)
        self.target = self.vehicle.targets(np.full(4, params.hover_speed_rad_s),
                                           params.min_speed_rad_s)
        self.t_s = 0.0
        self.reset()

    def reset(self) -> None:
        """Back to hover altitude above the start, released."""
        start = self.world.start
        self.vehicle.reset([start.north_m, start.east_m, -HOVER_ALTITUDE_M],
                           math.radians(start.yaw_deg))
        self.vehicle.release()

    def physics(self) -> None:
        """Vehicle.step alone (offboard: one call per control period)."""
        self.vehicle.step(self.target, False)
        self.t_s += CONTROL_PERIOD_S

    def sample(self) -> None:
        """Sensors.sample alone, at the current state."""
        v = self.vehicle
        self.sensors.sample(self.t_s, v.s, self.target, v.packed, self.world, True)

    def step(self) -> None:
        """Physics then sensors: the simulation part of one tick."""
        self.physics()
        self.sample()

    def check_flying(self, what: str) -> None:
        """Raise if the vehicle crashed or drifted: the measurement would not be of flight."""
        v = self.vehicle
        if v.crashed or v.held or not v.airborne or abs(v.s[2] + HOVER_ALTITUDE_M) > 0.5:
            raise RuntimeError(f"{what}: vehicle not hovering (crashed={v.crashed}, "
                               f"reason={v.crash_reason!r}, z={v.s[2]:.2f} m)")


def physics_sensors(config: InProcessConfig, params: QuadrotorParams) -> list[Row]:
    """Rows: steps/s and real-time factor of physics+sensors per world, then each alone."""
    rows: list[Row] = []
    for name in config.worlds:
        rig = HoverRig(make_world(name, 0), params)
        for _ in range(50):  # compile or load the numba caches, settle the rotors
            rig.step()
        both, physics, sample = [], [], []
        for _ in range(config.reps):
            rig.reset()
            gc.collect()
            both.append(per_call_s(rig.step, config.steps))
            rig.check_flying(f"{name} physics+sensors")
            physics.append(per_call_s(rig.physics, config.steps))
            rig.check_flying(f"{name} Vehicle.step")
            sample.append(per_call_s(rig.sample, config.steps))
        rows += [
            Row(f"physics+sensors {name}: steps/s", "steps/s", [1.0 / t for t in both],
                section=SECTION, note="Vehicle.step + Sensors.sample per 0.05 s step, hovering "
                f"at {HOVER_ALTITUDE_M} m above the start, hover rotor targets, NoiseStd()"),
            Row(f"physics+sensors {name}: real-time factor", "x",
                [CONTROL_PERIOD_S / t for t in both], target=1000.0, section=SECTION,
                note="simulated s per wall s of the same loop, one core"),
            Row(f"Vehicle.step {name}", "µs/call", [t * 1e6 for t in physics], section=SECTION,
                note="offboard: one call per 0.05 s, 20 RK4 substeps (400 Hz), 4 collision "
                "checks, one compiled kernel"),
            Row(f"Sensors.sample {name}", "µs/call", [t * 1e6 for t in sample],
                section=SECTION, note="30-beam fan, rangefinder, IMU, attitude, velocity, "
                "mocap"),
        ]
    return rows


def model(config: InProcessConfig, params: QuadrotorParams) -> list[Row]:
    """Rows: model_step and model_step_jacobians per call at 20 and 4 substeps."""
    p = params.packed()
    x = np.zeros(13)
    x[2] = -HOVER_ALTITUDE_M
    x[6] = 1.0
    u = np.full(4, params.hover_speed_rad_s)
    s = np.zeros(17)
    s[:13] = x
    s[13:] = u
    a = np.empty((17, 17))
    jacobian(s, u, p, False, a)
    samples = []
    for _ in range(config.reps):
        samples.append(per_call_s(lambda: jacobian(s, u, p, False, a), config.model_calls) * 1e6)
    rows = [Row("dynamics.jacobian (17x17 A)", "µs/call", samples, section=SECTION,
                note="the continuous Jacobian; model_step_jacobians calls it 4 times per RK4 "
                "substep")]
    cases = [("model_step", model_step, 1), ("model_step_jacobians", model_step_jacobians, 20)]
    for substeps in (20, 4):
        for name, fn, divisor in cases:
            calls = max(10, config.model_calls * substeps // (20 * divisor))

            def call(fn=fn, substeps=substeps):
                return fn(x, u, p, CONTROL_PERIOD_S, substeps)

            for _ in range(3):
                call()
            samples = []
            for _ in range(config.reps):
                gc.collect()
                samples.append(per_call_s(call, calls) * 1e6)
            rows.append(Row(f"{name} {substeps} substeps", "µs/call", samples, section=SECTION,
                            note="one 0.05 s step of the MPC's 13-D model at hover"))
    return rows


def _hovering(server: SitlServer, command: tuple[float, ...]) -> Callable[[], None]:
    """The server armed in OFFBOARD hovering at motor level; its tick with the step's motor
    command put in the inbox first."""
    server.reset_episode([0.0, 0.0, -HOVER_ALTITUDE_M], 0.0)
    server.inbox.put(MotorCommand(command, codec.time_usec(server.t_s), "api"))
    server.drain()
    for result in (server.command(mavlink.MAV_CMD_DO_SET_MODE, MODE_FLAG_CUSTOM, MAIN_OFFBOARD),
                   server.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)):
        if result.reason:
            raise RuntimeError(f"in-process server: {result.reason}")

    def tick():
        server.inbox.put(MotorCommand(command, codec.time_usec(server.t_s), "api"))
        server.tick()

    return tick


def _hover_command() -> tuple[float, ...]:
    """The motor command that holds hover."""
    return tuple(codec.command_from_rotor_speed(
        np.full(4, iris_plus().hover_speed_rad_s)).tolist())


def _sinks() -> list[socket.socket]:
    """Two bound sockets nobody reads: the links' remote ends."""
    sinks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
    for s in sinks:
        s.bind(("127.0.0.1", 0))
    return sinks


def _config(sinks: list[socket.socket], log_dir: Path | None) -> SitlConfig:
    """A lockstep vehicle's config sending to the sinks."""
    return SitlConfig(lockstep=True, log_dir=log_dir, gcs_local_port=0,
                      gcs_remote_port=sinks[0].getsockname()[1], api_local_port=0,
                      api_remote_port=sinks[1].getsockname()[1])


def ulog_tick(config: InProcessConfig) -> list[Row]:
    """Rows: SitlServer.tick as ``server_tick`` times it but with the .tlogs written, with the
    .ulg and without (``mpcgps sitl --no-ulog``): one vehicle, each repetition's steps in
    blocks of ULOG_BLOCK_STEPS, its log attached and detached by turns (which goes first
    too), so that both sides share the vehicle, its memory and the machine's load. (Two
    vehicles, one of each, were not alike: with neither writing a .ulg, the pair's first
    was 0.3 to 0.8 µs a tick slower than the second.)"""
    sinks = _sinks()
    command = _hover_command()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            samples, logged_s = _ulog_pair(config, sinks, command, Path(tmp))
            ulg_bytes = sum(p.stat().st_size for p in Path(tmp).glob("*.ulg"))
    finally:
        for s in sinks:
            s.close()
    note = ("SitlServer.tick as above, the .tlogs written; one vehicle's blocks of "
            f"{ULOG_BLOCK_STEPS} ticks alternate with its .ulg and without")
    return [Row("SitlServer.tick, .tlog + .ulg", "µs/call", samples[True], section=SECTION,
                higher_is_better=False, note=note),
            Row("SitlServer.tick, .tlog, --no-ulog", "µs/call", samples[False],
                section=SECTION, higher_is_better=False, note=note),
            Row("the .ulg of 120 s of flight", "MB",
                [ulg_bytes / logged_s * ULOG_FLIGHT_S / 1e6], target=ULOG_SIZE_TARGET_MB,
                higher_is_better=False, section=SECTION,
                note=f"the .ulg ({logged_s:.0f} s of hovering logged, every topic) scaled to "
                     f"{ULOG_FLIGHT_S:g} s")]


def _ulog_pair(config: InProcessConfig, sinks: list[socket.socket], command,
               tmp: Path) -> tuple[dict[bool, list[float]], float]:
    """ulog_tick's measurement: (µs per tick per repetition, by whether the .ulg was written;
    the vehicle time it logged)."""
    with SitlServer(_config(sinks, tmp)) as server:
        log = server.flight_log
        tick = _hovering(server, command)
        for _ in range(50):
            tick()
        samples: dict[bool, list[float]] = {True: [], False: []}
        blocks = max(1, config.steps // ULOG_BLOCK_STEPS)
        logged_s = 50 * CONTROL_PERIOD_S
        for _ in range(config.reps):
            gc.collect()
            spent = {True: 0.0, False: 0.0}
            for block in range(blocks):
                for ulog in ((True, False) if block % 2 == 0 else (False, True)):
                    server.flight_log = log if ulog else None
                    spent[ulog] += per_call_s(tick, ULOG_BLOCK_STEPS)
            logged_s += blocks * ULOG_BLOCK_STEPS * CONTROL_PERIOD_S
            for ulog, s_per_tick in spent.items():
                samples[ulog].append(s_per_tick / blocks * 1e6)
        server.flight_log = log
        if server.vehicle.crashed or abs(server.vehicle.s[2] + HOVER_ALTITUDE_M) > 0.5:
            raise RuntimeError("in-process server: vehicle not hovering")
        return samples, logged_s


def server_tick(config: InProcessConfig) -> list[Row]:
    """Rows: SitlServer.tick in-process, armed in OFFBOARD hovering, instrumented API link;
    and building + framing the step's API frame alone.

    The links send to sockets nobody reads (the kernel drops what overflows), so the tick is
    the vehicle's own work per lockstep step: the motor command drained from the inbox,
    commander and flight control, physics, sensors, telemetry of both links, packing and
    sendto, without receiving and decoding the command or waiting for it.
    """
    sinks = _sinks()
    try:
        with SitlServer(_config(sinks, None)) as server:
            tick = _hovering(server, _hover_command())
            link = server.api
            record = server.status_record()
            kernel = TelemetryKernel(wire.INSTRUMENTED_FRAME)

            def frame():
                kernel.encode(wire.INSTRUMENTED_FRAME, record, link.mav)

            def frame_by_builders():
                for name in wire.INSTRUMENTED_FRAME:
                    link.pack(messages.build(name, record))

            controller = HoverController(sinks[1])
            controller.vehicle_addr = sinks[1].getsockname()
            datagram = b"".join(link.pack(messages.build(name, record))
                                for name in wire.INSTRUMENTED_FRAME)

            def control(parse):
                controller.last_stamp = None
                controller.answer(controller.scan(datagram, parse))

            for _ in range(50):
                tick()
                frame()
                frame_by_builders()
                control("lazy")
                control("full")
            ticks, frames, built_frames = [], [], []
            controls = {"lazy": [], "full": []}
            for _ in range(config.reps):
                gc.collect()
                ticks.append(per_call_s(tick, config.steps) * 1e6)
                frames.append(per_call_s(frame, config.steps) * 1e6)
                built_frames.append(per_call_s(frame_by_builders, config.steps) * 1e6)
                for parse, samples in controls.items():
                    samples.append(per_call_s(lambda p=parse: control(p), config.steps) * 1e6)
            if server.vehicle.crashed or abs(server.vehicle.s[2] + HOVER_ALTITUDE_M) > 0.5:
                raise RuntimeError("in-process server: vehicle not hovering")
    finally:
        for s in sinks:
            s.close()
    return [
        Row("SitlServer.tick (cylinder, offboard hover)", "µs/call", ticks, target=90.0,
            higher_is_better=False, section=SECTION,
            note="the whole lockstep step in-process: the motor command from the inbox, "
            "commander, flight control, physics, sensors, telemetry "
            "of both links, pack, sendto to an idle socket; no receive, no wait"),
        Row("  API frame: the telemetry kernel", "µs/step", frames, section=SECTION,
            note=f"the {len(wire.INSTRUMENTED_FRAME)} messages of the instrumented frame "
            "(docs/design.md §3), encoded and framed as the tick does, not sent"),
        Row("  API frame: messages.build + Link.pack", "µs/step", built_frames,
            section=SECTION, note="the same messages built one by one by the message "
            "table's Python builders (pymavlink's packing), framed by codec.frame_v2"),
        *(Row(f"hover controller work, hot, {parse} parse", "µs/step", samples,
              section=SECTION, note="benchmarks.hover_controller on one frame datagram in a "
              "tight loop: parse, build, pack, sendto (what 'controller busy' is in the loop)")
          for parse, samples in controls.items()),
    ]


def run(config: InProcessConfig) -> list[Row]:
    """All in-process rows."""
    params = iris_plus()
    return (physics_sensors(config, params) + server_tick(config) + ulog_tick(config)
            + model(config, params))
