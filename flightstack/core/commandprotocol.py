"""The MAVLink command protocol's retransmission, once for every sender: a COMMAND_LONG goes
out again every ``codec.COMMAND_RESEND_S`` until its COMMAND_ACK arrives, with
``confirmation`` counting the resends (MAVLink's command protocol). A datagram lost to a full
receive buffer or a lossy link must not lose a LAND.

``until_acked`` is the loop; the ground-station client, the onboard link and ``command`` (a
pymavlink connection: a GCS-link script, a test, a benchmark) each give it their own send and
receive.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from flightstack.core import codec
from flightstack.core.codec import mavlink

COMMAND_TIMEOUT_S = 3.0
"""How long a ground station's command is resent without its COMMAND_ACK before it gives up,
by default: a vehicle answers between steps, within milliseconds; the margin covers a loaded
machine and a lossy link's resends (every ``codec.COMMAND_RESEND_S``). The onboard link waits
less (deploy/onboardlink.py): its control loop waits on it."""


def until_acked(send: Callable[[int], None], result: Callable[[], int | None],
                wait: Callable[[float], None], timeout_s: float) -> int | None:
    """The final MAV_RESULT of a command, or None after ``timeout_s``.

    ``send(attempt)`` sends it (attempt 0 first, the confirmation field); ``result()`` is its
    acknowledged MAV_RESULT so far (None before any; IN_PROGRESS is not final);
    ``wait(until)`` receives until the monotonic time ``until`` or an ack, whichever first.
    """
    deadline = time.monotonic() + timeout_s
    attempt, resend_at = 0, 0.0
    while True:
        acked = result()
        if acked is not None and acked != mavlink.MAV_RESULT_IN_PROGRESS:
            return acked
        now = time.monotonic()
        if now >= deadline:
            return None
        if now >= resend_at:
            send(attempt)
            attempt += 1
            resend_at = now + codec.COMMAND_RESEND_S
        wait(min(deadline, resend_at))


def command(conn, system_id: int, cmd: int, *params: float, timeout_s: float = 3.0):
    """COMMAND_LONG over a pymavlink connection to (system_id, 1) and its final COMMAND_ACK
    message, None after timeout_s."""
    acks: list = []

    def wait(until: float) -> None:
        left = until - time.monotonic()
        if left > 0:
            ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=left)
            if ack is not None and ack.command == cmd:
                acks.append(ack)

    until_acked(lambda attempt: conn.mav.send(codec.command_long(system_id, cmd, params,
                                                                  attempt)),
                lambda: acks[-1].result if acks else None, wait, timeout_s)
    return acks[-1] if acks and acks[-1].result != mavlink.MAV_RESULT_IN_PROGRESS else None
