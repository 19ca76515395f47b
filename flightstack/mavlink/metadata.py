"""The vehicle's component metadata: its event definitions, served as PX4 serves them.

A ground station asks for COMPONENT_METADATA (REQUEST_MESSAGE; MAVSDK at connection, its
core/mavlink_component_metadata.cpp), downloads the general metadata file its ``uri`` names
over MAVLink FTP, and from the file's ``metadataTypes`` the events definitions
(COMP_METADATA_TYPE_EVENTS), both ``.json.xz`` as PX4 builds them (PX4's
src/lib/component_information; MAVSDK inflates ``.xz`` and files a download under its
``fileCrc``). The definitions are libevents' JSON (mavlink/libevents
validation/schema.json), made from flightstack/autopilot/eventtable.py, and both files are
made once, at import: ``FILES`` is what the FTP server serves (flightstack/mavlink/ftp.py).
"""

from __future__ import annotations

import json
import lzma
import re
import zlib

from flightstack.autopilot import eventtable
from flightstack.core import codec

EVENTS_PATH = "etc/extras/all_events.json.xz"
"""Where the event definitions are (PX4 SITL's path)."""
GENERAL_PATH = "etc/extras/component_general.json.xz"
"""Where the general metadata file is (PX4 SITL's path)."""
URI_SCHEME = "mftp://"
"""A file on the vehicle's MAVLink FTP server."""


def definitions() -> dict:
    """The event definitions in libevents' format (version 2): the autopilot's component, its
    enums and its one event group, ``default`` (the group MAVSDK's Events plugin shows)."""
    enums = {enum.name: {"type": enum.type, "description": enum.description, "entries": {
        str(value): {"name": _entry_name(phrase), "description": phrase}
        for value, phrase in enumerate(enum.phrases)}} for enum in eventtable.ENUMS.values()}
    events = {}
    for event in eventtable.EVENTS:
        entry = {"name": event.name, "message": event.message}
        if event.description:
            entry["description"] = event.description
        if event.arguments:
            entry["arguments"] = [{"type": a.type, "name": a.name} for a in event.arguments]
        events[str(event.sub_id)] = entry
    return {"version": 2, "components": {str(eventtable.COMPONENT_ID): {
        "namespace": eventtable.NAMESPACE, "enums": enums,
        "event_groups": {"default": {"events": events}}}}}


def general(events_file: bytes) -> dict:
    """The general metadata (version 1): the one other type, the events definitions."""
    return {"version": 1, "metadataTypes": [{
        "type": codec.COMP_METADATA_TYPE_EVENTS, "uri": URI_SCHEME + EVENTS_PATH,
        "fileCrc": file_crc(events_file)}]}


def compressed(document: dict) -> bytes:
    """A JSON document as a ``.json.xz`` file (CRC32 check, which every xz decoder reads)."""
    return lzma.compress(json.dumps(document, indent=1).encode(), format=lzma.FORMAT_XZ,
                         check=lzma.CHECK_CRC32)


def file_crc(data: bytes) -> int:
    """The CRC32 (zlib's) of a served file, which a client's cache keys it by."""
    return zlib.crc32(data)


def component_metadata(t_s: float):
    """COMPONENT_METADATA: the general file's uri and CRC, at t_s of the vehicle's clock."""
    return codec.COMPONENT_METADATA(codec.time_boot_ms(t_s), file_crc(FILES[GENERAL_PATH]),
                                    (URI_SCHEME + GENERAL_PATH).encode())


def _entry_name(phrase: str) -> str:
    """An enum entry's name from its phrase (libevents: lower case, digits, underscores)."""
    return re.sub(r"[^a-z0-9]+", "_", phrase.lower()).strip("_")


_EVENTS_FILE = compressed(definitions())
FILES = {EVENTS_PATH: _EVENTS_FILE, GENERAL_PATH: compressed(general(_EVENTS_FILE))}
"""The metadata files by FTP path, made at import."""
