"""PX4's events interface against the real vehicle process: with pymavlink, COMPONENT_METADATA
names the general metadata file, both metadata files download over MAVLink FTP and decode,
CURRENT_EVENT_SEQUENCE comes flagged RESET before the first event, a refused arming is an
EVENT with its id, sequence and reason, REQUEST_EVENT sends it again and answers a sequence no
longer buffered RESPONSE_EVENT_ERROR; with MAVSDK's native Events plugin, which downloads the
definitions itself, the refusal arrives decoded as PX4's tests observe events."""

from __future__ import annotations

import json
import lzma
import os
import struct
import threading

import pytest

os.environ.setdefault("MAVLINK20", "1")

mavsdk = pytest.importorskip("mavsdk", minversion="4.0")

from mavsdk.plugins.action import Action, ActionError  # noqa: E402
from mavsdk.plugins.events import Events, LogLevel  # noqa: E402

from flightstack.autopilot import eventtable  # noqa: E402
from flightstack.core import codec, modes  # noqa: E402
from flightstack.core.codec import mavlink  # noqa: E402
from flightstack.mavlink.ftp import DATA_BYTES  # noqa: E402
from tests.native_mavsdk import first_autopilot  # noqa: E402
from tests.process.test_param_ftp import FtpClient  # noqa: E402
from tests.vehicle_process import recv_until, running_vehicle, wait_heartbeat  # noqa: E402

DENIED_IN_LAND = "Arming denied: switch out of LAND first"
"""What the commander says to an arming in LAND."""


def download(client: FtpClient, path: str) -> bytes:
    """A file read by ReadFile, block by block."""
    opened = client.ask(mavlink.MAV_FTP_OPCODE_OPENFILERO, path.encode() + b"\0")
    assert opened.opcode == mavlink.MAV_FTP_OPCODE_ACK, path
    size = struct.unpack("<I", opened.data[:4])[0]
    data = b""
    while len(data) < size:
        block = client.ask(mavlink.MAV_FTP_OPCODE_READFILE, offset=len(data), size=DATA_BYTES)
        data += block.data[:block.size]
    client.ask(mavlink.MAV_FTP_OPCODE_TERMINATESESSION)
    return data


def command(conn, system_id: int, cmd: int, *params: float) -> None:
    """COMMAND_LONG to the autopilot."""
    conn.mav.command_long_send(system_id, 1, cmd, 0, *(list(params) + [0.0] * (7 - len(params))))


def land_mode(conn, system_id: int) -> None:
    """DO_SET_MODE AUTO.LAND (allowed on the ground; arming is then refused)."""
    command(conn, system_id, mavlink.MAV_CMD_DO_SET_MODE,
            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, *modes.LAND)
    assert recv_until(conn, lambda m: m.command == mavlink.MAV_CMD_DO_SET_MODE, 5.0,
                      "COMMAND_ACK").result == mavlink.MAV_RESULT_ACCEPTED


def test_pymavlink_metadata_event_resend_and_sequence(tmp_path):
    with running_vehicle(tmp_path, "--world", "empty", "--speed", "3") as vehicle:
        gcs = vehicle.gcs(dialect="common")
        wait_heartbeat(gcs)
        current = recv_until(gcs, lambda m: True, 5.0, "CURRENT_EVENT_SEQUENCE")
        assert current.flags == codec.MAV_EVENT_CURRENT_SEQUENCE_FLAGS_RESET, current

        command(gcs, vehicle.system_id, mavlink.MAV_CMD_REQUEST_MESSAGE,
                codec.COMPONENT_METADATA.id)
        meta = recv_until(gcs, lambda m: True, 5.0, "COMPONENT_METADATA")
        assert meta is not None and meta.uri.startswith(b"mftp://")
        client = FtpClient(gcs, vehicle.system_id)
        general_file = download(client, meta.uri.decode().removeprefix("mftp://"))
        general = json.loads(lzma.decompress(general_file))
        [events_type] = general["metadataTypes"]
        assert events_type["type"] == codec.COMP_METADATA_TYPE_EVENTS
        definitions = json.loads(lzma.decompress(download(
            client, events_type["uri"].removeprefix("mftp://"))))
        denied = eventtable.said(DENIED_IN_LAND)
        group = definitions["components"]["1"]["event_groups"]["default"]["events"]
        assert group[str(denied.definition.sub_id)]["message"] == "Arming denied: {1}"

        command(gcs, vehicle.system_id, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                codec.COMPONENT_METADATA.id, 200_000)  # streamed when asked, 5 Hz
        streamed = [recv_until(gcs, lambda m: True, 5.0, "COMPONENT_METADATA") for _ in range(3)]
        assert all(m is not None and m.uri == meta.uri for m in streamed)
        assert streamed[2].time_boot_ms - streamed[1].time_boot_ms == 200
        command(gcs, vehicle.system_id, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                codec.COMPONENT_METADATA.id, -1)

        land_mode(gcs, vehicle.system_id)
        command(gcs, vehicle.system_id, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        got = {}
        recv_until(gcs, lambda m: got.setdefault(m.get_type(), m) and len(got) == 2, 5.0,
                   ["EVENT", "COMMAND_ACK"])  # the EVENT is said, then the command answered
        event = got.get("EVENT")
        assert event is not None and event.id == denied.definition.id, got
        assert got["COMMAND_ACK"].result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED  # PX4's
        assert event.arguments[0] == denied.values[0] == 1 and event.log_levels == 0x22
        assert (event.destination_system, event.destination_component) == (0, 0)

        gcs.mav.send(codec.REQUEST_EVENT(vehicle.system_id, 1, event.sequence, event.sequence))
        again = recv_until(gcs, lambda m: True, 5.0, "EVENT")
        assert (again.sequence, again.id, again.arguments) == (event.sequence, event.id,
                                                                event.arguments)
        gcs.mav.send(codec.REQUEST_EVENT(vehicle.system_id, 1, 0, 0))
        gone = recv_until(gcs, lambda m: True, 5.0, "RESPONSE_EVENT_ERROR")
        assert gone.sequence == 0 and gone.sequence_oldest_available == 1
        assert gone.reason == codec.MAV_EVENT_ERROR_REASON_UNAVAILABLE
        current = recv_until(gcs, lambda m: True, 5.0, "CURRENT_EVENT_SEQUENCE")
        assert (current.sequence, current.flags) == (event.sequence, 0)
        assert vehicle.alive()


def test_mavsdk_events_plugin_receives_the_refusal_decoded(tmp_path):
    with running_vehicle(tmp_path, "--world", "empty", "--speed", "3") as vehicle:
        system_mavsdk, system = first_autopilot(vehicle.api_port)
        received, seen = [], threading.Event()

        def on_event(event, _user_data):
            received.append(event)
            if "Arming denied" in event.message:
                seen.set()

        events = Events(system)
        events.subscribe_events(on_event)
        gcs = vehicle.gcs()
        wait_heartbeat(gcs)
        land_mode(gcs, vehicle.system_id)
        with pytest.raises(ActionError):
            Action(system).arm()
        assert seen.wait(30.0), f"no arming event: {[e.message for e in received]}"
        event = next(e for e in received if "Arming denied" in e.message)
        assert event.message == DENIED_IN_LAND
        assert "switch out of LAND first" in event.message  # the reason, decoded
        assert (event.event_namespace, event.event_name) == ("px4", "commander_arm_denied")
        assert event.log_level == LogLevel.CRITICAL
        assert vehicle.alive()
