"""Failure injection as PX4 SITL answers it (issue M), against the real vehicle process: a
sensor off reads no data and loses its health bit, a stuck one repeats its readings, OK
restores it; what PX4 cannot inject is UNSUPPORTED, and with SYS_FAILURE_EN = 0 DENIED."""

from __future__ import annotations

import math
import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from flightstack.core import codec  # noqa: E402
from tests.vehicle_process import (  # noqa: E402
    command,
    recv_until,
    running_vehicle,
    wait_heartbeat,
)

INJECT = mavlink.MAV_CMD_INJECT_FAILURE
ACCEL, MAG, BARO, GPS = (mavlink.FAILURE_UNIT_SENSOR_ACCEL, mavlink.FAILURE_UNIT_SENSOR_MAG,
                         mavlink.FAILURE_UNIT_SENSOR_BARO, mavlink.FAILURE_UNIT_SENSOR_GPS)
OK, OFF, STUCK = mavlink.FAILURE_TYPE_OK, mavlink.FAILURE_TYPE_OFF, mavlink.FAILURE_TYPE_STUCK


def imu_after(gcs, n: int = 3):
    """The n-th HIGHRES_IMU from now (the injection has reached the readings)."""
    for _ in range(n):
        msg = recv_until(gcs, lambda m: True, 5.0, types="HIGHRES_IMU")
    return msg


def health(gcs) -> int:
    return recv_until(gcs, lambda m: True, 5.0, types="SYS_STATUS").onboard_control_sensors_health


def test_sensor_failures_change_the_readings_as_px4_sitl_does(tmp_path):
    with running_vehicle(tmp_path, "--world", "empty", "--speed", "4") as vehicle:
        gcs = vehicle.gcs()
        wait_heartbeat(gcs)
        sid = vehicle.system_id
        assert command(gcs, sid, INJECT, MAG, OFF, 0).result == mavlink.MAV_RESULT_DENIED
        gcs.mav.param_set_send(sid, 1, b"SYS_FAILURE_EN", *codec.param_to_wire(1, True))
        recv_until(gcs, lambda m: m.param_id == "SYS_FAILURE_EN", 3.0, types="PARAM_VALUE")

        assert command(gcs, sid, INJECT, MAG, OFF, 0).result == mavlink.MAV_RESULT_ACCEPTED
        imu = imu_after(gcs)
        assert all(math.isnan(v) for v in (imu.xmag, imu.ymag, imu.zmag)), imu
        assert not math.isnan(imu.xacc) and not math.isnan(imu.abs_pressure)
        assert not health(gcs) & mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG

        assert command(gcs, sid, INJECT, ACCEL, STUCK, 0).result == mavlink.MAV_RESULT_ACCEPTED
        stuck = [imu_after(gcs, 1).xacc for _ in range(5)]
        assert len(set(stuck)) == 1, stuck  # the sensor noise would change it every sample
        assert health(gcs) & mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL  # a stuck one reports
        assert command(gcs, sid, INJECT, BARO, OFF, 0).result == mavlink.MAV_RESULT_ACCEPTED
        assert math.isnan(imu_after(gcs).abs_pressure)
        assert not health(gcs) & mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE

        for unit in (MAG, ACCEL, BARO):
            assert command(gcs, sid, INJECT, unit, OK, 0).result == mavlink.MAV_RESULT_ACCEPTED
        imu = imu_after(gcs)
        assert not math.isnan(imu.xmag) and not math.isnan(imu.abs_pressure)
        assert len({imu_after(gcs, 1).xacc for _ in range(5)}) > 1
        assert health(gcs) & mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG

        for unit, kind in ((GPS, STUCK), (MAG, mavlink.FAILURE_TYPE_GARBAGE),
                           (mavlink.FAILURE_UNIT_SYSTEM_BATTERY, OFF)):
            ack = command(gcs, sid, INJECT, unit, kind, 0)
            assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED, (unit, kind)
        assert command(gcs, sid, INJECT, MAG, OFF, 2).result == mavlink.MAV_RESULT_DENIED
        gcs.close()
        assert vehicle.alive()
