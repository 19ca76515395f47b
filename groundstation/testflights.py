"""``mpcgps evaluate``: the paper's test protocol (§V-D) for a deployed policy, over MAVLink.

``mpcgps evaluate --policy F --world forest|winding-hallway|FILE [--flights 20]
[--max-duration 120] [--model-error E] [--sensor-noise S] [--split test|validation]
[--seed S] [--out DIR] [--jobs J] [--resume]``

Each flight: a fresh world (world seed ``first + i`` of the ``--split`` seed range,
flightstack/core/splits.py, or ``--seed S`` + i; a world file is flown as it is), a vehicle
process in ``onboard`` mode and lockstep, the world's start placed in the air at the task's
altitude and velocity by the evaluator (MAV_CMD_USER_1 on the GCS link, simulation only), then
the onboard deploy process with ``--takeover``, flying until its flight ends or
``--max-duration`` of simulated time. How the flight ended, its duration and its progress along
the task are groundstation/outcome.py's: the first of a crash, the watchdog's LAND, leaving
OFFBOARD, a stall or the cap, and nothing after it is credited. A flight that reaches the cap
counts the full duration (censored, as in the paper's protocol). ``--jobs J`` flies J flights
at once, as instances ``instance`` .. ``instance + J - 1`` (system ids 1 + i; every vehicle on
ports the OS picks, flightstack/launch.py); the flights and their figures are the same as one
at a time (each has its own world, vehicle and seed).

Each finished flight is recorded at once in ``DIR/flight_NN.json``; ``--resume`` reads back
the flights recorded there for the same policy file, world, seed, start, model error, noise
and duration, and flies only the others (an evaluation killed halfway loses at most the
flights in the air). Without ``--resume`` whatever an earlier evaluation left in DIR is
removed first, so a folder never mixes two evaluations.

Output in DIR: a table per flight with the mean, per-flight std and 95 % interval of the
duration and the progress (flightstack/core/intervals.py), ``evaluation.json`` (the seed
range flown, and per flight its ending, duration, progress, along-task speed share, path
length, sink rate and altitude range, from the GCS link's telemetry: groundstation/flighttrack.py),
the vehicles' ``.tlog``s, each flight's deploy timing JSON, a PNG per flight of its path,
altitude and speed, and ``report.html``: every flight in its world in 3-D, with its altitude,
speed and nearest obstacle against time (groundstation/report).
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import shutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from queue import SimpleQueue

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from flightstack.autopilot.paramtable import ParameterTable, param_specs  # noqa: E402
from flightstack.core import (
    codec,
    signing,  # noqa: E402
)
from flightstack.core.commandprotocol import command  # noqa: E402
from flightstack.core.errors import ConfigError  # noqa: E402
from flightstack.core.files import atomic_write  # noqa: E402
from flightstack.core.intervals import flights_estimate  # noqa: E402
from flightstack.core.provenance import provenance  # noqa: E402
from flightstack.core.registry import WORLDS  # noqa: E402
from flightstack.core.scenario import Scenario  # noqa: E402
from flightstack.core.splits import FLIGHT_SPLITS, range_of  # noqa: E402
from flightstack.core.world import World  # noqa: E402
from flightstack.core.worldfile import save_world  # noqa: E402
from flightstack.launch import LaunchedVehicle, last_line, launch_vehicle  # noqa: E402
from flightstack.processes import die_with_parent  # noqa: E402
from groundstation.conditions import conditions  # noqa: E402
from groundstation.episode import StartState  # noqa: E402
from groundstation.flighttrack import Track, height_trend_text, read_track  # noqa: E402
from groundstation.outcome import CRASH_ENDINGS, ENDINGS, outcome  # noqa: E402

log = logging.getLogger(__name__)

START_ALTITUDE_M = 1.5
"""Height of the start above the ground: the training conditions' (groundstation.conditions)."""
HEARTBEAT_TIMEOUT_S = 60.0
"""A fresh vehicle must send its first HEARTBEAT within this (numba loads its cache)."""
VEHICLE_LOG = "vehicle.log"
"""The vehicle process's log, beside its tlogs."""
VEHICLE_WORLD = "world.json"
"""The world file the vehicle flies, beside its tlogs: the evaluator's own world of the
flight, so a world registered only in this process reaches the vehicle too."""
ACK_TIMEOUT_S = 10.0
"""A fresh vehicle must acknowledge the reset within this."""
WALL_PER_SIM_S = 2.0
"""Wall-clock allowance per simulated second before a flight is abandoned (lockstep runs
many times faster than real time; this only catches a hung process)."""
PROTOCOL = "mpcgps-testflight/2"
"""The test protocol's version, part of every flight's record key: a record of another
version (other endings, another duration rule) is flown again."""
OUTPUTS = ("flight_*.json", "flight_*.png", "flight_*_deploy.json", "evaluation.json",
           "robustness.json", "*.png")
"""What an evaluation writes in its folder (besides tlogs/): cleared before a new one."""


@dataclass(frozen=True)
class EvaluationConfig:
    """One evaluation: a policy, its scenario, how many flights."""

    policy: Path
    scenario: Scenario
    """The world flown (a fresh one per flight if it is seeded), the vehicle's model error and
    sensor noise, the worlds' seed range ('test' for reported figures, 'validation' for a
    design's screening), and the task whose conditions the flights start from (None: the
    world's start; flight i from condition i, to compare with the in-process flights of
    training): resolved once from the command line (flightstack/core/scenario.py)."""
    flights: int = 20
    max_duration_s: float = 120.0
    seed: int | None = None
    """World seed of flight 0 (flight i: seed + i); None: the first seed of ``split``."""
    out: Path = Path("runs/evaluation")
    instance: int = 0
    """Instance of the vehicle: its system id is 1 + instance (its ports the OS picks)."""
    jobs: int = 1
    """Flights in the air at once, on instances instance .. instance + jobs - 1."""
    resume: bool = False
    """Read back the flights already recorded in out for this evaluation (module docstring)."""
    signing_key: Path | None = None
    """MAVLink 2 signing key file given to every vehicle and deploy process (None: none)."""

    @property
    def first_seed(self) -> int:
        """World seed of flight 0."""
        return self.scenario.split.first if self.seed is None else self.seed

    @property
    def starts(self) -> str:
        """The name of the task the flights start from ('' for the world's start)."""
        return "" if self.scenario.task is None else self.scenario.task.name

    def record(self) -> dict[str, str]:
        """The settings as the JSON files record them: each field's text, the scenario's by
        its names (world, model error, sensor noise, starts, split)."""
        s = self.scenario
        return {"policy": str(self.policy), "world": s.world.name, "flights": str(self.flights),
                "max_duration_s": str(self.max_duration_s), "model_error": s.model_error.name,
                "sensor_noise": str(s.sensor_noise), "seed": str(self.seed),
                "out": str(self.out), "instance": str(self.instance), "starts": self.starts,
                "jobs": str(self.jobs), "resume": str(self.resume),
                "signing_key": str(self.signing_key), "split": s.split.name}

    def command(self) -> list[str]:
        """The ``mpcgps evaluate`` command line that flies this evaluation."""
        s = self.scenario
        line = ["mpcgps", "evaluate", "--policy", str(self.policy), "--world", s.world.name,
                "--flights", str(self.flights), "--max-duration", f"{self.max_duration_s:g}",
                "--model-error", s.model_error.name, "--sensor-noise", f"{s.sensor_noise:g}"]
        line += (["--split", s.split.name] if self.seed is None else ["--seed", str(self.seed)])
        if self.starts:
            line += ["--starts", self.starts]
        line += ["--out", str(self.out), "--jobs", str(self.jobs)]
        return line + (["--resume"] if self.resume else [])

    def seed_range(self) -> dict:
        """The JSON record of the world seeds flown: their range's name, first and last."""
        try:
            name = range_of(self.first_seed).name
        except ValueError:
            name = "outside the project's ranges"
        return {"split": name, "first_seed": self.first_seed,
                "last_seed": self.first_seed + self.flights - 1,
                "generated": self.scenario.world.seeded}


@dataclass(frozen=True)
class FlightResult:
    """One test flight: where, and what it did up to its end (groundstation/outcome.py)."""

    index: int
    world: str
    seed: int
    ending: str
    """One of groundstation.outcome.ENDINGS."""
    duration_s: float
    """Takeover to the flight's end, simulated seconds."""
    progress_m: float
    """Distance made good along the task's course."""
    along_task_share: float
    """Mean along-task speed as a share of the task speed."""
    path_length_m: float
    """Horizontal path length flown."""
    sink_rate_m_s: float
    """Mean descent rate from takeover to the end (negative: it climbed)."""
    altitude_min_m: float
    altitude_max_m: float
    """Altitude range over the flight."""
    crash_text: str
    """The vehicle's CRASH report if the flight ended in one, else ''."""
    deploy_end: str
    """How the deploy process itself stopped (its summary's end_reason)."""
    tlog: str
    """The flight's GCS-link .tlog, relative to the evaluation's folder ('' if none)."""
    timing_json: str
    """The deploy process's timing report, relative to the evaluation's folder."""

    @property
    def crashed(self) -> bool:
        """The flight ended in a crash."""
        return self.ending in CRASH_ENDINGS


def flight_world(config: EvaluationConfig, index: int) -> tuple[World, int]:
    """The world of flight index and its seed (first_seed + index for a seeded world)."""
    world = config.scenario.world
    seed = config.first_seed + index if world.seeded else config.first_seed
    return world.build(seed), seed


def policy_test_world(policy: Path) -> str:
    """The test world of the task the policy was trained on (its file's training record, the
    task's registered test world); ConfigError for a file deploy would refuse or a task
    without one."""
    from flightstack.core.policyfile import PolicyFileError, check_policy_model  # onnx

    try:
        task = check_policy_model(policy)["task"]
    except PolicyFileError as exc:
        raise ConfigError(str(exc)) from exc
    if task not in WORLDS or not WORLDS[task].is_task:
        raise ConfigError(f"{policy}: trained on {task!r}, which has no test world; give --world")
    return WORLDS[task].test_world


def start_vehicle(config: EvaluationConfig, world: World, seed: int, gcs_port: int,
                  tlog_dir: Path) -> LaunchedVehicle:
    """The vehicle in onboard mode and lockstep on ports it picks (flightstack.launch), flying
    world (written to tlog_dir/world.json: the vehicle flies the evaluator's world, registered
    here or not), seed its sensor noise's: its
    GCS link sends to gcs_port, its API link has no remote (deploy says HEARTBEAT to it first),
    its log goes to tlog_dir/vehicle.log. It sleeps between steps instead of polling
    (``--spin-us 0``): with a deploy process per vehicle and flights in parallel the cores
    are shared, and a polling vehicle takes the core its own deploy needs; lockstep makes the
    flight the same either way. RuntimeError with its last log line if it exits
    before binding (a bad world, a bad key)."""
    shutil.rmtree(tlog_dir, ignore_errors=True)  # an earlier run's tlog is not this flight's
    world_path = save_world(world, tlog_dir / VEHICLE_WORLD)
    s = config.scenario
    args = ["--instance", str(config.instance), "--world", str(world_path), "--seed", str(seed),
            "--api-link", "onboard", "--lockstep", "--model-error", s.model_error.name,
            "--sensor-noise", str(s.sensor_noise), "--gcs-remote-port", str(gcs_port),
            "--api-remote-port", "0", "--log-dir", str(tlog_dir), "--spin-us", "0"]
    if config.signing_key is not None:
        args += ["--signing-key", str(config.signing_key)]
    return launch_vehicle(args, tlog_dir / VEHICLE_LOG, timeout_s=HEARTBEAT_TIMEOUT_S)


def wait_for_vehicle(gcs, vehicle: LaunchedVehicle, index: int) -> None:
    """Return at the vehicle's first HEARTBEAT; RuntimeError with its last log line if it
    exits first, TimeoutError after HEARTBEAT_TIMEOUT_S."""
    deadline = time.monotonic() + HEARTBEAT_TIMEOUT_S
    while time.monotonic() < deadline:
        if gcs.wait_heartbeat(timeout=0.5) is not None:
            return
        if not vehicle.alive():
            raise RuntimeError(f"flight {index}: the vehicle exited with "
                               f"{vehicle.proc.returncode} before its first heartbeat: "
                               f"{last_line(vehicle.log_path)}")
    raise TimeoutError(f"flight {index}: no heartbeat from the vehicle in "
                       f"{HEARTBEAT_TIMEOUT_S:g} s")


def flight_start(config: EvaluationConfig, world: World, index: int) -> StartState:
    """Where flight index starts: training condition index (``--starts``), else the world's
    start at the training altitude and the task's velocity."""
    if config.scenario.task is not None:
        c = conditions(config.scenario.task)[index]
        return StartState(c.p_ned_m, c.yaw_rad, c.v_ned_m_s)
    start = world.start
    return StartState((start.north_m, start.east_m, -START_ALTITUDE_M),
                      math.radians(start.yaw_deg), tuple(world.task.velocity_ned_m_s))


def place_at_start(gcs, start: StartState, system_id: int) -> None:
    """Reset the vehicle at start, in the air (held until armed), at its velocity."""
    ack = command(gcs, system_id, codec.MAV_CMD_RESET, *start.reset_params(),
                  timeout_s=ACK_TIMEOUT_S)
    if ack is None:
        raise TimeoutError("the vehicle did not acknowledge the reset")
    if ack.result != mavlink.MAV_RESULT_ACCEPTED:
        raise ConfigError(f"the vehicle refused the start {start}: MAV_RESULT {ack.result}")


def run_deploy(config: EvaluationConfig, timing_json: Path,
               vehicle_port: int) -> subprocess.CompletedProcess:
    """The onboard deploy process, taking over, until a crash or the maximum duration.

    It runs the network with onnxruntime: the compiled kernel's one-time set-up (numba's
    target, about a second a process) would cost more per test flight than its microseconds
    a step save.
    """
    cmd = [sys.executable, "-m", "deploy", "--policy", str(config.policy), "--instance",
           str(config.instance), "--vehicle-port", str(vehicle_port), "--takeover",
           "--lockstep", "--max-duration",
           str(config.max_duration_s), "--timing-json", str(timing_json), "--onnxruntime"]
    if config.signing_key is not None:
        cmd += ["--signing-key", str(config.signing_key)]
    return subprocess.run(cmd, capture_output=True, text=True, preexec_fn=die_with_parent,
                          timeout=60.0 + WALL_PER_SIM_S * config.max_duration_s)


def fly(config: EvaluationConfig, index: int,
        start: StartState | None = None) -> tuple[FlightResult, Track]:
    """One test flight (module docstring) and its track; start overrides flight_start."""
    world, seed = flight_world(config, index)
    stem = f"flight_{index:02d}_{world.name}_s{seed}"
    tlog_dir = config.out / "tlogs" / stem
    # The evaluator's GCS socket is bound first, on a port the OS picks, and the vehicle is
    # told that port: a number handed on before binding could be taken by a parallel flight.
    gcs = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255)
    if config.signing_key is not None:  # the vehicle refuses this script's unsigned commands
        gcs.setup_signing(signing.load_key(config.signing_key), sign_outgoing=True)
    gcs_port = gcs.port.getsockname()[1]
    timing_json = config.out / f"{stem}_deploy.json"
    vehicle = None
    try:
        try:
            vehicle = start_vehicle(config, world, seed, gcs_port, tlog_dir)
        except RuntimeError as exc:
            raise RuntimeError(f"flight {index}: {exc}") from exc
        wait_for_vehicle(gcs, vehicle, index)
        place_at_start(gcs, start or flight_start(config, world, index), 1 + config.instance)
        result = run_deploy(config, timing_json, vehicle.api_port)
        if result.returncode not in (0, 1) or not timing_json.is_file():
            # deploy's exit codes: 0 the full duration, 1 a flight that ended otherwise
            raise RuntimeError(f"flight {index}: deploy exited {result.returncode}: "
                               f"{result.stderr.strip().splitlines()[-1:]}")
    finally:
        gcs.close()
        if vehicle is not None:
            vehicle.stop(10.0)
    report = json.loads(timing_json.read_text())
    tlog = next(iter(sorted(tlog_dir.glob("*_gcs.tlog"))), None)
    takeover_usec = int((report.get("takeover") or {"time_usec": 0})["time_usec"])
    track = read_track(tlog, takeover_usec)
    o = outcome(report, track, world, config.max_duration_s)
    result = FlightResult(index, world.name, seed, o.ending, o.duration_s, o.progress_m,
                          o.along_task_share, o.path_length_m, o.sink_rate_m_s,
                          o.altitude_min_m, o.altitude_max_m, o.crash_text,
                          str(report.get("end_reason")),
                          str(tlog.relative_to(config.out)) if tlog else "",
                          str(timing_json.relative_to(config.out)))
    record = {"key": flight_key(config, index, start), "result": asdict(result),
              "takeover_usec": takeover_usec}
    atomic_write(record_path(config, index),
                 lambda f: f.write(json.dumps(record, indent=2).encode()))
    return result, track.until(o.duration_s)


def record_path(config: EvaluationConfig, index: int) -> Path:
    """Where flight index's record goes."""
    return config.out / f"flight_{index:02d}.json"


def flight_key(config: EvaluationConfig, index: int, start: StartState | None) -> dict:
    """What makes a recorded flight this evaluation's flight index: the policy file's bytes,
    the world and its seed, the start, the vehicle's model error and noise, the duration."""
    world, seed = flight_world(config, index)
    start = start or flight_start(config, world, index)
    return {"protocol": PROTOCOL,
            "policy_sha256": hashlib.sha256(config.policy.read_bytes()).hexdigest(),
            "world": config.scenario.world.name, "seed": seed,
            "start": list(start.reset_params()), "model_error": config.scenario.model_error.name,
            "sensor_noise": config.scenario.sensor_noise,
            "max_duration_s": config.max_duration_s}


def recorded_flight(config: EvaluationConfig, index: int,
                    start: StartState | None) -> tuple[FlightResult, Track] | None:
    """Flight index as recorded in out, if its record is this evaluation's and whole."""
    try:
        record = json.loads(record_path(config, index).read_text())
        if record["key"] != flight_key(config, index, start):
            return None
        result = FlightResult(**record["result"])
        tlog = config.out / result.tlog
        track = read_track(tlog if result.tlog and tlog.is_file() else None,
                           record["takeover_usec"])
        return result, track.until(result.duration_s)
    except (OSError, ValueError, KeyError, TypeError):
        return None


def fly_all(config: EvaluationConfig, starts: list[StartState | None],
            progress) -> list[tuple[FlightResult, Track]]:
    """Flight i from starts[i] (None: flight_start), config.jobs at a time, each on an
    instance of its own, once the vehicle's kernels are ready (flightstack.kernels);
    recorded flights read back when config.resume. progress(index, result, recorded) is
    called as each flight is done."""
    from flightstack import kernels  # numba: imported when flying, not for --help

    log.info("vehicle kernels ready in %.1f s", kernels.prepare())
    instances: SimpleQueue[int] = SimpleQueue()
    for k in range(config.jobs):
        instances.put(config.instance + k)

    def one(index: int) -> tuple[FlightResult, Track]:
        done = recorded_flight(config, index, starts[index]) if config.resume else None
        recorded = done is not None
        if done is None:
            instance = instances.get()
            try:
                done = fly(replace(config, instance=instance), index, starts[index])
            finally:
                instances.put(instance)
        progress(index, done[0], recorded)
        return done

    with ThreadPoolExecutor(max_workers=config.jobs) as pool:
        return list(pool.map(one, range(len(starts))))


def endings_text(results: list[FlightResult], max_duration_s: float) -> str:
    """'12 reached the 120 s cap, 5 tree, 3 stalled': how many flights ended each way."""
    names = {"reached the cap": f"reached the {max_duration_s:g} s cap"}
    counts = [(names.get(e, e), sum(r.ending == e for r in results)) for e in ENDINGS]
    return ", ".join(f"{n} {name}" for name, n in counts if n)


def summary_figures(results: list[FlightResult]) -> dict:
    """Mean, per-flight std and 95 % interval of duration and progress; ending counts."""
    return {"duration_s": flights_estimate([r.duration_s for r in results]).as_dict(),
            "progress_m": flights_estimate([r.progress_m for r in results]).as_dict(),
            "along_task_share": flights_estimate([r.along_task_share
                                                  for r in results]).as_dict(),
            "endings": {e: sum(r.ending == e for r in results) for e in ENDINGS},
            "crashes": sum(r.crashed for r in results)}


def _ending_text(r: FlightResult) -> str:
    """The ending, with the vehicle's words for a crash (without its clock since boot)."""
    if not r.crash_text:
        return r.ending
    words = r.crash_text.removeprefix("CRASH: ").split(" t=")[0]
    return f"{r.ending}: {words}"


def table(results: list[FlightResult], max_duration_s: float) -> str:
    """Per-flight rows, then mean ± per-flight std [95 % interval] of duration and progress."""
    lines = [f"{'flight':>6} {'world':<16} {'seed':>7} {'duration s':>10} {'progress m':>10} "
             f"{'speed':>6} {'path m':>7} {'altitude m':>11}  ending"]
    for r in results:
        lines.append(f"{r.index:>6} {r.world:<16} {r.seed:>7} {r.duration_s:>10.1f} "
                     f"{r.progress_m:>10.1f} {r.along_task_share:>6.0%} {r.path_length_m:>7.1f} "
                     f"{r.altitude_min_m:>5.2f}-{r.altitude_max_m:<5.2f}  {_ending_text(r)}")
    duration = flights_estimate([r.duration_s for r in results])
    made = flights_estimate([r.progress_m for r in results])
    lines.append(f"duration s, mean ± std [95 % interval]: {duration.text()}")
    lines.append(f"progress m along the task:               {made.text()}")
    lines.append(f"{len(results)} flights: {endings_text(results, max_duration_s)}; speed: mean "
                 "along-task speed as a share of the task speed")
    return "\n".join(lines)


def clear_earlier(out: Path) -> None:
    """Remove what an earlier evaluation wrote in out (OUTPUTS and tlogs/), saying so."""
    earlier = [p for pattern in OUTPUTS for p in out.glob(pattern)]
    if earlier or (out / "tlogs").exists():
        print(f"{out}: replacing the earlier evaluation there ({len(earlier)} files; "
              "--resume keeps its flights)", file=sys.stderr)
    for path in earlier:
        path.unlink(missing_ok=True)
    shutil.rmtree(out / "tlogs", ignore_errors=True)


def check_evaluation(config: EvaluationConfig) -> None:
    """ConfigError for what would fail only after vehicles start: a policy deploy refuses, an
    unknown world, a sensor-noise scale the vehicle refuses, an instance out of range; then
    the output folder is made."""
    from flightstack.core.policyfile import PolicyFileError, check_policy_model  # onnx: not --help

    try:
        check_policy_model(config.policy)  # what deploy would refuse, refused before flying
    except PolicyFileError as exc:
        raise ConfigError(str(exc)) from exc
    if config.scenario.split.name not in FLIGHT_SPLITS:
        raise ConfigError(f"--split must be one of {', '.join(FLIGHT_SPLITS)}, got "
                          f"{config.scenario.split.name!r}")
    config.scenario.world.build(config.first_seed)
    refused = ParameterTable(param_specs(1, 0)).set("SIM_NOISE_SCALE",
                                                    config.scenario.sensor_noise)
    if refused:
        raise ConfigError(f"--sensor-noise: {refused}")
    if config.jobs < 1:
        raise ConfigError(f"--jobs must be >= 1, got {config.jobs}")
    if not 0 <= config.instance <= 255 - config.jobs:
        raise ConfigError(f"--instance must be in 0..{255 - config.jobs} (system ids 1+I .. "
                          f"I+J), got {config.instance}")
    config.out.mkdir(parents=True, exist_ok=True)
    if not config.resume:
        clear_earlier(config.out)


def run(config: EvaluationConfig) -> dict:
    """Fly every flight; print the table; write the JSON and the PNGs."""
    check_evaluation(config)

    def progress(index: int, result: FlightResult, recorded: bool) -> None:
        log.info("flight %d: %.1f s, %s", index, result.duration_s, _ending_text(result))
        print(f"flight {index + 1}/{config.flights}: {result.duration_s:.1f} s, "
              f"{result.progress_m:.1f} m, {result.ending}{' (recorded)' if recorded else ''}",
              file=sys.stderr)

    flown = fly_all(config, [None] * config.flights, progress)
    results, tracks = [r for r, _ in flown], [t for _, t in flown]
    from groundstation.report.page import report_line  # plotly: when flying, not --help

    pngs = _plots(config, results, tracks)
    summary = {"format": "mpcgps-evaluation/2", **provenance(config.command()),
               "config": config.record(),
               "worlds": config.seed_range(), **summary_figures(results),
               "flights": [asdict(r) for r in results], "plots": pngs}
    atomic_write(config.out / "evaluation.json",
                 lambda f: f.write(json.dumps(summary, indent=2).encode()))
    print(table(results, config.max_duration_s))
    print(f"JSON: {config.out / 'evaluation.json'}\nplots: {config.out}/flight_*.png\n"
          f"tlogs: {config.out / 'tlogs'}\n{report_line(config.out)}")
    return summary


def _plots(config: EvaluationConfig, results: list[FlightResult],
           tracks: list[Track]) -> list[str]:
    """One PNG per flight (path, altitude and speed; plots.plot_flight) and, for a world
    file, one top-down PNG of every flight together."""
    from flightstack.plots import plot_flight, plot_top_down  # matplotlib: not for --help

    pngs = []
    for r, track in zip(results, tracks, strict=True):
        world, _ = flight_world(config, r.index)
        out = config.out / f"flight_{r.index:02d}_{world.name}_s{r.seed}.png"
        trend = f"; on average {height_trend_text(r.sink_rate_m_s)}" if len(track.t_s) > 1 else ""
        title = (f"{config.policy.name} in {world.name} seed {r.seed}: {r.duration_s:.1f} s, "
                 f"{r.progress_m:.1f} m along the task, {r.ending}{trend}")
        plot_flight(world, track.t_s, track.p_ned_m, track.v_ned_m_s, out, title, r.crashed)
        pngs.append(str(out))
    if not config.scenario.world.seeded:
        world, _ = flight_world(config, 0)
        out = config.out / f"{world.name}.png"
        plot_top_down(world, [t.p_ned_m for t in tracks], out,
                      f"{config.policy.name} in {world.name}", [r.crashed for r in results],
                      "test flight")
        pngs.append(str(out))
    return pngs
