"""AUTO.FOLLOW_TARGET against the real vehicle process, as PX4 flies it (issue M): FOLLOW_TARGET
with velocities alone (MAVSDK's missing position: an out-of-range latitude, a NaN altitude)
never moves the vehicle; a target's position puts it FLW_TGT_DST behind the target at
FLW_TGT_HT, facing it, and moving with it; a target gone silent is lost and the vehicle holds."""

from __future__ import annotations

import math
import os
import time

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from flightstack.core import codec, modes  # noqa: E402
from tests.vehicle_process import (  # noqa: E402
    command,
    recv_until,
    running_vehicle,
    wait_heartbeat,
)

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
INT32_MIN = -(2**31)


def set_param(gcs, sid: int, name: str, value: float) -> None:
    gcs.mav.param_set_send(sid, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32)
    assert recv_until(gcs, lambda m: m.param_id == name and m.param_value == value, 3.0,
                      types="PARAM_VALUE") is not None, name


def position(gcs):
    """The next LOCAL_POSITION_NED sent from now on (what waits unread is dropped)."""
    while gcs.recv_match(blocking=False) is not None:
        pass
    return recv_until(gcs, lambda m: True, 5.0, types="LOCAL_POSITION_NED")


def stream_target(gcs, seconds: float, target) -> None:
    """FOLLOW_TARGET about 10 times a second (wall time) for this long, as MAVSDK's FollowMe
    sends it; ``target(t_s)`` is (lat_e7, lon_e7, alt_m, velocity) at vehicle time t_s."""
    deadline = time.monotonic() + seconds
    t_s = position(gcs).time_boot_ms / 1000.0
    while time.monotonic() < deadline:
        lat_e7, lon_e7, alt_m, velocity = target(t_s)
        gcs.mav.follow_target_send(0, 1, lat_e7, lon_e7, alt_m, list(velocity),
                                   [math.nan] * 3, [1.0, math.nan, math.nan, math.nan],
                                   [math.nan] * 3, [math.nan] * 3, 0)
        latest = recv_until(gcs, lambda m: True, 0.1, types="LOCAL_POSITION_NED")
        t_s = latest.time_boot_ms / 1000.0 if latest else t_s


def set_mode(gcs, sid: int, mode: tuple[int, int]) -> None:
    ack = command(gcs, sid, mavlink.MAV_CMD_DO_SET_MODE,
                  mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, *mode)
    assert ack.result == ACCEPTED
    assert recv_until(gcs, lambda m: modes.mode_from_custom(m.custom_mode) == mode, 5.0,
                      types="HEARTBEAT") is not None, mode


def test_follow_target_needs_a_position_then_follows_from_behind_and_holds_when_lost(tmp_path):
    with running_vehicle(tmp_path, "--world", "empty", "--speed", "8") as vehicle:
        gcs = vehicle.gcs()
        wait_heartbeat(gcs)
        sid = vehicle.system_id
        for name, value in (("MIS_TAKEOFF_ALT", 10.0), ("FLW_TGT_HT", 10.0),
                            ("FLW_TGT_DST", 8.0), ("FLW_TGT_FA", 180.0)):
            set_param(gcs, sid, name, value)
        assert command(gcs, sid, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ACCEPTED
        assert command(gcs, sid, mavlink.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7).result == ACCEPTED
        assert recv_until(gcs, lambda m: -m.z > 9.7, 30.0, types="LOCAL_POSITION_NED")
        home = recv_until(gcs, lambda m: True, 5.0, types="GLOBAL_POSITION_INT")
        home_lat, home_lon = home.lat * 1e-7, home.lon * 1e-7
        home_amsl = (home.alt - home.relative_alt) / 1000.0

        def at(north_m: float, east_m: float) -> tuple[int, int]:
            lat, lon, _ = codec.geodetic_from_ned((north_m, east_m, 0.0), home_lat, home_lon,
                                                  home_amsl)
            return codec.degrees_e7(lat), codec.degrees_e7(lon)

        set_mode(gcs, sid, modes.FOLLOW_TARGET)
        start = position(gcs)
        stream_target(gcs, 1.5, lambda t: (INT32_MIN, INT32_MIN, math.nan, (2.0, 1.0, 0.5)))
        still = position(gcs)
        assert math.hypot(still.x - start.x, still.y - start.y) < 1.0, (start, still)

        stream_target(gcs, 4.0, lambda t: (*at(20.0, 5.0), home_amsl, (0.0, 0.0, 0.0)))
        behind = position(gcs)  # the target's course is north (it has not moved): 8 m south
        assert math.hypot(behind.x - 12.0, behind.y - 5.0) < 1.0, behind
        assert abs(-behind.z - 10.0) < 0.5, behind
        attitude = recv_until(gcs, lambda m: True, 5.0, types="ATTITUDE")
        assert abs(math.remainder(attitude.yaw, 2 * math.pi)) < 0.2, attitude  # facing it

        t0 = position(gcs).time_boot_ms / 1000.0
        stream_target(gcs, 1.5, lambda t: (*at(20.0 + 2.0 * (t - t0), 5.0), home_amsl,
                                           (2.0, 0.0, 0.0)))
        moving = position(gcs)
        assert moving.x > behind.x + 4.0 and moving.vx > 1.0, moving  # it follows north
        time.sleep(0.75)  # silent for 6 s of vehicle time: lost after 3 s, then held
        held = position(gcs)
        time.sleep(0.5)
        now = position(gcs)
        assert math.hypot(now.x - held.x, now.y - held.y) < 0.5, (held, now)
        set_mode(gcs, sid, modes.LAND)
        gcs.close()
        assert vehicle.alive()
