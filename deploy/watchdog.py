"""The deploy watchdog's tests: may this sensor frame, or this network output, fly?

A frame may fly when the sensor messages its observation is made of are at most
STALE_PERIODS control periods older than the frame (the OBSTACLE_DISTANCE that closes it) and
none is stamped after it (a mismatched clock); in real time also when the frame was received
at most STALE_PERIODS periods ago by the wall clock. A network output may fly when all four
rotor speeds are finite. Each test returns None or a ``Trip`` saying why not; the runner then
sends no command and lands the vehicle. Pure functions: no sockets, no clocks read here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flightstack.core import codec
from flightstack.core.layout import CONTROL_PERIOD_S

STALE_PERIODS = 3
"""Sensor data older than this many control periods must not fly."""
PERIOD_US = codec.time_usec(CONTROL_PERIOD_S)
"""One control period, µs."""
STALE_US = STALE_PERIODS * PERIOD_US
"""The oldest a sensor message may be relative to its frame, µs (simulated time)."""
STALE_NS = STALE_PERIODS * PERIOD_US * 1000
"""The oldest a frame may be when used, ns of wall time (real time only)."""
STAMP_RESOLUTION_US = 1000
"""ATTITUDE_QUATERNION is stamped in ms: stamps closer than this agree."""


@dataclass(frozen=True)
class Trip:
    """Why the watchdog refused a step."""

    kind: str
    """'stale' (sensor data too old or missing), 'mismatched' (a message stamped after its
    frame), 'no-frame' (real time: no frame for too long) or 'nonfinite-output'."""
    detail: str
    """What was observed, for the log."""


def check_frame(time_usec: int, sources: dict[str, int | None]) -> Trip | None:
    """None if every source message (name -> stamp in µs, None if never received) of the
    frame stamped ``time_usec`` is at most STALE_US older than it and not newer."""
    for name, stamp in sources.items():
        if stamp is None:
            return Trip("stale", f"no {name} received yet")
        age_us = time_usec - stamp
        if age_us <= -STAMP_RESOLUTION_US:
            return Trip("mismatched", f"{name} stamped {-age_us / 1000:.0f} ms after its frame "
                        f"({stamp} > {time_usec} µs)")
        if age_us > STALE_US:
            return Trip("stale", f"{name} {age_us / 1000:.0f} ms older than its frame "
                        f"(limit {STALE_US / 1000:.0f} ms)")
    return None


def check_wall_age(received_ns: int, now_ns: int) -> Trip | None:
    """Real time: None if the frame received at ``received_ns`` is at most STALE_NS old."""
    age_ns = now_ns - received_ns
    if age_ns > STALE_NS:
        return Trip("stale", f"frame received {age_ns / 1e6:.0f} ms ago (limit "
                    f"{STALE_NS / 1e6:.0f} ms)")
    return None


def check_output(rotor_speed_rad_s) -> Trip | None:
    """None if all rotor speeds are finite."""
    values = [float(v) for v in rotor_speed_rad_s]
    if math.isfinite(sum(values)):
        return None
    return Trip("nonfinite-output", f"network output {values} rad/s")
