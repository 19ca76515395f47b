"""The vehicle with MAVSDK's native Python binding (``mavsdk`` 4.x: ``Mavsdk(Configuration)``,
``first_autopilot``), which PX4's own integration tests use, beside the gRPC binding the other
tests use (``mavsdk_grpc``): connect, PX4's parameters, the ground-truth stream, takeoff, land
and disarm, failure injection as MAVSDK reports it (DISABLED while SYS_FAILURE_EN is 0:
MAVSDK reads the parameter and follows its broadcast changes), and the telemetry of PX4's
streams the vehicle serves on request (altitude, fixed-wing metrics, the global origin)
against the real vehicle process (issue M)."""

from __future__ import annotations

import math

import pytest

mavsdk = pytest.importorskip("mavsdk", minversion="4.0")

from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.failure import (  # noqa: E402
    Failure,
    FailureError,
    FailureResult,
    FailureType,
    FailureUnit,
)
from mavsdk.plugins.param import Param  # noqa: E402
from mavsdk.plugins.telemetry import Telemetry  # noqa: E402

from tests.native_mavsdk import first_autopilot, until  # noqa: E402
from tests.vehicle_process import running_vehicle  # noqa: E402


def test_native_binding_flies_and_injects_as_px4s_tests_do(tmp_path):
    with running_vehicle(tmp_path, "--world", "empty", "--speed", "3") as vehicle:
        system_mavsdk, system = first_autopilot(vehicle.api_port)
        action, param, telemetry = Action(system), Param(system), Telemetry(system)
        failure = Failure(system)
        assert until(lambda: telemetry.health_all_ok() and telemetry.health().is_armable, 30)

        assert param.get_param_int("EKF2_HGT_REF") == 1  # PX4's, accepted and stored
        param.set_param_float("MIS_TAKEOFF_ALT", 4.0)
        assert param.get_param_float("MIS_TAKEOFF_ALT") == 4.0
        telemetry.set_rate_ground_truth(15.0)  # raises unless ACCEPTED
        assert until(lambda: telemetry.ground_truth().latitude_deg != 0.0, 10)

        failure_result = FailureResult.SUCCESS
        try:
            failure.inject(FailureUnit.SENSOR_MAG, FailureType.OFF, 0)
        except FailureError as exc:
            failure_result = exc.result
        assert failure_result == FailureResult.DISABLED, failure_result
        param.set_param_int("SYS_FAILURE_EN", 1)
        assert until(lambda: _injects(failure), 5), "failure injection still refused"

        action.arm()
        action.takeoff()
        assert until(lambda: telemetry.position().relative_altitude_m > 3.5, 30), "no climb"
        action.land()
        assert until(lambda: not telemetry.armed(), 60), "did not land and disarm"
        assert vehicle.alive()


def test_native_binding_reads_altitude_metrics_and_the_origin(tmp_path):
    """MAVSDK's set_rate_altitude and set_rate_fixedwing_metrics are ACCEPTED (they raise
    otherwise) and their samples say the vehicle on the ground at PX4's SITL home: ALTITUDE
    at 488 m AMSL, 0 locally; VFR_HUD with PX4's NaN airspeed and 0 % throttle disarmed;
    get_gps_global_origin (REQUEST_MESSAGE) the origin."""
    with running_vehicle(tmp_path, "--world", "empty", "--speed", "3") as vehicle:
        system_mavsdk, system = first_autopilot(vehicle.api_port)
        telemetry = Telemetry(system)
        telemetry.set_rate_altitude(5.0)
        telemetry.set_rate_fixedwing_metrics(5.0)
        assert until(lambda: telemetry.altitude().timestamp_us > 0, 10), "no ALTITUDE"
        altitude = telemetry.altitude()
        assert abs(altitude.altitude_amsl_m - 488.0) < 0.2, altitude
        assert abs(altitude.altitude_local_m) < 0.2 and abs(altitude.altitude_relative_m) < 0.2
        assert until(lambda: telemetry.fixedwing_metrics().absolute_altitude_m > 0, 10)
        metrics = telemetry.fixedwing_metrics()
        assert math.isnan(metrics.airspeed_m_s) and metrics.throttle_percentage == 0.0
        origin = telemetry.get_gps_global_origin()
        assert abs(origin.latitude_deg - 47.397742) < 1e-7
        assert abs(origin.longitude_deg - 8.545594) < 1e-7
        assert origin.altitude_m == pytest.approx(488.0, abs=1e-3)  # float32 in MAVSDK


def _injects(failure) -> bool:
    """Whether a magnetometer failure is injected (and undone) now."""
    try:
        failure.inject(FailureUnit.SENSOR_MAG, FailureType.OFF, 0)
        failure.inject(FailureUnit.SENSOR_MAG, FailureType.OK, 0)
        return True
    except FailureError:
        return False
