"""The deploy watchdog's tests: may this sensor frame, or this network output, fly?

A frame may fly when the sensor messages its observation is made of are at most
STALE_PERIODS control periods older than the frame (the OBSTACLE_DISTANCE that closes it) and
none is stamped after it (a mismatched clock); in real time also when the frame was received
at most STALE_PERIODS periods ago by the wall clock. A network output may fly when all four
rotor speeds are finite. In real time the link has an outage when no frame came for longer than
OUTAGE_NS: the vehicle flies on through LOST_FRAMES_FLOWN frames lost in a row (a link losing
a tenth of its datagrams loses two in a row every few seconds and three about once a minute),
and a link silent for longer is taken as gone.
Each test returns None or a ``Trip`` saying why not; the runner then sends no command and lands
the vehicle. Pure functions: no sockets, no clocks read here.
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
LOST_FRAMES_FLOWN = 4
"""Real time: frames lost in a row that the vehicle flies through on its last command."""
OUTAGE_NS = (LOST_FRAMES_FLOWN + 1) * PERIOD_US * 1000 + PERIOD_US * 1000 // 2
"""Real time: no frame for longer than this is an outage, ns. The frame after
LOST_FRAMES_FLOWN lost ones is due LOST_FRAMES_FLOWN + 1 periods after the last one, and half a
period more is its arrival's jitter. Well inside the vehicle's own offboard-loss timeout
(COM_OF_LOSS_T, PX4's default 1 s), so the LAND comes from here first."""
STAMP_RESOLUTION_US = 1000
"""ATTITUDE_QUATERNION is stamped in ms: stamps closer than this agree."""


@dataclass(frozen=True)
class Trip:
    """Why the watchdog refused a step."""

    kind: str
    """'stale' (sensor data too old or missing), 'mismatched' (a message stamped after its
    frame), 'no-frame' (real time: no frame for longer than OUTAGE_NS) or
    'nonfinite-output'."""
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


def check_outage(last_frame_ns: int, now_ns: int) -> Trip | None:
    """Real time: None unless no frame came since ``last_frame_ns`` for more than OUTAGE_NS."""
    silent_ns = now_ns - last_frame_ns
    if silent_ns > OUTAGE_NS:
        return Trip("no-frame", f"no sensor frame for {silent_ns / 1e6:.0f} ms (limit "
                    f"{OUTAGE_NS / 1e6:.0f} ms)")
    return None


def check_output(rotor_speed_rad_s) -> Trip | None:
    """None if all rotor speeds are finite."""
    values = [float(v) for v in rotor_speed_rad_s]
    if math.isfinite(sum(values)):
        return None
    return Trip("nonfinite-output", f"network output {values} rad/s")
