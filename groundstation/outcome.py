"""How a test flight ended and what it achieved: its ending, duration and progress.

A flight starts at the deploy process's takeover and ends at the first of (docs/design.md §8):

- a crash, timed by the vehicle's own ``CRASH: … t=…`` report and named by what was hit
  (``groundstation.flighttrack.crash_cause``);
- the deploy watchdog's LAND or the vehicle leaving armed OFFBOARD (a mode switch, a failsafe),
  timed by the deploy process's record of its flight: what the vehicle did after that — a
  landing, a crash during it — is not the policy's and is not credited to it;
- the start of a stall (flightstack/core/progress.py): when the along-task speed over 10 s is
  below half the task speed, the flight ends where those 10 s began;
- the time cap (``reached the cap``).

Duration, progress along the task, path length and altitude are all taken up to that end,
from the vehicle's GCS-link track (the deploy process itself never sees position).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from flightstack.core import codec, progress
from flightstack.core.world import World
from groundstation.flighttrack import Track, crash_cause

CRASH_ENDINGS = ("tree", "wall", "ground", "above the obstacles", "other crash")
"""Endings that are crashes, by what was hit."""
ENDINGS = ("reached the cap", "stalled", *CRASH_ENDINGS, "watchdog LAND", "left OFFBOARD",
           "vehicle restarted", "never airborne", "no takeover")
"""Every way a test flight can end, in the order the tables list them."""
_DEPLOY_ENDS = {"max-duration": "reached the cap", "watchdog-land": "watchdog LAND",
                "left-offboard": "left OFFBOARD", "vehicle-restarted": "vehicle restarted",
                "never-airborne": "never airborne", "signal": "no takeover"}
"""The deploy process's name for a flight's end -> its ending here (a crash is named by its
cause)."""
_CRASH_T = re.compile(r"t=([0-9.]+) s")
_CRASH_AT = re.compile(r"n=(?P<n>-?[0-9.]+) e=(?P<e>-?[0-9.]+) alt=(?P<alt>-?[0-9.]+)")


@dataclass(frozen=True)
class Outcome:
    """What one test flight did, up to its end."""

    ending: str
    """One of ENDINGS."""
    duration_s: float
    """Takeover to the end, simulated seconds."""
    progress_m: float
    """Distance made good along the task's course (flightstack/core/progress.py)."""
    along_task_share: float
    """Mean along-task speed as a share of the task speed (progress / (duration x speed))."""
    path_length_m: float
    """Horizontal path length flown."""
    altitude_min_m: float
    altitude_max_m: float
    """Altitude range over the flight (NaN without a track)."""
    sink_rate_m_s: float
    """Mean descent rate (negative: it climbed)."""
    crash_text: str
    """The vehicle's ``CRASH:`` report if the flight ended in a crash, else ''."""

    @property
    def crashed(self) -> bool:
        """The flight ended in a crash."""
        return self.ending in CRASH_ENDINGS


def _first_flight(report: dict) -> dict | None:
    flights = report.get("flights") or []
    return flights[0] if flights else None


def _crash_time_s(crash: dict, takeover_usec: int) -> float:
    """Takeover to the crash: the vehicle's own clock in its text, else the frame's stamp."""
    match = _CRASH_T.search(str(crash["text"]))
    crash_s = float(match.group(1)) if match else codec.seconds_from_usec(crash["time_usec"])
    return max(0.0, crash_s - codec.seconds_from_usec(takeover_usec))


def reported_end(report: dict, world: World, track: Track,
                 max_duration_s: float) -> tuple[str, float, str]:
    """(ending, duration s, crash text) from the deploy process's JSON summary alone, before the
    stall rule: the first flight's own end, not the process's."""
    flight = _first_flight(report)
    if flight is None or report.get("takeover") is None:
        return "no takeover", 0.0, ""
    takeover_usec = int(flight["takeover_time_usec"])
    crash = report.get("crash")
    if flight.get("end") == "crash" and crash:
        text = str(crash["text"])
        at = _CRASH_AT.search(text)
        where = ((float(at["n"]), float(at["e"]), -float(at["alt"])) if at
                 else track.p_ned_m[-1] if len(track.t_s) else (0.0, 0.0, 0.0))
        cause = crash_cause(text, world, where)
        return ("other crash" if cause == "other" else cause,
                _crash_time_s(crash, takeover_usec), text)
    duration = float(flight.get("duration_s") or 0.0)
    ending = _DEPLOY_ENDS.get(str(flight.get("end")), str(flight.get("end")))
    return ending, min(duration, max_duration_s), ""


def outcome(report: dict, track: Track, world: World, max_duration_s: float) -> Outcome:
    """The flight's Outcome (module docstring) from deploy's summary and the GCS track."""
    ending, duration, crash_text = reported_end(report, world, track, max_duration_s)
    speed = progress.task_speed_m_s(world)
    along = progress.progress_m(world, track.p_ned_m[:, :2]) if len(track.t_s) else np.zeros(0)
    flown = track.t_s <= duration
    stall = progress.stall_time_s(track.t_s[flown], along[flown], speed)
    if stall is not None:
        ending, duration, crash_text = "stalled", stall - progress.STALL_WINDOW_S, ""
    kept = track.until(duration)
    made = float(np.interp(duration, track.t_s, along)) if len(track.t_s) else 0.0
    low, high = kept.altitude_range_m
    share = made / (duration * speed) if duration > 0.0 and speed > 0.0 else 0.0
    return Outcome(ending, duration, made, share, kept.path_length_m, low, high,
                   kept.sink_rate_m_s if len(kept.t_s) > 1 else 0.0, crash_text)


def survived(o: Outcome, seconds: float) -> bool:
    """The flight was still flying, neither crashed, stalled nor ended, after ``seconds``."""
    return o.duration_s >= seconds
