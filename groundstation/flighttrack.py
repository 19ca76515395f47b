"""What a test flight did, from the vehicle's GCS-link telemetry: path, height, speed, cause.

A deployed policy never sees position; the evaluator reads it afterwards from the GCS link's
``.tlog`` (LOCAL_POSITION_NED at its stream rate), as a person with QGroundControl would. From
that track come the figures that tell a sinking policy from one that meets a tree: the mean
sink rate, the altitude range and the path length, and the crash's cause.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pymavlink import mavutil

from flightstack.core import codec
from flightstack.core.geometry import signed_distance
from flightstack.core.world import World

CAUSES = ("none", "ground", "tree", "wall", "above the obstacles", "other")
"""How a flight ended: no crash, or what it crashed into."""


@dataclass(frozen=True, eq=False)
class Track:
    """Time (n,) s since takeover, positions (n, 3) and velocities (n, 3), local NED."""

    t_s: np.ndarray
    p_ned_m: np.ndarray
    v_ned_m_s: np.ndarray

    def until(self, t_s: float) -> Track:
        """The track up to t_s after the takeover."""
        kept = self.t_s <= t_s
        return Track(self.t_s[kept], self.p_ned_m[kept], self.v_ned_m_s[kept])

    @property
    def altitude_m(self) -> np.ndarray:
        """Height above the ground (n,)."""
        return -self.p_ned_m[:, 2]

    @property
    def horizontal_speed_m_s(self) -> np.ndarray:
        """Speed over the ground (n,)."""
        return np.hypot(self.v_ned_m_s[:, 0], self.v_ned_m_s[:, 1])

    @property
    def path_length_m(self) -> float:
        """Horizontal length of the path flown."""
        steps = np.diff(self.p_ned_m[:, :2], axis=0)
        return float(np.sum(np.hypot(steps[:, 0], steps[:, 1])))

    @property
    def sink_rate_m_s(self) -> float:
        """Mean descent rate: altitude lost per second over the flight (negative: climbed)."""
        if len(self.t_s) < 2 or self.t_s[-1] <= self.t_s[0]:
            return 0.0
        return float((self.altitude_m[0] - self.altitude_m[-1]) / (self.t_s[-1] - self.t_s[0]))

    @property
    def altitude_range_m(self) -> tuple[float, float]:
        """(lowest, highest) altitude; NaNs for an empty track."""
        if len(self.t_s) == 0:
            return math.nan, math.nan
        return float(self.altitude_m.min()), float(self.altitude_m.max())


def height_trend_text(sink_rate_m_s: float) -> str:
    """A mean sink rate (m/s, negative: climbed) in plain words: 'sinks 6 mm/s',
    'climbs 0.25 m/s', or 'holds its height' when it rounds to 0 mm/s ('height trend unknown'
    for NaN). Rates under 0.1 m/s are given in whole mm/s, so that a slow drift reads as a
    number rather than as 0.00 m/s."""
    if not math.isfinite(sink_rate_m_s):
        return "height trend unknown"
    mm_s = round(codec.mm_from_m(abs(sink_rate_m_s)))
    if mm_s == 0:
        return "holds its height"
    rate = f"{mm_s} mm/s" if mm_s < 100 else f"{abs(sink_rate_m_s):.2f} m/s"
    return f"{'sinks' if sink_rate_m_s > 0 else 'climbs'} {rate}"


def read_track(tlog: Path | None, takeover_usec: int) -> Track:
    """The LOCAL_POSITION_NED messages of a GCS-link tlog from the takeover on (empty if none)."""
    rows = []
    if tlog is not None:
        reader = mavutil.mavlink_connection(str(tlog))
        while (msg := reader.recv_match(type="LOCAL_POSITION_NED")) is not None:
            t_s = codec.seconds_from_usec(codec.usec_from_boot_ms(msg.time_boot_ms)
                                          - takeover_usec)
            if t_s >= 0.0:
                rows.append((t_s, msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz))
    a = np.array(rows, dtype=np.float64).reshape(-1, 7)
    return Track(a[:, 0], a[:, 1:4], a[:, 4:7])


def crash_cause(crash_text: str, world: World, p_ned_m) -> str:
    """One of CAUSES from the vehicle's ``CRASH: …`` text ('' = no crash) and where it ended.

    An obstacle hit is a tree or a wall by which is nearer to the final position.
    """
    if not crash_text:
        return "none"
    if "ground" in crash_text or "hard landing" in crash_text:
        return "ground"
    if "above the obstacles" in crash_text:
        return "above the obstacles"
    if "obstacle" not in crash_text:
        return "other"
    p = np.asarray(p_ned_m, dtype=np.float64)
    cylinders, walls = world.obstacles_near(p[0], p[1], 3.0)
    to_tree = signed_distance(p, cylinders, np.empty((0, 6)), np.inf, False)
    to_wall = signed_distance(p, np.empty((0, 4)), walls, np.inf, False)
    return "tree" if to_tree <= to_wall else "wall"
