"""Cases of the stand-in suite: one that needs the vehicle PX4's way (its URL, a heartbeat
of autopilot PX4 answering on it), one that fails, one of another marker, one that PX4 flies
on its hexarotor."""

import pytest
from pymavlink import mavutil


def heartbeat(request):
    """The vehicle's HEARTBEAT at the suite's URL."""
    url = request.config.getoption("url")
    assert url.startswith("udpout://"), url
    link = mavutil.mavlink_connection("udpout:" + url[len("udpout://"):])
    link.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID,
                            0, 0, 0)
    beat = link.recv_match(type="HEARTBEAT", blocking=True, timeout=20)
    assert beat is not None
    return beat


@pytest.mark.multicopter
def test_heartbeat_from_a_px4_autopilot(request):
    beat = heartbeat(request)
    assert beat.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4
    assert beat.type == mavutil.mavlink.MAV_TYPE_QUADROTOR
    assert request.config.getoption("speed_factor") == 3.0


@pytest.mark.motor_failure_injection
def test_a_hexarotor(request):
    assert heartbeat(request).type == mavutil.mavlink.MAV_TYPE_HEXAROTOR


@pytest.mark.multicopter
def test_that_fails():
    assert 1 == 2, "on purpose"


def test_not_a_multicopter_case():
    raise AssertionError("not selected by -m multicopter")
