"""``python -m benchmarks``: the run, the table and the JSON file (options: benchmarks/options.py).

``main(argv)`` parses the options into a BenchConfig and calls ``run(config)``, which returns
the result dictionary it prints and writes (``benchmarks/results/<name>.json`` unless ``--json
PATH``).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import pstats
import signal
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path

from benchmarks import (
    closed_loop,
    coldstart,
    deploy,
    envs,
    firsthour,
    inprocess,
    mpc,
    report,
    rl,
    training,
)
from benchmarks.hover_controller import parse_phases
from benchmarks.options import DEFAULT_PARTS, PARTS, parser
from benchmarks.stats import Row, format_table, ratio_row
from flightstack.core.provenance import provenance

log = logging.getLogger(__name__)

RESULTS_DIR = Path(__file__).resolve().parent / "results"
"""Default folder of the JSON results (gitignored)."""


@dataclass(frozen=True)
class BenchConfig:
    """Everything one benchmark run is started with."""

    name: str
    """Run name: the JSON file's stem."""
    json_path: Path
    """Where the JSON result goes."""
    quick: bool = False
    """Shorter measurements (smoke run)."""
    parts: tuple[str, ...] = PARTS
    """Which parts run."""
    inprocess: inprocess.InProcessConfig = field(default_factory=inprocess.InProcessConfig)
    """Sizes of the in-process part."""
    envs: envs.EnvBenchConfig = field(default_factory=envs.EnvBenchConfig)
    """Sizes of the environments part (vector env, single env, peers)."""
    closed_loop: closed_loop.ClosedLoopConfig = field(
        default_factory=closed_loop.ClosedLoopConfig)
    """Sizes and phases of the closed-loop part."""
    mpc: mpc.MpcConfig = field(default_factory=mpc.MpcConfig)
    """Sizes of the ground-station solver part."""
    deploy: deploy.DeployBenchConfig = field(default_factory=deploy.DeployBenchConfig)
    """Sizes of the deploy part (policy inference, MPC step, deploy loop)."""
    training: training.TrainingBenchConfig = field(
        default_factory=training.TrainingBenchConfig)
    """The training run (configs/cylinder.toml; smoke.toml with --quick)."""
    rl: rl.RlBenchConfig = field(default_factory=rl.RlBenchConfig)
    """The PPO run (10 million steps; 100,000 with --quick)."""
    report: report.ReportBenchConfig = field(default_factory=report.ReportBenchConfig)
    """The evaluation whose page is timed (20 flights; 4 with --quick)."""
    command: tuple[str, ...] = ("python", "-m", "benchmarks")
    """The command line that runs this benchmark again (recorded in its JSON)."""


def quick_sizes() -> tuple[inprocess.InProcessConfig, closed_loop.ClosedLoopConfig]:
    """The --quick sizes: a few seconds per part."""
    return (inprocess.InProcessConfig(reps=3, steps=300, model_calls=200),
            closed_loop.ClosedLoopConfig(warmup=100, steps=500, reps=3,
                                         phases=("disarmed:lazy:spin", "armed:lazy:spin")))


def full_sizes() -> tuple[inprocess.InProcessConfig, closed_loop.ClosedLoopConfig]:
    """The default sizes: about a minute in all."""
    return (inprocess.InProcessConfig(reps=9, steps=1000, model_calls=1000),
            closed_loop.ClosedLoopConfig(warmup=100, steps=2000, reps=5))


def _row(rows: list[Row], name: str) -> Row | None:
    """The row called name, if present."""
    return next((r for r in rows if r.name == name), None)


def ratio_rows(rows: list[Row]) -> list[Row]:
    """Ratios between rows of this run (each over repetitions where both have them)."""
    out = []

    def add(label: str, num: str, den: str, note: str = "", target: float | None = None) -> None:
        a, b = _row(rows, num), _row(rows, den)
        if a is not None and b is not None:
            out.append(ratio_row(label, a, b, note, target))

    add("forest / cylinder, physics+sensors time", "physics+sensors cylinder: steps/s",
        "physics+sensors forest: steps/s", "per-step time, forest over cylinder")
    tick = _row(rows, "SitlServer.tick (cylinder, offboard hover)")
    sim = _row(rows, "physics+sensors cylinder: steps/s")
    if tick is not None and sim is not None:
        sim_us = Row("physics+sensors cylinder µs", "µs", [1e6 / v for v in sim.samples])
        out.append(ratio_row("SitlServer.tick / physics+sensors, cylinder", tick, sim_us,
                             "the rest of the tick is telemetry, commander, flight control "
                             "and links"))
    add("SitlServer.tick: .ulg / --no-ulog", "SitlServer.tick, .tlog + .ulg",
        "SitlServer.tick, .tlog, --no-ulog", "the tick with the .ulg over the tick without, "
        "repetition by repetition: above 1 is what writing the ULog costs the step",
        inprocess.ULOG_TICK_TARGET)
    add("API frame: builders / telemetry kernel", "  API frame: messages.build + Link.pack",
        "  API frame: the telemetry kernel", "the frame's cost one message at a time over its "
        "cost in the kernel")
    for sub in (20, 4):
        add(f"model_step_jacobians / model_step, {sub} substeps",
            f"model_step_jacobians {sub} substeps", f"model_step {sub} substeps")
    add("model_step_jacobians 20 / 4 substeps", "model_step_jacobians 20 substeps",
        "model_step_jacobians 4 substeps")
    if tick is not None:
        period = _row(rows, "lockstep armed, lazy parse, block: step period")
        if period is not None:
            out.append(ratio_row("closed-loop step period / in-process tick", period, tick,
                                 "armed lazy block over SitlServer.tick: above 1 is the cost "
                                 "of the links, the controller and the wake-ups"))
    add("armed / disarmed real-time factor", "lockstep armed, lazy parse, spin: real-time factor",
        "lockstep disarmed, lazy parse, spin: real-time factor")
    add("full / lazy parse step period", "lockstep armed, full parse, block: step period",
        "lockstep armed, lazy parse, block: step period")
    hot = "hover controller work, hot, lazy parse"
    add("controller busy in the loop / hot, lazy parse",
        "lockstep armed, lazy parse, block: controller busy", hot,
        "the same code per step, blocking in the loop over a tight loop: the wake-up penalty")
    add("controller busy spinning / hot, lazy parse",
        "lockstep armed, lazy parse, spin: controller busy", hot)
    add("spin / block wait step period", "lockstep armed, lazy parse, spin: step period",
        "lockstep armed, lazy parse, block: step period")
    return out


def run(config: BenchConfig) -> dict:
    """Run the selected parts; print the table; write and return the result."""
    t0 = time.monotonic()
    load_before = os.getloadavg()
    rows: list[Row] = []
    raw: dict = {}
    if "inprocess" in config.parts:
        log.info("in-process benchmarks ...")
        rows += inprocess.run(config.inprocess)
    if "envs" in config.parts:
        log.info("environment benchmarks (vector env, single env, peers) ...")
        rows += envs.run(config.envs)
    if "closed-loop" in config.parts:
        log.info("closed-loop benchmark (vehicle + controller processes) ...")
        loop_rows, raw = closed_loop.run(config.closed_loop)
        rows += loop_rows
    if "mpc" in config.parts:
        log.info("ground-station solver benchmark (MPC in the loop, offline iLQG) ...")
        rows += mpc.run(config.mpc)
    if "deploy" in config.parts:
        log.info("deploy benchmark (policy inference, MPC step, deploy loop) ...")
        rows += deploy.run(config.deploy)
    if "training" in config.parts:
        log.info("training benchmark (one mpcgps train run, by phase) ...")
        rows += training.run(config.training)
    if "rl" in config.parts:
        log.info("model-free benchmark (one mpcgps rl train PPO run) ...")
        rows += rl.run(config.rl)
    if "coldstart" in config.parts:
        log.info("first-run benchmark (the kernels compiled from an empty cache) ...")
        rows += coldstart.run(coldstart.ColdStartConfig())
    if "firsthour" in config.parts:
        log.info("first-hour benchmark (the README's commands in a fresh clone) ...")
        rows += firsthour.run(firsthour.FirstHourConfig())
    if "report" in config.parts:
        log.info("report benchmark (a 20-flight evaluation, then its page) ...")
        rows += report.run(config.report)
    rows += ratio_rows(rows)
    wall_s = time.monotonic() - t0
    table = format_table(rows)
    print(table)
    misses = [r.name for r in rows if r.ok is False]
    print(f"{len(rows)} rows in {wall_s:.0f} s; targets missed: {len(misses)}; "
          f"load average {load_before[0]:.2f} -> {os.getloadavg()[0]:.2f}; "
          f"JSON: {config.json_path}")
    result = {
        "format": "mpcgps-bench/2",
        **provenance(list(config.command)),
        "name": config.name,
        "quick": config.quick,
        "wall_s": wall_s,
        "load_average": {"before": load_before, "after": os.getloadavg()},
        "config": _jsonable(asdict(config)),
        "rows": [r.to_dict() for r in rows],
        "targets_missed": misses,
        "closed_loop_raw": raw,
        "table": table,
    }
    config.json_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = config.json_path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(result, indent=2, allow_nan=True))
    tmp.replace(config.json_path)
    if config.closed_loop.profile_path is not None and "closed-loop" in config.parts:
        print(f"\nvehicle profile ({config.closed_loop.profile_path}), top 25 by own time:")
        pstats.Stats(str(config.closed_loop.profile_path)).sort_stats("tottime").print_stats(25)
    return result


def _jsonable(value):
    """Paths as strings, tuples as lists, recursively."""
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    return value


def config_from_args(args: argparse.Namespace) -> BenchConfig:
    """The BenchConfig of parsed arguments."""
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    name = args.name or f"bench{'-quick' if args.quick else ''}__{stamp}"
    in_cfg, loop_cfg = quick_sizes() if args.quick else full_sizes()
    phases = tuple(args.phases.split(",")) if args.phases else loop_cfg.phases
    loop_cfg = closed_loop.ClosedLoopConfig(**{**asdict(loop_cfg), "world": args.world,
                                               "phases": phases,
                                               "profile_path": args.profile_vehicle,
                                               "vehicle_args": tuple(args.vehicle_arg)})
    mpc_cfg = mpc.MpcConfig(conditions=(7,), steps=60) if args.quick else mpc.MpcConfig()
    deploy_cfg = (deploy.DeployBenchConfig(reps=4, calls_per_rep=5000, mpc=mpc_cfg,
                                           realtime_max_duration_s=5.0)
                  if args.quick else deploy.DeployBenchConfig())
    train_cfg = (training.TrainingBenchConfig(config=training.CONFIGS / "smoke.toml")
                 if args.quick else training.TrainingBenchConfig())
    env_cfg = envs.EnvBenchConfig(reps=2) if args.quick else envs.EnvBenchConfig()
    return BenchConfig(name=name, json_path=args.json or RESULTS_DIR / f"{name}.json",
                       quick=args.quick, parts=tuple(args.only or DEFAULT_PARTS),
                       inprocess=in_cfg, envs=env_cfg, closed_loop=loop_cfg, mpc=mpc_cfg,
                       deploy=deploy_cfg, training=train_cfg,
                       rl=rl.RlBenchConfig(steps=100_000) if args.quick else rl.RlBenchConfig(),
                       report=(report.ReportBenchConfig(flights=4, max_duration_s=20.0, opens=3)
                               if args.quick else report.ReportBenchConfig()))


def _terminate(signum, _frame) -> None:
    """SIGTERM: leave through the finally blocks that stop the vehicle and controller."""
    raise SystemExit(128 + signum)


def main(argv: list[str] | None = None, command: tuple[str, ...] | None = None) -> int:
    """Run the benchmarks; 0 when they ran (targets missed or not), 1 when one failed.

    ``command`` is the command line recorded in the result (default: ``python -m benchmarks``
    with argv), so that a result names the command its user typed."""
    p = parser()
    args = p.parse_args(argv)
    if args.phases:
        try:
            parse_phases(args.phases)
        except ValueError as exc:
            p.error(str(exc))
    signal.signal(signal.SIGTERM, _terminate)  # unwind, so the child processes get stopped
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(asctime)s %(name)s: %(message)s", stream=sys.stderr)
    if not args.verbose:  # the in-process SitlServer's start-up and mode messages
        logging.getLogger("flightstack").setLevel(logging.WARNING)
    try:
        if command is None:
            command = ("python", "-m", "benchmarks", *(sys.argv[1:] if argv is None else argv))
        run(replace(config_from_args(args), command=command))
    except RuntimeError as exc:
        print(f"python -m benchmarks: {exc}", file=sys.stderr)
        return 1
    return 0
