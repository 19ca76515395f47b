"""The events interface's parts without a vehicle: the messages pymavlink 2.4.50 lacks, the
event table (ids, templates, texts), the metadata files and the sending side's sequences,
buffer and answers."""

from __future__ import annotations

import json
import lzma
import re

import pytest
from pymavlink.generator.mavcrc import x25crc

from flightstack.autopilot import eventtable
from flightstack.core import codec
from flightstack.core.codec import mavlink
from flightstack.mavlink import metadata
from flightstack.mavlink.eventsender import BUFFER_EVENTS, EventSender
from flightstack.mavlink.ftp import FtpPayload, FtpServer

LACKING = (codec.COMPONENT_METADATA, codec.EVENT, codec.CURRENT_EVENT_SEQUENCE,
           codec.REQUEST_EVENT, codec.RESPONSE_EVENT_ERROR)


@pytest.mark.parametrize("cls", LACKING, ids=lambda c: c.msgname)
def test_lacking_messages_have_mavgens_crc_extra_and_round_trip(cls):
    crc = x25crc((cls.msgname + " ").encode())
    for name in cls.ordered_fieldnames:
        i = cls.fieldnames.index(name)
        crc.accumulate_str(cls.fieldtypes[i] + " ")
        crc.accumulate_str(name + " ")
        if cls.array_lengths[i]:
            crc.accumulate([cls.array_lengths[i]])
    assert (crc.crc & 0xFF) ^ (crc.crc >> 8) == cls.crc_extra
    values = [b"mftp://x" if t == "char" else list(range(n)) if n else k + 1
              for k, (t, n) in enumerate(zip(cls.fieldtypes, cls.array_lengths, strict=True))]
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    decoded = mav.decode(bytearray(cls(*values).pack(mav)))
    assert decoded.get_type() == cls.msgname
    assert [getattr(decoded, name) for name in cls.fieldnames] == values


def test_event_ids_are_pxs_fnv1a_scheme():
    assert eventtable.fnv1a_32("") == 0x811C9DC5 and eventtable.fnv1a_32("a") == 0xE40C292C
    ids = {event.id for event in eventtable.EVENTS}
    assert len(ids) == len(eventtable.EVENTS) and all(i >> 24 == 1 for i in ids)


def test_every_rendering_is_its_own_event_and_templates_show_arguments_in_order():
    for event in eventtable.EVENTS:
        shown = re.findall(r"\{(\d+)\}", event.message)
        assert shown == [str(i + 1) for i in range(len(event.arguments))], event.name
        choices = [range(len(eventtable.ENUMS[a.type].phrases)) if a.type in eventtable.ENUMS
                   else (0, 7, 65535) for a in event.arguments]
        for values in _product(choices):
            text = event.render(values)
            assert eventtable.said(text) == eventtable.Said(event, values), text
    assert eventtable.said("Arming denied: Emergency geofence breach").values == (4,)
    assert eventtable.said("Mode Hold") is None


def test_every_refusal_the_commander_says_is_an_event():
    """The texts are declared in the commander and the events in the table: each arming and
    disarming refusal the commander can give (its literal texts) is one of the events."""
    from pathlib import Path

    source = Path(eventtable.__file__).with_name("commander.py").read_text()
    texts = re.findall(r'"((?:Arming|Disarming) denied: [^"{]+)"', source)
    assert len(texts) >= 6, texts
    for text in texts:
        assert eventtable.said(text) is not None, text


def _product(choices):
    if not choices:
        return [()]
    return [(v, *rest) for v in choices[0] for rest in _product(choices[1:])]


def test_metadata_files_decode_and_name_each_other():
    general = json.loads(lzma.decompress(metadata.FILES[metadata.GENERAL_PATH]))
    [events_type] = general["metadataTypes"]
    assert events_type["type"] == codec.COMP_METADATA_TYPE_EVENTS
    assert events_type["uri"] == "mftp://" + metadata.EVENTS_PATH
    assert events_type["fileCrc"] == metadata.file_crc(metadata.FILES[metadata.EVENTS_PATH])
    definitions = json.loads(lzma.decompress(metadata.FILES[metadata.EVENTS_PATH]))
    component = definitions["components"]["1"]
    denied = eventtable.said("Arming denied: no offboard signal").definition
    entry = component["event_groups"]["default"]["events"][str(denied.sub_id)]
    assert entry["message"] == "Arming denied: {1}"
    assert entry["arguments"] == [{"type": "arming_denied_reason_t", "name": "reason"}]
    reasons = component["enums"]["arming_denied_reason_t"]["entries"]
    assert reasons["4"] == {"name": "emergency_geofence_breach",
                            "description": "Emergency geofence breach"}
    message = metadata.component_metadata(1.5)
    assert message.uri == b"mftp://" + metadata.GENERAL_PATH.encode()
    assert message.time_boot_ms == 1500


def test_ftp_serves_the_metadata_read_only():
    server = FtpServer(None, lambda entries: None, files=metadata.FILES)
    path = ("/" + metadata.EVENTS_PATH).encode()
    opened = server.handle(FtpPayload(0, 0, mavlink.MAV_FTP_OPCODE_OPENFILERO, len(path), 0, 0,
                                      0, path), (255, 190))[0]
    assert opened.opcode == mavlink.MAV_FTP_OPCODE_ACK
    assert int.from_bytes(opened.data[:4], "little") == len(metadata.FILES[metadata.EVENTS_PATH])
    written = server.handle(FtpPayload(2, 0, mavlink.MAV_FTP_OPCODE_CREATEFILE, len(path), 0, 0,
                                       0, path), (255, 190))[0]
    assert written.data[0] == mavlink.MAV_FTP_ERR_FILEPROTECTED


def test_sender_numbers_buffers_and_answers_as_px4():
    sender = EventSender()
    assert sender.current_sequence().flags == codec.MAV_EVENT_CURRENT_SEQUENCE_FLAGS_RESET
    armed = eventtable.said("Armed")
    sent = [sender.publish(armed, 0.1 * k) for k in range(BUFFER_EVENTS + 5)]
    assert [e.sequence for e in sent] == list(range(1, BUFFER_EVENTS + 6))
    current = sender.current_sequence()
    assert (current.sequence, current.flags) == (BUFFER_EVENTS + 5, 0)
    again, gone = sender.answer(BUFFER_EVENTS + 5, BUFFER_EVENTS + 5, (255, 190)), \
        sender.answer(2, 2, (255, 190))
    assert again[0].get_type() == "EVENT" and again[0].sequence == BUFFER_EVENTS + 5
    assert again[0].event_time_boot_ms == round(100 * (BUFFER_EVENTS + 4))
    assert gone[0].get_type() == "RESPONSE_EVENT_ERROR"
    assert (gone[0].sequence, gone[0].sequence_oldest_available) == (2, 6)
    assert (gone[0].target_system, gone[0].target_component) == (255, 190)
    assert len(sender.answer(7, 6, (255, 190))) == BUFFER_EVENTS + 1  # a reversed range: capped
    assert sender.current_sequence_due(0.0) and not sender.current_sequence_due(2.9)
    assert sender.current_sequence_due(3.0)
