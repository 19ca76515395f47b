"""A minimal lockstep controller process: answers every frame with the hover command.

Run by ``benchmarks.closed_loop`` (``python -m benchmarks.hover_controller``). It binds the
vehicle's API remote port on 127.0.0.1 (a free port, printed as ``READY <port>``), and for
every frame the vehicle publishes (docs/design.md §3; in instrumented mode ODOMETRY closes it) sends
SET_ACTUATOR_CONTROL_TARGET, group 0, controls[0..3] = (w_hover - 100) / 1000, time_usec = the
frame's stamp, back to the vehicle. It measures, per step, with time.perf_counter_ns:

- period: ODOMETRY of frame k received -> ODOMETRY of frame k+1 received;
- round trip: command k sent -> ODOMETRY of frame k+1 received (the vehicle's side: wake-up,
  receive, parse, tick, publish, and the loopback in both directions);
- controller: ODOMETRY k received -> command k sent (decode, build, pack, sendto).

Parse modes: ``lazy`` reads each frame's message id from the MAVLink 2 header bytes and decodes
only ODOMETRY (plus the rare HEARTBEAT, COMMAND_ACK, STATUSTEXT) with pymavlink's
``MAVLink.decode``; ``full`` runs pymavlink's ``parse_buffer`` over every datagram, as a
mavutil-based client does. Phases (``--phases disarmed:lazy,armed:lazy``): ``disarmed`` answers
the vehicle resting on the ground, disarmed; ``armed`` first resets it into the air (MAV_CMD_USER_1
31010), switches to OFFBOARD and arms, then hovers open loop (the float32 command drifts by
centimetres over a measurement, so each starts with its own reset). Wait modes: ``block``
sleeps in recvfrom, ``spin`` polls without sleeping. The repetitions go round-robin over the
phases, each after a reset into its state (``disarmed``: reset onto the ground) and a warm-up.
At the end one JSON line with the measurements goes to stdout.
"""

from __future__ import annotations

import argparse
import json
import math
import socket
import statistics
import sys
import time

from flightstack.core import codec, modes, wire
from flightstack.core.codec import mavlink
from flightstack.core.params import iris_plus

HOVER_DOWN_M = -1.5
"""Reset position down (m) for the armed phase."""
FIRST_FRAME_TIMEOUT_S = 30.0
"""Wait for the vehicle's first frame (its start-up, numba cache loading)."""
FRAME_TIMEOUT_S = 5.0
"""Wait for any later frame (lockstep answers in milliseconds)."""
LAZY_DECODED = frozenset((mavlink.MAVLINK_MSG_ID_ODOMETRY, mavlink.MAVLINK_MSG_ID_HEARTBEAT,
                          mavlink.MAVLINK_MSG_ID_COMMAND_ACK, mavlink.MAVLINK_MSG_ID_STATUSTEXT))
"""Message ids the lazy parser decodes; every other frame is skipped by its header."""
STATES = ("disarmed", "armed")
PARSES = ("lazy", "full")
WAITS = ("block", "spin")


class BenchmarkError(RuntimeError):
    """The vehicle did not behave as the benchmark needs."""


class HoverController:
    """Lockstep answers on one UDP socket; keeps the latest ODOMETRY, HEARTBEAT, acks."""

    def __init__(self, sock: socket.socket, system_id: int = 1):
        self.sock = sock
        self.system_id = system_id
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=195)
        self.mav.robust_parsing = True
        self.rotor_speed_rad_s = [iris_plus().hover_speed_rad_s] * 4
        self.vehicle_addr: tuple[str, int] | None = None
        self.last_stamp: int | None = None
        self.odometry = None
        self.heartbeat = None
        self.acks: dict[int, int] = {}
        self.texts: list[str] = []
        self.busy_ns = 0
        self.datagrams = 0
        self.wait = "block"

    # ---- receiving ---------------------------------------------------------------------------

    def _handle(self, msg) -> int | None:
        """Keep what matters of one decoded message; the stamp if it closes a new frame."""
        msg_id = msg.get_msgId()
        if msg_id == mavlink.MAVLINK_MSG_ID_ODOMETRY:
            self.odometry = msg
            if msg.time_usec != self.last_stamp:
                return msg.time_usec
        elif msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT and msg.get_srcComponent() == 1:
            self.heartbeat = msg
        elif msg_id == mavlink.MAVLINK_MSG_ID_COMMAND_ACK:
            self.acks[msg.command] = msg.result
        elif msg_id == mavlink.MAVLINK_MSG_ID_STATUSTEXT:
            self.texts.append(msg.text)
        return None

    def _lazy(self, data: bytes) -> int | None:
        """Walk the MAVLink 2 headers (wire.scan); decode only LAZY_DECODED ids."""
        stamp = None
        i, n = 0, len(data)
        while i < n:
            kind, start, end, msg_id = wire.scan(data, i)
            if kind == wire.FRAME and msg_id in LAZY_DECODED:
                found = self._handle(self.mav.decode(bytearray(data[start:end])))
                stamp = found if found is not None else stamp
            i = end
        return stamp

    def _full(self, data: bytes) -> int | None:
        """pymavlink's parser over the whole datagram."""
        stamp = None
        for msg in self.mav.parse_buffer(data) or []:
            if msg.get_type() != "BAD_DATA":
                found = self._handle(msg)
                stamp = found if found is not None else stamp
        return stamp

    def scan(self, data: bytes, parse: str) -> int | None:
        """Handle one datagram; the stamp of the new frame it closes, if any."""
        return self._lazy(data) if parse == "lazy" else self._full(data)

    def wait_frame(self, parse: str, timeout_s: float = FRAME_TIMEOUT_S) -> tuple[int, int]:
        """Receive until a new frame closes: (its stamp, perf_counter_ns at its arrival)."""
        while True:
            data, addr = self._receive(timeout_s)
            t_ns = time.perf_counter_ns()
            self.datagrams += 1
            self.vehicle_addr = addr
            stamp = self.scan(data, parse)
            self.busy_ns += time.perf_counter_ns() - t_ns
            if stamp is not None:
                return stamp, t_ns

    def _receive(self, timeout_s: float) -> tuple[bytes, tuple[str, int]]:
        """One datagram: blocking in recvfrom, or (``spin``) polling without sleeping."""
        if self.wait == "block":
            self.sock.settimeout(timeout_s)
            try:
                return self.sock.recvfrom(65535)
            except TimeoutError as exc:
                raise BenchmarkError(f"no frame from the vehicle within {timeout_s} s") from exc
        self.sock.setblocking(False)
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                return self.sock.recvfrom(65535)
            except BlockingIOError:
                if time.monotonic() > deadline:
                    raise BenchmarkError(
                        f"no frame from the vehicle within {timeout_s} s") from None

    # ---- sending -----------------------------------------------------------------------------

    def answer(self, stamp: int) -> int:
        """The hover motor command for the frame stamped ``stamp``; perf_counter_ns after it."""
        t0 = time.perf_counter_ns()
        msg = codec.actuator_control_target(stamp, self.rotor_speed_rad_s, self.system_id)
        self.sock.sendto(msg.pack(self.mav), self.vehicle_addr)
        self.last_stamp = stamp
        t1 = time.perf_counter_ns()
        self.busy_ns += t1 - t0
        return t1

    def command(self, cmd: int, *params: float) -> None:
        """COMMAND_LONG to the vehicle's component 1 (acknowledged in a later frame)."""
        p = list(params) + [0.0] * (7 - len(params))
        self.acks.pop(cmd, None)
        msg = mavlink.MAVLink_command_long_message(self.system_id, 1, cmd, 0, *p)
        self.sock.sendto(msg.pack(self.mav), self.vehicle_addr)

    def step(self, parse: str) -> None:
        """One unmeasured lockstep step."""
        stamp, _ = self.wait_frame(parse)
        self.answer(stamp)

    # ---- episode -----------------------------------------------------------------------------

    def _commands(self, parse: str, commands) -> None:
        """Send each COMMAND_LONG with a step's answer; each must be accepted within 5 steps."""
        for cmd, params in commands:
            stamp, _ = self.wait_frame(parse)
            self.command(cmd, *params)
            self.answer(stamp)
            for _ in range(5):
                if cmd in self.acks:
                    break
                self.step(parse)
            result = self.acks.get(cmd)
            if result != mavlink.MAV_RESULT_ACCEPTED:
                raise BenchmarkError(f"command {cmd} answered {result}; texts: {self.texts[-3:]}")

    def land_disarmed(self, parse: str) -> None:
        """Reset onto the ground at the origin: resting, disarmed."""
        self._commands(parse, [(codec.MAV_CMD_RESET, (0.0, 0.0, 0.0, 0.0, math.nan, math.nan,
                                                math.nan))])

    def take_off_offboard(self, parse: str) -> None:
        """Reset into the air, OFFBOARD, arm: each command one step apart, each acknowledged."""
        self.heartbeat = None
        self._commands(parse, [
            (codec.MAV_CMD_RESET, (0.0, 0.0, HOVER_DOWN_M, 0.0, math.nan, math.nan, math.nan)),
            (mavlink.MAV_CMD_DO_SET_MODE, (1.0, 6.0, 0.0)),
            (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0, 0.0)),
        ])
        for _ in range(25):  # at least one HEARTBEAT (1 Hz of simulated time) after arming
            self.step(parse)
        self.check_hovering()

    def check_resting(self) -> None:
        """Raise unless disarmed on the ground."""
        hb, odo = self.heartbeat, self.odometry
        if hb is None or hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED:
            raise BenchmarkError(f"vehicle not disarmed (heartbeat {hb})")
        if odo is None or abs(odo.z) > 0.2:
            raise BenchmarkError(f"vehicle not on the ground: ODOMETRY {odo}")

    def check_hovering(self) -> None:
        """Raise unless armed in OFFBOARD near the hover altitude."""
        hb, odo = self.heartbeat, self.odometry
        armed = hb is not None and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        offboard = hb is not None and modes.mode_from_custom(hb.custom_mode)[0] == \
            modes.MAIN_OFFBOARD
        if not (armed and offboard):
            raise BenchmarkError(f"vehicle not armed in OFFBOARD (heartbeat {hb}); "
                                 f"texts: {self.texts[-3:]}")
        if odo is None or abs(odo.z - HOVER_DOWN_M) > 0.3:
            raise BenchmarkError(f"vehicle not hovering: ODOMETRY {odo}")

    # ---- measurement -------------------------------------------------------------------------

    def measure(self, parse: str, steps: int) -> dict:
        """``steps`` measured lockstep steps: summary of period, round trip, controller time."""
        recv = [0] * (steps + 1)
        sent = [0] * (steps + 1)
        busy0, datagrams0, cpu0 = self.busy_ns, self.datagrams, time.process_time_ns()
        for j in range(steps + 1):
            stamp, recv[j] = self.wait_frame(parse)
            if j < steps:
                sent[j] = self.answer(stamp)
        busy_ns = self.busy_ns - busy0
        cpu_ns = time.process_time_ns() - cpu0
        datagrams = self.datagrams - datagrams0
        self.answer(stamp)
        period = [(recv[j + 1] - recv[j]) / 1e3 for j in range(steps)]
        round_trip = [(recv[j + 1] - sent[j]) / 1e3 for j in range(steps)]
        controller = [(sent[j] - recv[j]) / 1e3 for j in range(steps)]
        wall_s = (recv[steps] - recv[0]) / 1e9
        return {
            "steps": steps,
            "wall_s": wall_s,
            "real_time_factor": steps * 0.05 / wall_s,
            "period_us_median": statistics.median(period),
            "round_trip_us_median": statistics.median(round_trip),
            "round_trip_us_p99": statistics.quantiles(round_trip, n=100)[98],
            "controller_us_median": statistics.median(controller),
            "controller_busy_us_per_step": busy_ns / 1e3 / steps,
            "controller_cpu_us_per_step": cpu_ns / 1e3 / steps,
            "datagrams_per_step": datagrams / steps,
        }


def parse_phases(text: str) -> list[tuple[str, str, str]]:
    """'armed:lazy:spin,...' -> [(state, parse, wait)]; wait defaults to 'block'."""
    phases = []
    for item in text.split(","):
        fields = item.split(":")
        if len(fields) == 2:
            fields.append("block")
        if (len(fields) != 3 or fields[0] not in STATES or fields[1] not in PARSES
                or fields[2] not in WAITS):
            raise ValueError(f"bad phase {item!r}: expected STATE:PARSE[:WAIT] with STATE in "
                             f"{STATES}, PARSE in {PARSES}, WAIT in {WAITS}")
        phases.append(tuple(fields))
    return phases


def run(args: argparse.Namespace, sock: socket.socket) -> dict:
    """Repetitions round-robin over the phases (so that a change of the machine's load touches
    every phase alike); each measurement after a reset into its state and a warm-up."""
    ctl = HoverController(sock, args.system_id)
    phases = parse_phases(args.phases)
    stamp, _ = ctl.wait_frame(phases[0][1], FIRST_FRAME_TIMEOUT_S)
    ctl.answer(stamp)
    reps: list[list[dict]] = [[] for _ in phases]
    for _ in range(args.reps):
        for i, (state, parse, wait) in enumerate(phases):
            ctl.wait = wait
            if state == "armed":  # afresh each time: the open-loop hover drifts slowly
                ctl.take_off_offboard(parse)
            else:
                ctl.heartbeat = None
                ctl.land_disarmed(parse)
            for _ in range(max(args.warmup, 25)):  # a HEARTBEAT comes every 20 steps
                ctl.step(parse)
            reps[i].append(ctl.measure(parse, args.steps))
            if state == "armed":
                ctl.check_hovering()
            else:
                ctl.check_resting()
    out = [{"state": state, "parse": parse, "wait": wait, "reps": r}
           for (state, parse, wait), r in zip(phases, reps, strict=True)]
    return {"phases": out, "vehicle_steps": ctl.last_stamp // 50_000, "texts": ctl.texts[-10:]}


def main(argv: list[str] | None = None) -> int:
    """Bind, announce the port, serve the phases, print the JSON result."""
    p = argparse.ArgumentParser(prog="python -m benchmarks.hover_controller",
                                description=__doc__.split("\n", 1)[0])
    p.add_argument("--phases", default="disarmed:lazy,armed:lazy",
                   help="comma-separated STATE:PARSE[:WAIT]: STATE disarmed|armed, "
                   "PARSE lazy|full, WAIT block|spin (default block)")
    p.add_argument("--warmup", type=int, default=100, help="unmeasured steps per phase")
    p.add_argument("--steps", type=int, default=2000, help="steps per measurement")
    p.add_argument("--reps", type=int, default=5, help="measurements per phase")
    p.add_argument("--system-id", type=int, default=1, help="the vehicle's system id")
    args = p.parse_args(argv)
    try:
        parse_phases(args.phases)
    except ValueError as exc:
        p.error(str(exc))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    sock.bind(("127.0.0.1", 0))
    print(f"READY {sock.getsockname()[1]}", flush=True)
    try:
        result = run(args, sock)
        code = 0
    except BenchmarkError as exc:
        result, code = {"error": str(exc)}, 1
    finally:
        sock.close()
    print(json.dumps(result), flush=True)
    return code


if __name__ == "__main__":
    sys.exit(main())
