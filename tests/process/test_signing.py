"""MAVLink 2 signing on the real vehicle process, with pymavlink's own signing on the client side
(issue I): signed telemetry and commands flow; every unsigned, wrongly signed and replayed
command is refused and counted; SETUP_SIGNING only on a signed link."""

from __future__ import annotations

import os
import time

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from tests.vehicle_process import command, recv_until, running_vehicle, wait_heartbeat  # noqa: E402

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))
ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
ATTEMPTS = 20


def key_file(tmp_path, key: bytes = KEY):
    path = tmp_path / "signing.key"
    path.write_text(key.hex() + "\n")
    return path


def armed(conn) -> bool:
    """Armed bit of the vehicle's next HEARTBEAT."""
    return bool(wait_heartbeat(conn, 5.0).base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


def send_arm_frames(conn, frames: list[bytes]) -> int:
    """Send raw frames; how many COMMAND_ACKs for ARM came back within a second after."""
    for frame in frames:
        conn.write(frame)
        time.sleep(0.01)
    acks = 0
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline:
        msg = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2)
        acks += msg is not None and msg.command == ARM
    return acks


def arm_frame(mav, arm: bool) -> bytes:
    """A COMMAND_LONG ARM/DISARM frame packed by this MAVLink object (signed if it signs)."""
    return mavlink.MAVLink_command_long_message(1, 1, ARM, 0, 1.0 if arm else 0.0, 0, 0, 0, 0,
                                                0, 0).pack(mav)


def test_signed_commands_work_and_unsigned_wrong_and_replayed_ones_are_refused(tmp_path):
    with running_vehicle(tmp_path, "--world", "empty", "--speed", "4", "--signing-key",
                         str(key_file(tmp_path)), "--param", "COM_DISARM_PRFLT=0") as vehicle:
        gcs = vehicle.gcs()
        gcs.setup_signing(KEY, sign_outgoing=True)
        hb = wait_heartbeat(gcs)
        assert hb.get_header().incompat_flags & 1, "telemetry is not signed"

        attacker = vehicle.api()  # unsigned, on the other link
        wait_heartbeat(attacker)
        assert send_arm_frames(attacker, [arm_frame(attacker.mav, True)] * ATTEMPTS) == 0
        assert not armed(gcs), "an unsigned arm was obeyed"

        forger = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        forger.signing.secret_key, forger.signing.sign_outgoing = OTHER_KEY, True
        forger.signing.timestamp = int((time.time() - 1420070400) * 1e5)
        wrong = [arm_frame(forger, True) for _ in range(ATTEMPTS)]
        assert send_arm_frames(attacker, wrong) == 0
        assert not armed(gcs), "an arm signed with another key was obeyed"

        recorded = arm_frame(gcs.mav, True)  # a genuine signed arm, sent once
        gcs.write(recorded)
        ack = recv_until(gcs, lambda m: m.command == ARM, 5.0, types="COMMAND_ACK")
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        assert armed(gcs)
        assert command(gcs, vehicle.system_id, ARM, 0).result == mavlink.MAV_RESULT_ACCEPTED
        assert not armed(gcs)
        assert send_arm_frames(attacker, [recorded] * ATTEMPTS) == 0
        assert not armed(gcs), "a replayed arm was obeyed"

        status = recv_until(gcs, lambda m: m.errors_comm >= 3 * ATTEMPTS, 5.0,
                            types="SYS_STATUS")
        assert status is not None, "refusals not counted in SYS_STATUS.errors_comm"
        gcs.close()
        attacker.close()
    said = (tmp_path / "vehicle.log").read_text()
    assert "Signing: refused frames on the api link" in said, said[-2000:]


def test_setup_signing_needs_a_signed_link(tmp_path):
    with running_vehicle(tmp_path / "plain", "--speed", "4") as vehicle:
        gcs = vehicle.gcs()
        wait_heartbeat(gcs)
        gcs.mav.setup_signing_send(vehicle.system_id, 1, list(KEY), 0)
        refused = recv_until(gcs, lambda m: m.text.startswith("SETUP_SIGNING refused"), 5.0,
                             types="STATUSTEXT")
        assert refused is not None
        gcs.close()
    with running_vehicle(tmp_path / "signed", "--speed", "4", "--signing-key",
                         str(key_file(tmp_path))) as vehicle:
        gcs = vehicle.gcs()
        gcs.setup_signing(KEY, sign_outgoing=True)
        wait_heartbeat(gcs)
        gcs.mav.setup_signing_send(vehicle.system_id, 1, list(OTHER_KEY), 0)
        assert recv_until(gcs, lambda m: m.text == "Signing: new key set", 5.0,
                          types="STATUSTEXT") is not None
        gcs.setup_signing(OTHER_KEY, sign_outgoing=True)
        ack = command(gcs, vehicle.system_id, mavlink.MAV_CMD_REQUEST_MESSAGE,
                      mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        gcs.close()
