"""An operator's COMMAND_LONG over a pymavlink connection (a GCS-link script, a test, a
benchmark): sent again every codec.COMMAND_RESEND_S without an ack, with ``confirmation``
counting up, as the MAVLink command protocol asks. The GCS link's telemetry can fill the
connection's receive buffer on a busy machine and drop an ack; the command must survive that.
"""

from __future__ import annotations

import time

from flightstack.core import codec


def command(conn, system_id: int, cmd: int, *params: float, timeout_s: float = 3.0):
    """COMMAND_LONG to (system_id, 1) and its COMMAND_ACK, None after timeout_s."""
    deadline = time.monotonic() + timeout_s
    attempt = 0
    while time.monotonic() < deadline:
        conn.mav.send(codec.command_long(system_id, cmd, params, attempt))
        attempt += 1
        resend_at = min(deadline, time.monotonic() + codec.COMMAND_RESEND_S)
        while (left := resend_at - time.monotonic()) > 0:
            ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=left)
            if ack is not None and ack.command == cmd:
                return ack
    return None
