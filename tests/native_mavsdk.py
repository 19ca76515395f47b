"""MAVSDK's native Python binding (``mavsdk`` 4.x) on a vehicle process, connected as PX4's own
integration tests connect: a ground station's ``Mavsdk(Configuration)`` and
``first_autopilot``."""

from __future__ import annotations

import time

from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk


def first_autopilot(api_port: int):
    """(the Mavsdk instance, which must outlive its systems, and the autopilot's System) on
    the vehicle's API link, which sends to ``api_port``; AssertionError if none in 25 s."""
    system_mavsdk = Mavsdk(Configuration.create_with_component_type(
        ComponentType.GROUND_STATION))
    url = f"udpin://127.0.0.1:{api_port}"
    assert system_mavsdk.add_any_connection(url) == ConnectionResult.SUCCESS
    system = system_mavsdk.first_autopilot(timeout_s=25.0)
    assert system is not None, "no autopilot"
    return system_mavsdk, system


def until(condition, timeout_s: float) -> bool:
    """Poll condition every 50 ms until it holds or timeout_s of wall time pass."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.05)
    return False
