"""PX4 SITL's UDP ports and system ids of vehicle instance i (docs/design.md §1): the one place
they are computed.

The vehicle binds its API port 14580+i and GCS port 18570+i; it sends the API link to 14540+i
(where MAVSDK, the ground station and deploy listen) and the GCS link to 14550 (QGroundControl,
MAVProxy). ``mpcgps sitl`` also binds PX4's onboard payload port 14280+i and sends it to 14030+i
(a camera or another payload; ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink).
"""

from __future__ import annotations

import os
from pathlib import Path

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


def payload_peer_port(instance: int) -> int:
    """Where instance i sends its payload link: the port a payload binds."""
    return 14030 + instance


def payload_port(instance: int) -> int:
    """The payload port instance i binds."""
    return 14280 + instance


def system_id(instance: int) -> int:
    """The MAVLink system id of instance i."""
    return 1 + instance


def holder(port: int) -> str:
    """Who holds a UDP port on this machine, as ' (held by NAME, pid N)', or '' when the OS does
    not say (not Linux, or the holder is another user's): for the one-line error of a busy port.

    Reads /proc/net/udp{,6} for the port's socket inode, then /proc/*/fd for the process.
    """
    inode = ""
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            rows = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for row in rows:
            fields = row.split()
            if len(fields) > 9 and int(fields[1].rsplit(":", 1)[1], 16) == port:
                inode = fields[9]
                break
        if inode:
            break
    if not inode:
        return ""
    wanted = f"socket:[{inode}]"
    for pid in (p for p in os.listdir("/proc") if p.isdigit()):
        try:
            fds = os.listdir(f"/proc/{pid}/fd")
            if any(os.readlink(f"/proc/{pid}/fd/{fd}") == wanted for fd in fds):
                name = Path(f"/proc/{pid}/comm").read_text().strip()
                return f" (held by {name}, pid {pid})"
        except OSError:
            continue
    return ""
