"""The port plan of PX4 SITL and the busy-port diagnosis (flightstack/core/ports.py)."""

from __future__ import annotations

import os
import socket

from flightstack.core import ports


def test_instance_ports_follow_px4_sitl():
    assert [ports.api_peer_port(i) for i in range(3)] == [14540, 14541, 14542]
    assert [ports.payload_port(i) for i in range(2)] == [14280, 14281]
    assert [ports.payload_peer_port(i) for i in range(2)] == [14030, 14031]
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


def test_deploy_on_a_taken_port_says_so_in_one_line_naming_port_holder_and_flag(capsys):
    from deploy.cli import main

    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        busy.bind(("127.0.0.1", 0))
        port = busy.getsockname()[1]
        policy = os.path.join(os.path.dirname(__file__), "..", "data", "policy_cylinder.onnx")
        code = main(["--policy", policy, "--api-port", str(port), "--connect-timeout", "1"])
    finally:
        busy.close()
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert f"cannot bind udp 127.0.0.1:{port} for the vehicle's API link" in err[0]
    if os.path.exists("/proc/net/udp"):
        assert f"pid {os.getpid()}" in err[0]
    assert err[0].endswith("--api-port P or --instance I binds another")
