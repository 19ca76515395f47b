"""MAVLink FTP and ``@PARAM/param.pck`` against the real vehicle process (issue M): MAVSDK's
native Ftp plugin, as PX4's test_param_ftp.py drives it, downloads the file equal bit for bit
to every PARAM_VALUE, with defaults flagged exactly where values differ; an uploaded entry
changes its parameter and is broadcast; a corrupt upload is refused and changes nothing; an
out-of-range entry is refused and said while the others apply. With pymavlink, a download by
ReadFile equals PARAM_REQUEST_LIST, and malformed FTP requests get NAKs while the vehicle
keeps running."""

from __future__ import annotations

import os
import struct
import threading
import time

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")

mavsdk = pytest.importorskip("mavsdk", minversion="4.0")

from mavsdk.plugins.ftp import Ftp, FtpResult  # noqa: E402
from mavsdk.plugins.param import Param  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from flightstack.autopilot.paramtable import param_specs, speed_scaled_timeouts  # noqa: E402
from flightstack.mavlink.ftp import DATA_BYTES, FtpPayload  # noqa: E402
from tests.native_mavsdk import first_autopilot  # noqa: E402
from tests.unit.test_parampck import decode  # noqa: E402
from tests.vehicle_process import recv_until, running_vehicle, wait_heartbeat  # noqa: E402

NAK = mavlink.MAV_FTP_OPCODE_NAK


def transfer(start, timeout_s: float = 60.0) -> FtpResult:
    """Run an Ftp *_async call to its end (MAVSDK calls back NEXT until then)."""
    results, done = [], threading.Event()

    def on_progress(result, _progress, _user_data):
        if result != FtpResult.NEXT and not done.is_set():
            results.append(result)
            done.set()

    start(on_progress)
    assert done.wait(timeout_s), "FTP transfer did not finish"
    return results[0]


def int_bits(value: int) -> int:
    return struct.unpack("<I", struct.pack("<i", value))[0]


def float_bits(value: float) -> int:
    return struct.unpack("<I", struct.pack("<f", value))[0]


def test_mavsdk_download_upload_and_refused_upload(tmp_path):
    defaults = {spec.name: spec for spec in param_specs(1, 0)}
    with running_vehicle(tmp_path, "--world", "empty", "--speed", "3") as vehicle:
        gcs = vehicle.gcs()
        wait_heartbeat(gcs)
        system_mavsdk, system = first_autopilot(vehicle.api_port)
        param, ftp = Param(system), Ftp(system)
        param.set_param_float("MPC_XY_P", 1.5)
        param.set_param_int("RTL_TYPE", 2)

        everything = param.get_all_params()
        expected = {p.name: (3, int_bits(p.value)) for p in everything.int_params}
        expected.update({p.name: (4, float_bits(p.value)) for p in everything.float_params})
        assert set(expected) == set(defaults)
        local = tmp_path / "download"
        local.mkdir()  # MAVSDK's burst download does not create it
        assert transfer(lambda cb: ftp.download_async(
            "@PARAM/param.pck?withdefaults=1", str(local), True, cb)) == FtpResult.SUCCESS
        magic, num, total, entries = decode((local / "param.pck?withdefaults=1").read_bytes())
        assert (magic, num, total) == (0x671C, len(defaults), len(defaults))
        assert {e.name: (e.pck_type, e.value_bits) for e in entries} == expected
        flagged = {e.name: e.default_bits for e in entries if e.default_bits is not None}
        at_speed = {name: int_bits(int(defaults[name].default)) if defaults[name].integer
                    else float_bits(defaults[name].default)
                    for name in speed_scaled_timeouts(3.0)}  # set by rcS's rule at 3x
        assert flagged == {"MPC_XY_P": float_bits(0.95), "RTL_TYPE": int_bits(0), **at_speed}

        assert transfer(lambda cb: ftp.download_async(
            "@PARAM/param.pck", str(local), True, cb)) == FtpResult.SUCCESS
        magic, _, _, entries = decode((local / "param.pck").read_bytes())
        assert magic == 0x671B and all(e.default_bits is None for e in entries)
        assert ftp.list_directory("/").entries == []

        upload = tmp_path / "upload" / "param.pck"
        upload.parent.mkdir()
        body = bytes([4, 7 << 4]) + b"MPC_XY_P" + struct.pack("<f", 0.5)
        upload.write_bytes(struct.pack("<HHH", 0x671B, 1, 6 + len(body)) + body)
        assert transfer(lambda cb: ftp.upload_async(str(upload), "@PARAM", cb)) == \
            FtpResult.SUCCESS
        assert recv_until(gcs, lambda m: (m.param_id, m.param_value) == ("MPC_XY_P", 0.5),
                          5.0, "PARAM_VALUE"), "no broadcast on the GCS link"
        assert param.get_param_float("MPC_XY_P") == 0.5

        upload.write_bytes(struct.pack("<HHH", 0x671B, 2, 6 + len(body)) + body)  # says 2
        assert transfer(lambda cb: ftp.upload_async(str(upload), "@PARAM", cb)) == \
            FtpResult.PROTOCOL_ERROR  # TerminateSession NAKed
        assert param.get_param_float("MPC_XY_P") == 0.5

        too_high = defaults["MPC_XY_P"].maximum + 1.0  # refused, as PARAM_SET refuses it
        body = b"".join(bytes([4, (len(name) - 1) << 4]) + name.encode() + struct.pack("<f", x)
                        for name, x in (("MPC_XY_P", too_high), ("MIS_TAKEOFF_ALT", 4.0)))
        upload.write_bytes(struct.pack("<HHH", 0x671B, 2, 6 + len(body)) + body)
        assert transfer(lambda cb: ftp.upload_async(str(upload), "@PARAM", cb)) == \
            FtpResult.SUCCESS
        assert recv_until(gcs, lambda m: m.text.startswith("Parameter refused: MPC_XY_P"), 5.0,
                          "STATUSTEXT"), "no refusal said"
        assert param.get_param_float("MPC_XY_P") == 0.5
        assert param.get_param_float("MIS_TAKEOFF_ALT") == 4.0
        assert vehicle.alive()


class FtpClient:
    """FILE_TRANSFER_PROTOCOL requests by hand over a pymavlink connection."""

    def __init__(self, conn, system_id: int):
        self.conn, self.system_id, self.seq = conn, system_id, 0

    def ask(self, opcode: int, data: bytes = b"", offset: int = 0, size: int | None = None,
            payload: bytes | None = None) -> FtpPayload:
        """The reply to one request (or to a raw payload)."""
        self.seq += 1
        if payload is None:
            payload = FtpPayload(self.seq, 0, opcode, len(data) if size is None else size, 0,
                                 0, offset, data.ljust(DATA_BYTES, b"\0")).encode()
        self.conn.mav.file_transfer_protocol_send(0, self.system_id, 1, list(payload))
        reply = recv_until(self.conn, lambda m: True, 5.0, "FILE_TRANSFER_PROTOCOL")
        assert reply is not None, f"no FTP reply to opcode {opcode}"
        return FtpPayload.decode(bytes(reply.payload))


def test_pymavlink_download_equals_param_list_and_malformed_requests_get_naks(tmp_path):
    with running_vehicle(tmp_path, "--world", "empty", "--speed", "3") as vehicle:
        gcs = vehicle.gcs()
        wait_heartbeat(gcs)
        client = FtpClient(gcs, vehicle.system_id)
        opened = client.ask(mavlink.MAV_FTP_OPCODE_OPENFILERO, b"@PARAM/param.pck\0")
        size = struct.unpack("<I", opened.data[:4])[0]
        data = b""
        while len(data) < size:
            block = client.ask(mavlink.MAV_FTP_OPCODE_READFILE, offset=len(data),
                               size=DATA_BYTES)
            assert block.opcode == mavlink.MAV_FTP_OPCODE_ACK and block.offset == len(data)
            data += block.data[:block.size]
        assert client.ask(mavlink.MAV_FTP_OPCODE_TERMINATESESSION).opcode == \
            mavlink.MAV_FTP_OPCODE_ACK
        _, num, _, entries = decode(data)

        gcs.mav.param_request_list_send(vehicle.system_id, 1)
        values = {}
        deadline = time.monotonic() + 30.0
        while len(values) < num and time.monotonic() < deadline:
            msg = recv_until(gcs, lambda m: True, 5.0, "PARAM_VALUE")
            if msg is not None:
                values[msg.param_id] = float_bits(msg.param_value)  # INT32 bytewise as PX4
        assert {e.name: e.value_bits for e in entries} == values

        rng = np.random.default_rng(7)
        malformed = [FtpPayload(100, 0, mavlink.MAV_FTP_OPCODE_READFILE, 250, 0, 0, 0,
                                bytes(DATA_BYTES)).encode(),                    # size > 239
                     FtpPayload(200, 0, mavlink.MAV_FTP_OPCODE_OPENFILERO, 239, 0, 0, 0,
                                b"x" * DATA_BYTES).encode(),                    # no NUL
                     FtpPayload(300, 3, mavlink.MAV_FTP_OPCODE_WRITEFILE, 8, 0, 0, 0,
                                bytes(DATA_BYTES)).encode()]                    # no session
        malformed += [rng.integers(0, 256, 251, dtype=np.uint8).tobytes() for _ in range(40)]
        codes = [client.ask(0, payload=p) for p in malformed]
        assert [r.data[0] for r in codes[:3]] == [
            mavlink.MAV_FTP_ERR_INVALIDDATASIZE, mavlink.MAV_FTP_ERR_FILENOTFOUND,
            mavlink.MAV_FTP_ERR_INVALIDSESSION]
        assert all(r.opcode == NAK for r in codes[:3])
        wait_heartbeat(gcs, 5.0)
        gcs.mav.param_request_read_send(vehicle.system_id, 1, b"MPC_XY_P", -1)
        assert recv_until(gcs, lambda m: m.param_id == "MPC_XY_P", 5.0, "PARAM_VALUE")
        assert vehicle.alive()
