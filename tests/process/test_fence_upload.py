"""A geofence upload against the real vehicle process as PX4 answers it, with MAVSDK's native
binding (``mavsdk`` 4.x, which PX4's test/mavsdk_tests use) on the API link: the cases of PX4's
test_fence_upload.py (a malformed polygon, a bad vertex count or a non-fence item refused, the
active fence unchanged after it, the vertex count rounded), PX4's storage limit, and the
radius-0 circle that MAVSDK's geofence example sends: accepted, and dropped from the active fence
with PX4's message because it does not contain home, so that it never breaches (SYS_STATUS on the
GCS link keeps its GEOFENCE health bit) (issue M)."""

from __future__ import annotations

import math
import time

import pytest

mavsdk = pytest.importorskip("mavsdk", minversion="4.0")

from mavsdk.plugins.mission_raw import (  # noqa: E402
    MissionItem,
    MissionRaw,
    MissionRawError,
    MissionRawResult,
)
from mavsdk.plugins.telemetry import Telemetry  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from flightstack.core import codec  # noqa: E402
from tests.native_mavsdk import first_autopilot, until  # noqa: E402
from tests.vehicle_process import running_vehicle, wait_heartbeat  # noqa: E402

INCLUSION = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
EXCLUSION = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
CIRCLE_INCLUSION = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
CIRCLE_EXCLUSION = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
INVALID = MissionRawResult.INVALID_ARGUMENT
"""What MAVSDK reports for MAV_MISSION_INVALID and MAV_MISSION_INVALID_PARAM1..7."""


class Fence:
    """Fence items about home, uploaded and downloaded with MissionRaw."""

    def __init__(self, mission_raw: MissionRaw, home: tuple[float, float, float]) -> None:
        self.mission_raw = mission_raw
        self.home = home

    def item(self, command: int, param1: float, north_m: float, east_m: float):
        """(command, param1, x, y) of a fence item at a point north and east of home."""
        lat, lon, _ = codec.geodetic_from_ned((north_m, east_m, 0.0), *self.home)
        return command, param1, codec.degrees_e7(lat), codec.degrees_e7(lon)

    def upload(self, items) -> MissionRawResult:
        """Upload the items as the fence plan (the first marked current, as MAVSDK needs)."""
        raw = [MissionItem(seq, mavlink.MAV_FRAME_GLOBAL_INT, command, int(seq == 0), 0, param1,
                           0.0, 0.0, 0.0, x, y, 0.0, mavlink.MAV_MISSION_TYPE_FENCE)
               for seq, (command, param1, x, y) in enumerate(items)]
        try:
            return self.mission_raw.upload_geofence(raw)
        except MissionRawError as exc:
            return exc.result

    def stored(self) -> list:
        """The vehicle's fence plan as (command, param1, x, y)."""
        return [(i.command, i.param1, i.x, i.y) for i in self.mission_raw.download_geofence()]


def test_fence_upload_is_checked_as_px4_checks_it(tmp_path):
    with running_vehicle(tmp_path, "--world", "empty", "--speed", "3") as vehicle:
        gcs = vehicle.gcs()
        wait_heartbeat(gcs)
        system_mavsdk, system = first_autopilot(vehicle.api_port)
        telemetry = Telemetry(system)
        assert until(lambda: telemetry.health_all_ok(), 30)
        home = telemetry.home()
        fence = Fence(MissionRaw(system), (home.latitude_deg, home.longitude_deg,
                                           home.absolute_altitude_m))

        triangle = [fence.item(INCLUSION, 3.0, 3000.0 * math.cos(a), 3000.0 * math.sin(a))
                    for a in (0.0, 2.0 * math.pi / 3.0, 4.0 * math.pi / 3.0)]
        assert fence.upload(triangle) == MissionRawResult.SUCCESS
        assert fence.stored() == triangle

        def with_param1(items, param1):
            return [(command, param1, x, y) for command, _, x, y in items]

        circle = fence.item(CIRCLE_EXCLUSION, 50.0, 500.0, -500.0)
        refused = [
            ("vertex of the other command", [triangle[0], (EXCLUSION, *triangle[1][1:]),
                                             triangle[2]], INVALID),
            ("vertex of another count", [triangle[0], (INCLUSION, 4.0, *triangle[1][2:]),
                                         triangle[2]], INVALID),
            ("circle inside a polygon", [triangle[0], circle, triangle[2]], INVALID),
            *[(f"vertex count {c}", with_param1(triangle, c), INVALID)
              for c in (4.0, math.nan, math.inf, -1.0, 2.0, 64.5, 65536.0)],
            ("negative radius", [fence.item(CIRCLE_EXCLUSION, -5.0, 0.0, 0.0)], INVALID),
            ("waypoint", [(mavlink.MAV_CMD_NAV_WAYPOINT, 0.0, *triangle[0][2:])],
             MissionRawResult.UNSUPPORTED),
            ("65 items, PX4 stores 64", [circle] * 65, MissionRawResult.TOO_MANY_MISSION_ITEMS),
        ]
        for label, items, result in refused:
            assert fence.upload(items) == result, label
            assert fence.stored() == triangle, f"{label}: the active fence changed"
        for count in (2.5, 3.4):
            assert fence.upload(with_param1(triangle, count)) == MissionRawResult.SUCCESS
            assert fence.stored() == triangle, f"vertex count {count} is kept rounded"

        # MAVSDK's examples/geofence.py: a square about home and Circle(Point(0, 0), 0).
        square = [fence.item(INCLUSION, 4.0, n, e)
                  for n, e in ((-11.0, -7.5), (11.0, -7.5), (11.0, 7.5), (-11.0, 7.5))]
        no_circle = (CIRCLE_INCLUSION, 0.0, 0, 0)
        while gcs.recv_match(blocking=False) is not None:
            pass  # what came before the upload
        assert fence.upload([*square, no_circle]) == MissionRawResult.SUCCESS
        assert fence.stored() == [*square, no_circle]
        said = ""
        deadline = time.monotonic() + 10.0
        while "Geofence invalid" not in said and time.monotonic() < deadline:
            msg = gcs.recv_match(type="STATUSTEXT", blocking=True, timeout=0.5)
            said = msg.text if msg is not None else said
        assert said == "Geofence invalid, doesn't contain Home position"
        statuses = [gcs.recv_match(type="SYS_STATUS", blocking=True, timeout=5.0)
                    for _ in range(5)]
        assert all(s is not None and s.onboard_control_sensors_health
                   & mavlink.MAV_SYS_STATUS_GEOFENCE for s in statuses), "fence breached"
        assert vehicle.alive()
