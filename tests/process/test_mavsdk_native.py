"""The vehicle with MAVSDK's native Python binding (``mavsdk`` 4.x: ``Mavsdk(Configuration)``,
``first_autopilot``), which PX4's own integration tests use, beside the gRPC binding the other
tests use (``mavsdk_grpc``): connect, PX4's parameters, the ground-truth stream, takeoff, land
and disarm, and failure injection as MAVSDK reports it (DISABLED while SYS_FAILURE_EN is 0:
MAVSDK reads the parameter and follows its broadcast changes) against the real vehicle
process (issue M)."""

from __future__ import annotations

import time

import pytest

mavsdk = pytest.importorskip("mavsdk", minversion="4.0")

from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk  # noqa: E402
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

from tests.vehicle_process import running_vehicle  # noqa: E402


def until(condition, timeout_s: float) -> bool:
    """Poll condition every 50 ms until it holds or timeout_s of wall time pass."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.05)
    return False


def test_native_binding_flies_and_injects_as_px4s_tests_do(tmp_path):
    with running_vehicle(tmp_path, "--world", "empty", "--speed", "3") as vehicle:
        system_mavsdk = Mavsdk(Configuration.create_with_component_type(
            ComponentType.GROUND_STATION))
        url = f"udpin://127.0.0.1:{vehicle.api_port}"  # the API link sends there
        assert system_mavsdk.add_any_connection(url) == ConnectionResult.SUCCESS
        system = system_mavsdk.first_autopilot(timeout_s=25.0)
        assert system is not None, "no autopilot"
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


def _injects(failure) -> bool:
    """Whether a magnetometer failure is injected (and undone) now."""
    try:
        failure.inject(FailureUnit.SENSOR_MAG, FailureType.OFF, 0)
        failure.inject(FailureUnit.SENSOR_MAG, FailureType.OK, 0)
        return True
    except FailureError:
        return False
