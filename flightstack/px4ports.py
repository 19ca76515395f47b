"""The pytest plugin ``mpcgps px4-suite`` loads into PX4's suite: a test's MAVSDK connection to a
local port of PX4 SITL instance 0 goes to the vehicle's own port of that link instead.

PX4's tests reach the API link through ``--url``, but some name another link's port in their
source (test_mavlink_battery_status.py: ``udpout://127.0.0.1:14280``, the payload link of
px4-rc.mavlink). The vehicle a case flies against binds ports the OS picks, never PX4's
(docs/design.md §1: a PX4 started meanwhile keeps its ports, and a case never talks to a PX4
already running), so this plugin rewrites such a URL before MAVSDK opens it, as ``--url`` is
rewritten, and says so in the case's log. The map comes from the environment
(``PORTS_VARIABLE``: JSON, PX4's port -> the vehicle's); the suite's own files stay as PX4
wrote them. It runs in the suite's Python, which has ``mavsdk`` 4.x and pytest but not this
project's dependencies: it imports nothing else of the project.
"""

from __future__ import annotations

import json
import os
import re

PORTS_VARIABLE = "MPCGPS_PX4_PORTS"
"""The environment variable with the map, e.g. ``{"14280": 40123}``."""
LOOPBACK_UDPOUT = re.compile(r"^(udpout://(?:127\.0\.0\.1|localhost)):(\d+)$")
"""A URL of a client that sends first to a port on this machine, as PX4's tests name PX4's."""
CONNECTIONS = ("add_any_connection", "add_any_connection_with_forwarding",
               "add_any_connection_with_handle", "add_any_connection_with_handle_and_forwarding")
"""The ``mavsdk.Mavsdk`` methods that open a connection from a URL (their first argument)."""


def vehicle_url(url: str, ports: dict[int, int]) -> str:
    """``url`` with PX4's port replaced by the vehicle's, when it is a loopback udpout URL of a
    mapped port; else unchanged."""
    match = LOOPBACK_UDPOUT.match(url)
    if match is None or int(match.group(2)) not in ports:
        return url
    return f"{match.group(1)}:{ports[int(match.group(2))]}"


def pytest_configure(config) -> None:
    """Wrap MAVSDK's connection methods with ``vehicle_url`` when the map is set."""
    ports = {int(px4): int(own) for px4, own in
             json.loads(os.environ.get(PORTS_VARIABLE, "{}")).items()}
    if not ports:
        return
    from mavsdk import Mavsdk

    for name in CONNECTIONS:
        setattr(Mavsdk, name, _remapped(getattr(Mavsdk, name), ports))


def _remapped(method, ports: dict[int, int]):
    """``method`` opening ``vehicle_url(url)`` instead of ``url`` (printed when it differs)."""

    def connect(self, url: str, *args, **kwargs):
        own = vehicle_url(url, ports)
        if own != url:
            print(f"mpcgps px4-suite: {url} -> {own} (the vehicle's port of that link)",
                  flush=True)
        return method(self, own, *args, **kwargs)

    return connect
