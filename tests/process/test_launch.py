"""The one vehicle launcher (flightstack/launch.py): the vehicle binds ports the OS picks and
reports them; the launcher never hands on a port it bound and closed."""

from __future__ import annotations

import os
import socket
import time

import pytest

from flightstack.core import ports
from flightstack.launch import launch_vehicle


def receive(sock: socket.socket, timeout_s: float) -> tuple[bytes, tuple[str, int]] | None:
    """One datagram within timeout_s, or None."""
    sock.settimeout(timeout_s)
    try:
        return sock.recvfrom(65535)
    except TimeoutError:
        return None


def test_the_vehicle_reports_the_ports_it_holds_and_sends_to_its_launchers_socket(tmp_path):
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind(("127.0.0.1", 0))  # bound first: the vehicle is told a port already held
    vehicle = launch_vehicle(["--no-tlog", "--api-remote-port", str(client.getsockname()[1]),
                              "--gcs-remote-port", "0"], tmp_path / "vehicle.log")
    try:
        assert vehicle.ports["api_remote"] == client.getsockname()[1]
        assert vehicle.ports["gcs_remote"] == vehicle.ports["payload_remote"] == 0
        for port in (vehicle.gcs_port, vehicle.api_port, vehicle.payload_port):
            assert port not in (0, 14550, 14540, 14580, 18570, 14280, 14030)
            if ports.holder(port):  # the OS says who holds it: the vehicle itself
                assert ports.holder(port).endswith(f"pid {vehicle.proc.pid})")
        got = receive(client, 10.0)
        assert got is not None and got[0][0] == 0xFD  # MAVLink 2 from the vehicle's API port
        assert got[1] == ("127.0.0.1", vehicle.api_port)
    finally:
        assert vehicle.stop() == 0
        client.close()
    assert not vehicle.alive()


def test_a_link_without_a_remote_answers_whoever_sends_to_it(tmp_path):
    vehicle = launch_vehicle(["--no-tlog", "--api-remote-port", "0", "--gcs-remote-port", "0",
                              "--no-payload-link"], tmp_path / "vehicle.log")
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert (vehicle.ports["payload_local"], vehicle.ports["payload_remote"]) == (0, 0)
        peer.bind(("127.0.0.1", 0))
        assert receive(peer, 1.5) is None  # nobody was told this port: nothing arrives
        peer.sendto(b"\x00", ("127.0.0.1", vehicle.gcs_port))  # any datagram makes a peer
        deadline = time.monotonic() + 10.0
        got = None
        while got is None and time.monotonic() < deadline:
            got = receive(peer, 1.0)
        assert got is not None and got[1] == ("127.0.0.1", vehicle.gcs_port)
    finally:
        peer.close()
        vehicle.stop()


def test_a_vehicle_that_cannot_start_fails_the_launch_at_once_with_its_own_line(tmp_path):
    t0 = time.monotonic()
    with pytest.raises(RuntimeError, match="exited with 2 before binding its links: mpcgps sitl:"
                                           " unknown world 'atlantis'"):
        launch_vehicle(["--world", "atlantis"], tmp_path / "vehicle.log")
    assert time.monotonic() - t0 < 20.0  # not the 60 s timeout


def test_a_vehicle_on_a_taken_port_says_which_who_holds_it_and_the_flag(tmp_path):
    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    busy.bind(("127.0.0.1", 0))
    port = busy.getsockname()[1]
    try:
        with pytest.raises(RuntimeError) as failed:
            launch_vehicle(["--no-tlog", "--api-port", str(port)], tmp_path / "vehicle.log")
    finally:
        busy.close()
    line = str(failed.value)
    assert f"the api link cannot bind udp 127.0.0.1:{port}: Address already in use" in line
    if os.path.exists("/proc/net/udp"):  # Linux: the OS says who holds it (this test)
        assert f"pid {os.getpid()})" in line
    assert line.endswith("--api-port P or --instance I binds another")
