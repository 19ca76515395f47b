"""Commands survive a lost datagram: both clients retransmit a COMMAND_LONG without an ack.

The peer here is a lossy link rather than the vehicle process: it discards the first
COMMAND_LONG it receives, which the real vehicle (on loopback) never does, and acks the
next. The MAVLink command protocol asks the sender to resend with ``confirmation`` counting up.
"""

from __future__ import annotations

import contextlib
import socket
import threading
import time

import pytest

from deploy.onboardlink import OnboardLink
from flightstack.core import codec, signing
from flightstack.core.codec import mavlink
from groundstation.client import VehicleClient, VehicleError

LAND = mavlink.MAV_CMD_NAV_LAND


class LossyVehicle:
    """A socket speaking for vehicle 1/1: heartbeats to a client port (0: to whoever sends to
    it first), the first command dropped, later ones acked (accepted). Keeps every
    COMMAND_LONG it received."""

    def __init__(self, client_port: int, drop: int = 1):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port: int = self.sock.getsockname()[1]
        """Where the client's datagrams go."""
        self.client = ("127.0.0.1", client_port) if client_port else None
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.drop = drop
        self.received: list = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)

    def __enter__(self) -> LossyVehicle:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()

    def _send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.client)

    def _serve(self) -> None:
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        last_beat = 0.0
        while not self._stop.is_set():
            if self.client is not None and time.monotonic() - last_beat > 0.1:
                last_beat = time.monotonic()
                self._send(mavlink.MAVLink_heartbeat_message(
                    mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0,
                    mavlink.MAV_STATE_STANDBY, 3))
            try:
                data, addr = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            if self.client is None:
                self.client = addr
            for msg in parser.parse_buffer(data) or []:
                self._answer(msg)

    def _answer(self, msg) -> None:
        """A COMMAND_LONG: kept, and acked unless it is one of the first ``drop``."""
        if msg.get_type() != "COMMAND_LONG":
            return
        self.received.append(msg)
        if len(self.received) > self.drop:
            self._send(mavlink.MAVLink_command_ack_message(
                msg.command, mavlink.MAV_RESULT_ACCEPTED, 0, 0, msg.get_srcSystem(),
                msg.get_srcComponent()))


@contextlib.contextmanager
def connected(kind: str, peer_class=LossyVehicle, **peer_args):
    """(the peer, the ground-station client or the onboard link connected to it). The client
    binds a port the OS picks first and the peer is told it (groundstation), or the client
    speaks first to the peer's port (deploy's --vehicle-port): no port is probed and handed on."""
    if kind == "groundstation":
        with VehicleClient.bind(0, 1) as client, peer_class(client.port, **peer_args) as peer:
            client.wait_for_vehicle(5.0)
            yield peer, client
    else:
        with peer_class(0, **peer_args) as peer, \
                OnboardLink.connect(0, 1, timeout_s=5.0, vehicle_port=peer.port) as client:
            yield peer, client


@pytest.mark.parametrize("kind", ["groundstation", "deploy"])
def test_a_command_whose_datagram_is_lost_is_sent_again_and_acked(kind):
    with connected(kind) as (peer, client):
        t0 = time.monotonic()
        assert client.command(LAND, timeout_s=3.0) == mavlink.MAV_RESULT_ACCEPTED
        waited = time.monotonic() - t0
    assert [m.confirmation for m in peer.received] == [0, 1]
    assert all(m.command == LAND and m.target_system == 1 for m in peer.received)
    assert waited >= codec.COMMAND_RESEND_S * 0.9


@pytest.mark.parametrize("kind", ["groundstation", "deploy"])
def test_an_acked_command_is_sent_once(kind):
    with connected(kind, drop=0) as (peer, client):
        assert client.command(LAND, timeout_s=3.0) == mavlink.MAV_RESULT_ACCEPTED
        time.sleep(codec.COMMAND_RESEND_S * 1.5)
    assert [m.confirmation for m in peer.received] == [0]


def test_the_deploy_link_gives_up_at_its_timeout_having_resent_at_the_protocol_rate():
    """Sends at 0, 0.5 and 1.0 s, then None at 1.25 s (a quarter period of slack each way)."""
    with connected("deploy", drop=100) as (peer, client):
        t0 = time.monotonic()
        assert client.command(LAND, timeout_s=2.5 * codec.COMMAND_RESEND_S) is None
        assert time.monotonic() - t0 >= 2.5 * codec.COMMAND_RESEND_S
        deadline = time.monotonic() + 2.0
        while len(peer.received) < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
    assert [m.confirmation for m in peer.received] == [0, 1, 2]


class StaleEchoVehicle(LossyVehicle):
    """Answers every PARAM_SET of SIM_SEED with a PARAM_VALUE of ``stale`` first (a late echo
    of an earlier set) and, unless ``refuse``, then with the value set."""

    def __init__(self, client_port: int, stale: int, refuse: bool = False):
        super().__init__(client_port, drop=0)
        self.stale, self.refuse = stale, refuse

    def _answer(self, msg) -> None:
        if msg.get_type() != "PARAM_SET":
            return
        self.received.append(msg)
        asked = codec.param_from_wire(msg.param_value, msg.param_type)
        for value in (self.stale,) if self.refuse else (self.stale, asked):
            wire, kind = codec.param_to_wire(value, True)
            self._send(mavlink.MAVLink_param_value_message(b"SIM_SEED", wire, kind, 20, 19))


def test_a_late_echo_of_an_earlier_value_does_not_fail_a_parameter_set():
    with connected("groundstation", StaleEchoVehicle, stale=1_900_000_000) as (peer, client):
        client.set_parameter("SIM_SEED", 1_800_000_000, integer=True, timeout_s=3.0)
    assert codec.param_from_wire(peer.received[0].param_value,
                                 peer.received[0].param_type) == 1_800_000_000


def test_a_refused_parameter_set_names_the_value_the_vehicle_holds():
    with connected("groundstation", StaleEchoVehicle, stale=7, refuse=True) as (peer, client):
        with pytest.raises(VehicleError, match="refused SIM_SEED = 12 .it holds 7."):
            client.set_parameter("SIM_SEED", 12, integer=True, timeout_s=1.2)
    assert len(peer.received) >= 2  # resent while waiting


def test_a_signed_answer_given_again_is_a_new_frame_the_vehicle_accepts():
    # A lockstep answer repeated for a repeated frame: were it the same signed bytes, a vehicle
    # that got the first copy would refuse the second as a replay.
    key = bytes(range(32))
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    vehicle.settimeout(2.0)
    verifier = signing.Verifier(key)
    with VehicleClient.bind(0, 1, signing_key=key) as client:
        client.vehicle_address = vehicle.getsockname()
        client._send_rotor_speeds(5_000_000, [700.0, 701.0, 702.0, 703.0])
        assert client._answer_again(5_000_000) and not client._answer_again(4_950_000)
        first, again = vehicle.recv(512), vehicle.recv(512)
    vehicle.close()
    assert first != again and [verifier.check(first), verifier.check(again)] == ["", ""]
    assert first[10:-13 - 2] == again[10:-13 - 2]  # the same command for the same frame
