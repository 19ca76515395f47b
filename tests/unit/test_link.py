"""The UDP link: framing identical to pymavlink, sequence numbers, batching, rejects, allow-list."""

import socket
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from flightstack.core import messages
from flightstack.core.wire import ONBOARD_ALLOWED
from flightstack.mavlink.link import DATAGRAM_BYTES, Link


@pytest.fixture
def pair():
    """A Link sending to a plain UDP socket that plays the client."""
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind(("127.0.0.1", 0))
    client.settimeout(2.0)
    link = Link("test", ("127.0.0.1", 0), client.getsockname(), 7, None)
    yield link, client
    link.close()
    client.close()


def sample_messages():
    """One of each kind the vehicle sends most, with awkward values (zeros at the end, NaN)."""
    x = np.array([1.0, -2.0, -1.5, 0.5, 0.0, 0.1, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    return [
        messages.build("ODOMETRY", messages.record(t_s=1.25, mocap_state=x)),
        messages.build("OBSTACLE_DISTANCE", messages.record(
            t_s=1.25, ranges_m=np.linspace(0.5, 6.0, 30))),
        messages.build("VISION_SPEED_ESTIMATE", messages.record(t_s=1.25)),
        messages.build("ATTITUDE_QUATERNION", messages.record(t_s=1.25)),
        mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 0, 3),
        mavlink.MAVLink_statustext_message(6, b"hello", 0, 0),
        mavlink.MAVLink_param_value_message(b"COM_OF_LOSS_T", 1.0, 9, 16, 0),
    ]


def test_frames_are_byte_identical_to_pymavlink(pair):
    link, _ = pair
    reference = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
    for seq, msg in enumerate(sample_messages()):
        reference.seq = seq
        expected = msg.pack(reference)
        assert link.pack(msg) == expected
        assert link.mav.seq == seq + 1


def test_sequence_wraps_and_batches_arrive_parsed(pair):
    link, client = pair
    link.mav.seq = 250
    for msg in sample_messages():
        link.send(msg)
    link.transmit()
    data, _ = client.recvfrom(65535)
    parser = mavlink.MAVLink(None)
    msgs = parser.parse_buffer(data)
    assert [m.get_type() for m in msgs] == [m.get_type() for m in sample_messages()]
    assert [m.get_seq() for m in msgs] == [250, 251, 252, 253, 254, 255, 0]


def test_datagrams_never_exceed_the_limit(pair):
    link, client = pair
    for _ in range(40):
        link.send(messages.build("OBSTACLE_DISTANCE", messages.record(ranges_m=np.ones(30))))
    link.transmit()
    sizes = []
    client.settimeout(0.5)
    try:
        while True:
            sizes.append(len(client.recvfrom(65535)[0]))
    except TimeoutError:
        pass
    assert sum(sizes) > 40 * 60 and max(sizes) <= DATAGRAM_BYTES and len(sizes) > 1


def test_corrupt_datagrams_are_counted_and_do_not_poison_the_next(pair):
    link, client = pair
    good = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    heartbeat = good.heartbeat_encode(6, 8, 0, 0, 0).pack(good)
    bad_crc = bytearray(heartbeat)
    bad_crc[-2] ^= 0x55
    for datagram in (heartbeat[:6], bytes(bad_crc), b"\xfd\xff" + bytes(20), heartbeat):
        client.sendto(datagram, ("127.0.0.1", link.local_port))
    received = []
    deadline = time.monotonic() + 2
    while not received and time.monotonic() < deadline:
        received += link.receive()
    assert [m.get_type() for m in received] == ["HEARTBEAT"]
    assert link.rejects["truncated"] >= 1
    assert link.rejects["bad_crc"] == 1
    assert sum(link.rejects.values()) >= 3


def test_allow_list_withholds_position():
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind(("127.0.0.1", 0))
    link = Link("api", ("127.0.0.1", 0), client.getsockname(), 1, None,
                ONBOARD_ALLOWED)
    try:
        link.send(messages.build("LOCAL_POSITION_NED", messages.record(p_ned_m=[1, 2, 3])))
        link.send(messages.build("ODOMETRY", messages.record()))
        link.send(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 0, 3))
        assert (link.withheld, link.sent) == (2, 1)
    finally:
        link.close()
        client.close()


def test_long_statustext_is_chunked(pair):
    link, client = pair
    text = "CRASH: hit an obstacle at n=4.27 e=0.00 alt=1.50 t=12.35 s"
    link.send_text(mavlink.MAV_SEVERITY_EMERGENCY, text)
    link.transmit()
    msgs = mavlink.MAVLink(None).parse_buffer(client.recvfrom(65535)[0])
    assert [m.chunk_seq for m in msgs] == [0, 1]
    assert len({m.id for m in msgs}) == 1 and msgs[0].id != 0
    assert "".join(m.text for m in msgs) == text
