"""``mpcgps robustness``: a deployed policy's takeovers from a grid of start states, over MAVLink.

``mpcgps robustness --policy F --world forest [--speeds 0,1,1.5,2,2.5] [--altitudes 1,1.5,2]
[--headings -20,0,20] [--vertical-speeds 0] [--max-duration 120] [--seed S] [--out DIR]
[--jobs J] [--resume]``

What a user runs before trusting a policy: the evaluator's test flight (groundstation.
testflights: a fresh world per flight, the vehicle in onboard mode, ``deploy --takeover``,
the endings of groundstation/outcome.py) from every combination of takeover speed, altitude,
heading relative to the task direction and vertical velocity (down positive, NED). It prints,
per value of each axis and over all starts, the share of starts still flying after 10 s and
60 s (those within ``--max-duration``: a stalled flight does not count as flying), the
progress made along the task in the first 10 s as a share of what the task speed would make,
and the mean duration and progress, and writes ``robustness.json`` with every flight and the
seed range flown, and ``report.html`` with every flight in its world (groundstation/report).
``--split``, ``--seed``, ``--jobs`` and ``--resume`` are evaluate's.
"""

from __future__ import annotations

import itertools
import json
import math
import statistics
import sys
from dataclasses import asdict, dataclass

import numpy as np

from flightstack.core import progress as task_progress
from flightstack.core.files import atomic_write
from flightstack.core.provenance import provenance
from flightstack.core.world import World
from groundstation.episode import StartState
from groundstation.flighttrack import Track
from groundstation.testflights import (
    EvaluationConfig,
    FlightResult,
    check_evaluation,
    flight_world,
    fly_all,
)

SURVIVAL_S = (10.0, 60.0)
"""Durations whose survival share the sweep reports (those within the flights' cap)."""
EARLY_S = 10.0
"""The first seconds after the takeover over which the early progress is measured."""
AXES = ("speed_m_s", "altitude_m", "heading_deg", "vertical_m_s")
"""The grid's axes, in the order of GridStart's fields."""


@dataclass(frozen=True)
class GridStart:
    """One takeover state of the grid, relative to the world's start and task direction."""

    speed_m_s: float
    altitude_m: float
    heading_deg: float
    """Clockwise from the task direction, seen from above."""
    vertical_m_s: float
    """Vertical velocity, down positive (NED)."""

    def start_state(self, world: World) -> StartState:
        """At the world's start position, at this altitude, heading and velocity."""
        v_n, v_e, _ = world.task.velocity_ned_m_s
        yaw = math.atan2(v_e, v_n) + math.radians(self.heading_deg)
        return StartState((world.start.north_m, world.start.east_m, -self.altitude_m), yaw,
                          (self.speed_m_s * math.cos(yaw), self.speed_m_s * math.sin(yaw),
                           self.vertical_m_s))


def grid(speeds, altitudes, headings, verticals) -> list[GridStart]:
    """Every combination, speeds varying slowest."""
    return [GridStart(*values) for values in itertools.product(speeds, altitudes, headings,
                                                                verticals)]


def early_progress_m(world: World, track: Track, duration_s: float) -> float:
    """Progress along the task at EARLY_S after the takeover, or at the flight's end if
    sooner."""
    if len(track.t_s) == 0:
        return 0.0
    along = task_progress.progress_m(world, track.p_ned_m[:, :2])
    return float(np.interp(min(EARLY_S, duration_s), track.t_s, along))


def survival(flights: list[dict], max_duration_s: float, task_speed_m_s: float) -> dict:
    """Share still flying after each of SURVIVAL_S within the cap; early progress as a share
    of task_speed x EARLY_S; mean duration and progress; the count."""
    durations = [f["duration_s"] for f in flights]
    result = {f"survive_{s:g}s": sum(d >= s for d in durations) / len(durations)
              for s in SURVIVAL_S if s <= max_duration_s}
    early = statistics.mean(f["progress_10s_m"] for f in flights)
    result["progress_10s_m"] = early
    result["progress_10s_share"] = (early / (task_speed_m_s * EARLY_S) if task_speed_m_s
                                    else 0.0)
    result["duration_mean_s"] = statistics.mean(durations)
    result["progress_mean_m"] = statistics.mean(f["progress_m"] for f in flights)
    result["flights"] = len(durations)
    return result


def summarize(starts: list[GridStart], flights: list[dict], max_duration_s: float,
              task_speed_m_s: float) -> dict:
    """survival() over all starts and per value of every axis with more than one value."""
    summary = {"all": survival(flights, max_duration_s, task_speed_m_s), "axes": {}}
    for axis in AXES:
        values = sorted({getattr(s, axis) for s in starts})
        if len(values) > 1:
            summary["axes"][axis] = {
                f"{v:g}": survival([f for s, f in zip(starts, flights, strict=True)
                                    if getattr(s, axis) == v], max_duration_s, task_speed_m_s)
                for v in values}
    return summary


def table(summary: dict) -> str:
    """The summary as text: one row per axis value, then all starts."""
    shown = [k for k in summary["all"] if k.startswith("survive_")]
    head = ([f"flying {k.removeprefix('survive_').removesuffix('s')} s" for k in shown]
            + ["10 s progress", "mean s", "mean m", "flights"])
    lines = [f"{'':<22}" + "".join(f"{h:>15}" for h in head)]

    def row(name: str, s: dict) -> str:
        return (f"{name:<22}" + "".join(f"{s[k]:>15.0%}" for k in shown)
                + f"{s['progress_10s_share']:>15.0%}{s['duration_mean_s']:>15.1f}"
                + f"{s['progress_mean_m']:>15.1f}{s['flights']:>15d}")

    for axis, by_value in summary["axes"].items():
        for value, s in by_value.items():
            lines.append(row(f"{axis} = {value}", s))
    lines.append(row("all starts", summary["all"]))
    lines.append("flying T s: share of starts neither crashed, stalled nor ended by T; 10 s "
                 "progress: along the task in the first 10 s, as a share of the task speed's")
    return "\n".join(lines)


def describe(start: GridStart) -> str:
    """'1.5 m/s, 2 m up, heading +20°, vertical 0 m/s'."""
    return (f"{start.speed_m_s:g} m/s, {start.altitude_m:g} m up, heading "
            f"{start.heading_deg:+g}°, vertical {start.vertical_m_s:g} m/s")


def run(config: EvaluationConfig, starts: list[GridStart]) -> dict:
    """Fly every start (flight i in the world of first seed + i); print and write the
    summary."""
    check_evaluation(config)

    def progress(index: int, result: FlightResult, recorded: bool) -> None:
        print(f"start {index + 1}/{len(starts)} ({describe(starts[index])}): "
              f"{result.duration_s:.1f} s, {result.progress_m:.1f} m, {result.ending}"
              f"{' (recorded)' if recorded else ''}", file=sys.stderr)

    worlds = [flight_world(config, i)[0] for i in range(len(starts))]
    states = [s.start_state(w) for s, w in zip(starts, worlds, strict=True)]
    flown = fly_all(config, states, progress)
    flights = [{**asdict(s), **asdict(r), "progress_10s_m": early_progress_m(w, t, r.duration_s)}
               for s, w, (r, t) in zip(starts, worlds, flown, strict=True)]
    speed = task_progress.task_speed_m_s(worlds[0])
    summary = {"format": "mpcgps-robustness/2",
               **provenance(["mpcgps", "robustness", "--policy", str(config.policy),
                             *robustness_arguments(config, starts)]),
               **summarize(starts, flights, config.max_duration_s, speed),
               "config": config.record(),
               "worlds": config.seed_range(), "flights": flights}
    atomic_write(config.out / "robustness.json",
                 lambda f: f.write(json.dumps(summary, indent=2).encode()))
    print(table(summary))
    from groundstation.report.page import report_line  # plotly: after flying

    print(f"JSON: {config.out / 'robustness.json'}\n{report_line(config.out)}")
    return summary


def robustness_arguments(config: EvaluationConfig, starts: list[GridStart]) -> list[str]:
    """The ``mpcgps robustness`` options (after --policy) that fly this sweep again."""
    def values(axis: str) -> str:
        return ",".join(f"{v:g}" for v in dict.fromkeys(getattr(s, axis) for s in starts))

    flown = config.scenario
    line = ["--world", flown.world.name, "--speeds", values("speed_m_s"),
            "--altitudes", values("altitude_m"), "--headings", values("heading_deg"),
            "--vertical-speeds", values("vertical_m_s"),
            "--max-duration", f"{config.max_duration_s:g}",
            "--sensor-noise", f"{flown.sensor_noise:g}"]
    line += (["--split", flown.split.name] if config.seed is None else ["--seed", str(config.seed)])
    return line + ["--out", str(config.out), "--jobs", str(config.jobs)]
