"""PX4 SITL's UDP ports and system ids of vehicle instance i (docs/design.md §1): the one place
they are computed.

The vehicle binds its API port 14580+i and GCS port 18570+i; it sends the API link to 14540+i
(where MAVSDK, the ground station and deploy listen) and the GCS link to 14550 (QGroundControl,
MAVProxy).
"""

from __future__ import annotations

GCS_PEER_PORT = 14550
"""Where every instance sends its GCS link."""


def api_peer_port(instance: int) -> int:
    """Where instance i sends its API link: the port its API client binds."""
    return 14540 + instance


def api_port(instance: int) -> int:
    """The API port instance i binds."""
    return 14580 + instance


def gcs_port(instance: int) -> int:
    """The GCS port instance i binds."""
    return 18570 + instance


def system_id(instance: int) -> int:
    """The MAVLink system id of instance i."""
    return 1 + instance
