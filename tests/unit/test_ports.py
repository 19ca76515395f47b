"""The port plan of PX4 SITL and the busy-port diagnosis (flightstack/core/ports.py)."""

from __future__ import annotations

import os
import socket

from flightstack.core import ports


def test_instance_ports_follow_px4_sitl():
    assert [ports.api_peer_port(i) for i in range(3)] == [14540, 14541, 14542]
    assert ports.system_id(0) == 1 and ports.system_id(2) == 3


def test_holder_names_the_process_that_binds_a_udp_port():
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
        held = ports.holder(port)
        if os.path.exists("/proc/net/udp"):
            assert held.endswith(f", pid {os.getpid()})")
            assert held.startswith(" (held by ")
    finally:
        sock.close()
    assert ports.holder(port) == ""
