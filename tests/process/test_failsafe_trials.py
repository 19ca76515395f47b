"""The offboard-loss failsafe, 100 trials (issue I; ``pytest -m slow``): a vehicle flying the
paper's motor-level OFFBOARD from a varied state loses its command stream and must land, not
crash.

Each trial places the vehicle in the empty world at a random altitude (2-4 m), velocity (up to
3 m/s horizontally, 0.5 m/s vertically) and heading, arms it in OFFBOARD on a stream of hover
commands for 0.3 s, then stops the stream: after COM_OF_LOSS_T the vehicle switches to LAND
and must come to rest on the ground, disarmed, with no CRASH.

The motors hold the last command until the failsafe may act (COM_OF_LOSS_T), open loop, and in
motor-level OFFBOARD the ground is a crash: so the starts are at least 2 m up and sink at most
0.5 m/s, and the trials run with COM_OF_LOSS_T = FAILSAFE_LOSS_T (default 0.2 s; PX4's default
is 1 s, over which a hover command held open loop tumbles a vehicle moving at 3 m/s in about
one trial of a hundred, measured: a limit of flying the motors directly, on PX4 as here).
"""

from __future__ import annotations

import math
import os
import time

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from flightstack.core import codec, modes  # noqa: E402
from flightstack.core.params import iris_plus  # noqa: E402
from tests.vehicle_process import command, running_vehicle, wait_heartbeat  # noqa: E402

TRIALS = int(os.environ.get("FAILSAFE_TRIALS", "100"))
LOSS_T = os.environ.get("FAILSAFE_LOSS_T", "0.2")
HOVER_COMMAND = (iris_plus().hover_speed_rad_s - 100.0) / 1000.0


def accepted(ack) -> bool:
    """A COMMAND_ACK came and said ACCEPTED."""
    return ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED


def hover(api, system_id: int) -> None:
    """One motor command at the hover speed."""
    api.mav.set_actuator_control_target_send(0, 0, system_id, 1,
                                             [HOVER_COMMAND] * 4 + [0.0] * 4)


@pytest.mark.slow
def test_offboard_loss_lands_without_a_crash_in_100_of_100_trials(tmp_path):
    rng = np.random.default_rng(2026)
    outcomes = []
    with running_vehicle(tmp_path, "--world", "empty", "--speed", "8", "--no-tlog", "--param",
                         f"COM_OF_LOSS_T={LOSS_T}") as vehicle:
        gcs, api = vehicle.gcs(), vehicle.api()
        wait_heartbeat(gcs)
        wait_heartbeat(api)
        sid = vehicle.system_id
        for trial in range(TRIALS):
            altitude = rng.uniform(2.0, 4.0)
            v = (*rng.uniform(-3.0, 3.0, 2) / math.sqrt(2), rng.uniform(-0.5, 0.5))
            yaw = rng.uniform(-180.0, 180.0)
            ack = command(gcs, sid, codec.MAV_CMD_RESET, 0.0, 0.0, -altitude, yaw, *v)
            assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED, trial
            offboard = armed = False
            while not armed:  # a command stream first, as PX4 wants for OFFBOARD
                hover(api, sid)
                if not offboard:
                    offboard = accepted(command(gcs, sid, mavlink.MAV_CMD_DO_SET_MODE, 1,
                                                modes.MAIN_OFFBOARD, 0, timeout_s=0.5))
                else:
                    armed = accepted(command(gcs, sid, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1,
                                             timeout_s=0.5))
            for _ in range(3):  # a little flight on the stream, then it stops
                hover(api, sid)
                time.sleep(0.04)
            texts, rest = [], None
            deadline = time.monotonic() + 30.0
            while rest is None and time.monotonic() < deadline:
                msg = gcs.recv_match(type=["HEARTBEAT", "STATUSTEXT"], blocking=True,
                                     timeout=0.5)
                if msg is None:
                    continue
                if msg.get_type() == "STATUSTEXT":
                    texts.append(msg.text)
                elif msg.get_srcComponent() == 1 and not (
                        msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED):
                    rest = msg
            crashed = any(t.startswith("CRASH") for t in texts)
            failsafe = any("Failsafe: offboard control lost" in t for t in texts)
            outcomes.append((rest is not None and failsafe and not crashed, texts[-5:]))
        gcs.close()
        api.close()
    failures = [(i, t) for i, (ok, t) in enumerate(outcomes) if not ok]
    assert not failures, f"{len(failures)} of {TRIALS} trials did not land: {failures[:5]}"
