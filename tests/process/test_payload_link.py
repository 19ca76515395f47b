"""The onboard payload link, PX4's third SITL link, against the real vehicle process on ports the
OS picks: it answers whoever sends to it, what one link receives goes on to the links where
someone has been heard (PX4's ``-f``), and the batteries a component reports come back from the
autopilot with their own ids and temperatures, as PX4's receiver and BATTERY_STATUS stream keep
them; SET_MESSAGE_INTERVAL -1 stops that stream on its link and 0 brings it back."""

from __future__ import annotations

import os
import socket
import time

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from flightstack.core import codec, ports  # noqa: E402
from tests.vehicle_process import command, running_vehicle, wait_heartbeat  # noqa: E402

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
BATTERY = mavlink.MAV_COMP_ID_BATTERY
OK, UNHEALTHY = mavlink.MAV_BATTERY_CHARGE_STATE_OK, mavlink.MAV_BATTERY_CHARGE_STATE_UNHEALTHY
UNKNOWN_TEMPERATURE = codec.TEMPERATURE_UNKNOWN_CDEG
STREAM_INTERVAL_MS = 2000
"""BATTERY_STATUS's default interval (0.5 Hz) on the API and GCS links."""


class Listener:
    """Every message of a pymavlink connection, with the vehicle's latest time_boot_ms; its
    socket holds what arrives while another link is read."""

    def __init__(self, conn):
        conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.conn = conn
        self.vehicle_ms = 0
        """The latest time_boot_ms of the autopilot seen (simulated time)."""

    def until(self, predicate, timeout_s: float = 30.0) -> list:
        """Messages up to the first one for which predicate holds, that one last; an
        AssertionError after timeout_s of wall time."""
        deadline = time.monotonic() + timeout_s
        seen = []
        while time.monotonic() < deadline:
            msg = self.conn.recv_match(blocking=True, timeout=0.5)
            if msg is None or msg.get_type() == "BAD_DATA" or msg.get_type().startswith(
                    "UNKNOWN_"):  # what this pymavlink cannot decode: PX4's events interface
                continue
            if msg.get_srcComponent() == 1 and hasattr(msg, "time_boot_ms"):
                self.vehicle_ms = max(self.vehicle_ms, msg.time_boot_ms)
            seen.append(msg)
            if predicate(msg):
                return seen
        raise AssertionError(f"no such message within {timeout_s} s; last: {seen[-5:]}")


def battery(conn, battery_id: int, temperature: int,
            function: int = mavlink.MAV_BATTERY_FUNCTION_ALL) -> None:
    """BATTERY_STATUS from the connection's component: 4 cells of 4 V, 80 % left (as PX4's
    test_mavlink_battery_status.py sends them)."""
    conn.mav.battery_status_send(battery_id, function, mavlink.MAV_BATTERY_TYPE_LIPO, temperature,
                                 [4000] * 4 + [65535] * 6, -1, -1, -1, 80)


def is_battery_from(component: int, battery_id: int):
    """A predicate: a BATTERY_STATUS of that id from that component."""
    return lambda msg: (msg.get_type() == "BATTERY_STATUS" and msg.get_srcComponent() == component
                        and msg.id == battery_id)


def autopilot_batteries(listener: Listener, ids: set[int]) -> tuple[dict[int, object], list]:
    """The autopilot's first BATTERY_STATUS of each id, read until every id of ``ids`` has come
    and then two more of its own pack (two more stream intervals: anything else published would
    have come too); and every message read meanwhile."""
    got: dict[int, object] = {}
    after = 0

    def done(msg) -> bool:
        nonlocal after
        if msg.get_type() == "BATTERY_STATUS" and msg.get_srcComponent() == 1:
            after += ids <= set(got) and msg.id == 0
            got.setdefault(msg.id, msg)
        return after >= 2

    return got, listener.until(done)


def heartbeat(conn) -> None:
    """A battery's HEARTBEAT."""
    conn.mav.heartbeat_send(mavlink.MAV_TYPE_BATTERY, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)


def test_the_payload_link_answers_forwards_and_keeps_the_batteries_as_px4(tmp_path):
    with running_vehicle(tmp_path, "--world", "empty", "--speed", "4") as vehicle:
        assert vehicle.payload_local_port not in (0, ports.payload_port(0),
                                                  ports.payload_peer_port(0))
        sid = vehicle.system_id
        gcs, api = Listener(vehicle.gcs()), Listener(vehicle.api())
        wait_heartbeat(gcs.conn)
        wait_heartbeat(api.conn)
        # The API client is heard (a command answered): what it may take is forwarded to it.
        ack = command(api.conn, sid, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                      mavlink.MAVLINK_MSG_ID_BATTERY_STATUS, -1)
        assert ack is not None and ack.result == ACCEPTED
        api.until(lambda msg: api.vehicle_ms > 0)
        stopped_ms = api.vehicle_ms

        payload = vehicle.payload()
        heartbeat(payload)
        assert wait_heartbeat(payload, 10.0).get_srcSystem() == sid  # it answers who sends
        other_system = vehicle.payload(source_system=sid + 1)
        other_component = vehicle.payload(source_component=BATTERY + 1)
        battery(payload, 122, 2600, mavlink.MAV_BATTERY_FUNCTION_PAYLOAD)
        battery(payload, 120, 2600)
        battery(payload, 121, UNKNOWN_TEMPERATURE)
        battery(other_system, 123, 2600)
        battery(other_component, 124, 2600)  # no instance left: the pack, 120 and 121
        sent = {(sid, BATTERY, 122), (sid, BATTERY, 120), (sid, BATTERY, 121),
                (sid + 1, BATTERY, 123), (sid, BATTERY + 1, 124)}

        # Forwarded to the API link as sent, for three intervals of its stopped stream, which
        # sends none of the autopilot's batteries meanwhile.
        forwarded = {}

        def forwarded_all_and_three_intervals_passed(msg) -> bool:
            if msg.get_type() == "BATTERY_STATUS":
                forwarded[msg.get_srcSystem(), msg.get_srcComponent(), msg.id] = msg
            return sent <= set(forwarded) and api.vehicle_ms > stopped_ms + 3 * STREAM_INTERVAL_MS

        api.until(forwarded_all_and_three_intervals_passed)
        assert set(forwarded) == sent, "the stopped stream sent the autopilot's batteries"
        assert forwarded[sid, BATTERY, 121].temperature == UNKNOWN_TEMPERATURE

        # The GCS link, where nobody has been heard, gets none of them forwarded; from the
        # autopilot it gets the pack and the two batteries PX4 takes, temperatures kept.
        got, seen = autopilot_batteries(gcs, {120, 121})
        assert set(got) == {0, 120, 121}
        assert (got[120].temperature, got[121].temperature) == (2600, UNKNOWN_TEMPERATURE)
        assert got[120].charge_state == OK and got[120].voltages[:5] == [4000] * 4 + [65535]
        assert not [m for m in seen if m.get_srcComponent() != 1], "forwarded to the GCS link"

        # The API link's stream back (interval 0): the batteries published while it was
        # stopped come once, then the pack at its rate.
        ack = command(api.conn, sid, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                      mavlink.MAVLINK_MSG_ID_BATTERY_STATUS, 0)
        assert ack is not None and ack.result == ACCEPTED
        got, _ = autopilot_batteries(api, {120, 121})
        assert set(got) == {0, 120, 121}
        assert (got[120].temperature, got[121].temperature) == (2600, UNKNOWN_TEMPERATURE)

        # A new report is published, healthy, in the same instance; silent for 5 s of
        # simulated time, the battery is published once more, unhealthy.
        reported_ms = api.vehicle_ms
        battery(payload, 120, 2700)
        back = api.until(is_battery_from(1, 120))[-1]
        assert (back.charge_state, back.temperature) == (OK, 2700)
        unhealthy = api.until(is_battery_from(1, 120))[-1]
        assert (unhealthy.charge_state, unhealthy.temperature) == (UNHEALTHY, 2700)
        assert api.vehicle_ms >= reported_ms + 5000, "unhealthy before 5 s without a report"

        # HEARTBEATs are forwarded with MAV_HB_FORW_EN = 1 (PX4's default), kept with 0;
        # the payload link takes what the API link receives, the payload being heard there.
        heartbeat(payload)
        api.until(lambda msg: msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == BATTERY)
        api.conn.mav.param_set_send(sid, 1, b"MAV_HB_FORW_EN", 0, mavlink.MAV_PARAM_TYPE_INT32)
        api.until(lambda msg: msg.get_type() == "PARAM_VALUE" and msg.param_id == "MAV_HB_FORW_EN")
        heartbeat(payload)
        payload.mav.statustext_send(mavlink.MAV_SEVERITY_INFO, b"battery says hello")
        between = api.until(lambda msg: msg.get_type() == "STATUSTEXT"
                            and msg.text == "battery says hello")
        assert between[-1].get_srcComponent() == BATTERY, "not forwarded as sent"
        assert not [m for m in between if m.get_type() == "HEARTBEAT"
                    and m.get_srcComponent() == BATTERY], "a HEARTBEAT forwarded with 0"
        api.conn.mav.statustext_send(mavlink.MAV_SEVERITY_INFO, b"companion says hello")
        heard = Listener(payload).until(lambda msg: msg.get_type() == "STATUSTEXT"
                                        and msg.text == "companion says hello")
        assert heard[-1].get_srcComponent() == 195
        for conn in (gcs.conn, api.conn, payload, other_system, other_component):
            conn.close()
