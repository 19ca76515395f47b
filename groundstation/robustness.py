"""``mpcgps robustness``: a deployed policy's takeovers from a grid of start states, over MAVLink.

``mpcgps robustness --policy F --world forest [--speeds 0,1,1.5,2,2.5] [--altitudes 1,1.5,2]
[--headings -20,0,20] [--vertical-speeds 0] [--max-duration 120] [--seed S] [--out DIR]
[--jobs J] [--resume]``

What a user runs before trusting a policy: the evaluator's test flight (groundstation.
testflights: a fresh world per flight, the vehicle in onboard mode, ``deploy --takeover``)
from every combination of takeover speed, altitude, heading relative to the task direction
and vertical velocity (down positive, NED). It prints, per value of each axis and over all
starts, the share of starts that survive the first 10 s and 60 s and the mean duration, and
writes ``robustness.json`` with every flight. ``--jobs`` and ``--resume`` are evaluate's.
"""

from __future__ import annotations

import itertools
import json
import math
import statistics
import sys
from dataclasses import asdict, dataclass

from flightstack.core.world import World
from groundstation.episode import StartState
from groundstation.testflights import (
    EvaluationConfig,
    FlightResult,
    check_evaluation,
    flight_world,
    fly_all,
)

SURVIVAL_S = (10.0, 60.0)
"""Durations whose survival share the sweep reports."""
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


def survival(durations: list[float]) -> dict:
    """Share of durations reaching each of SURVIVAL_S, the mean, and the count."""
    result = {f"survive_{s:g}s": sum(d >= s for d in durations) / len(durations)
              for s in SURVIVAL_S}
    result["duration_mean_s"] = statistics.mean(durations)
    result["flights"] = len(durations)
    return result


def summarize(starts: list[GridStart], durations: list[float]) -> dict:
    """survival() over all starts and per value of every axis with more than one value."""
    summary = {"all": survival(durations), "axes": {}}
    for axis in AXES:
        values = sorted({getattr(s, axis) for s in starts})
        if len(values) > 1:
            summary["axes"][axis] = {
                f"{v:g}": survival([d for s, d in zip(starts, durations, strict=True)
                                    if getattr(s, axis) == v]) for v in values}
    return summary


def table(summary: dict) -> str:
    """The summary as text: one row per axis value, then all starts."""
    head = ["survive 10 s", "survive 60 s", "mean s", "flights"]
    lines = [f"{'':<22}" + "".join(f"{h:>14}" for h in head)]

    def row(name: str, s: dict) -> str:
        return (f"{name:<22}{s['survive_10s']:>14.0%}{s['survive_60s']:>14.0%}"
                f"{s['duration_mean_s']:>14.1f}{s['flights']:>14d}")

    for axis, by_value in summary["axes"].items():
        for value, s in by_value.items():
            lines.append(row(f"{axis} = {value}", s))
    lines.append(row("all starts", summary["all"]))
    return "\n".join(lines)


def run(config: EvaluationConfig, starts: list[GridStart]) -> dict:
    """Fly every start (flight i in the world of seed + i); print and write the summary."""
    check_evaluation(config)

    def progress(index: int, result: FlightResult, recorded: bool) -> None:
        print(f"start {index + 1}/{len(starts)} {starts[index]}: {result.duration_s:.1f} s, "
              f"{result.cause}{' (recorded)' if recorded else ''}", file=sys.stderr)

    states = [s.start_state(flight_world(config, i)[0]) for i, s in enumerate(starts)]
    results = [r for r, _ in fly_all(config, states, progress)]
    summary = summarize(starts, [r.duration_s for r in results])
    summary["config"] = {k: str(v) for k, v in asdict(config).items()}
    summary["flights"] = [{**asdict(s), **asdict(r)}
                          for s, r in zip(starts, results, strict=True)]
    (config.out / "robustness.json").write_text(json.dumps(summary, indent=2))
    print(table(summary))
    print(f"JSON: {config.out / 'robustness.json'}")
    return summary
