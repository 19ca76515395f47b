"""``mpcgps deploy`` against the real vehicle process standing on the ground, as it boots.

With ``--takeover`` the deploy process takes off first (the vehicle's own AUTO.TAKEOFF to the
training task's start altitude) and takes over at hover; a takeoff the vehicle refuses ends the
run in one line; a flight that never leaves the ground is never reported as flown. The vehicle
runs with ``--api-link onboard --lockstep``; every process is stopped by its pid.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time

import numpy as np
import pytest

from flightstack.core.codec import mavlink
from flightstack.core.policyfile import policy_metadata
from tests.process.test_deploy import (
    OFFBOARD,
    POLICY,
    TRAINING,
    check_flown,
    collect,
    deploy_cmd,
    finish,
    operator_command,
    policy_model,
    start_deploy,
    track,
)
from tests.vehicle_process import running_vehicle, wait_heartbeat

pytestmark = pytest.mark.timeout(90)

TASK_ALTITUDE_M = 1.5
"""The cylinder task's start altitude (flightstack/core/data/cylinder.json): the takeoff's."""
ON_THE_GROUND = ("--api-link", "onboard", "--lockstep", "--no-tlog")
"""A vehicle as it boots: on the ground at the world's start, disarmed."""


def error_lines(output: str) -> list[str]:
    """The deploy process's ERROR log lines."""
    return [line for line in output.splitlines() if " ERROR: " in line]


def test_a_takeover_from_the_ground_takes_off_first_and_flies_from_hover(tmp_path):
    out = tmp_path / "deploy.json"
    with running_vehicle(tmp_path, "--world", "forest", *ON_THE_GROUND) as vehicle:
        gcs = vehicle.gcs()
        wait_heartbeat(gcs)
        run = subprocess.run(deploy_cmd(vehicle, "--takeover", "--lockstep", "--max-duration",
                                        "10", "--timing-json", str(out)),
                             capture_output=True, text=True, timeout=60)
        telemetry = collect(gcs, ("LOCAL_POSITION_NED", "STATUSTEXT"), max_s=4.0)
    assert run.returncode == 0, run.stdout + run.stderr[-3000:]
    summary = json.loads(out.read_text())
    assert summary["end_reason"] == "max-duration" and summary["crash"] is None
    takeoff, takeover = summary["takeoff"], summary["takeover"]
    assert takeoff["target_altitude_m"] == TASK_ALTITUDE_M
    assert abs(takeoff["altitude_m"] - TASK_ALTITUDE_M) <= 0.05, takeoff
    assert takeoff["time_usec"] < takeoff["reached_time_usec"] < takeover["time_usec"]
    flight, = summary["flights"]
    assert flight["by"] == "deploy" and flight["end"] == "max-duration"
    assert flight["duration_s"] == summary["flight_duration_s"] == 10.0
    assert flight["left_ground"] and flight["distance_m"] > 5.0  # about 1.5 m/s
    # the vehicle's own account on the GCS link: on the ground, its takeoff, then OFFBOARD
    texts = [m.text for m in telemetry if m.get_type() == "STATUSTEXT"]
    said = [t for t in texts if t in ("Armed", "Takeoff to 1.5 m", "Mode AUTO.LOITER",
                                      "Mode OFFBOARD")]
    assert said == ["Armed", "Takeoff to 1.5 m", "Mode AUTO.LOITER", "Mode OFFBOARD"], texts
    assert not any(t.startswith(("CRASH", "Disarmed")) for t in texts), texts
    positions = [m for m in telemetry if m.get_type() == "LOCAL_POSITION_NED"]
    before = np.array([-m.z for m in positions if m.time_boot_ms * 1000 < takeoff["time_usec"]])
    assert len(before) and np.all(before < 0.1), before  # standing on the ground
    at_takeover = min(positions, key=lambda m: abs(m.time_boot_ms * 1000 - takeover["time_usec"]))
    assert abs(-at_takeover.z - TASK_ALTITUDE_M) < 0.1, at_takeover
    check_flown(flight, track(telemetry, flight))
    assert re.search(r"deploy: max-duration; flew 10\.00 s, \d+\.\d m, altitude \d\.\d\d-\d\.\d\d "
                     r"m, from t=\d+\.\d\d s \(takeover by deploy, after taking off to 1\.\d\d m\)",
                     run.stdout), run.stdout


@pytest.mark.parametrize("case", ["above-the-ceiling", "unknown-task"])
def test_a_takeoff_deploy_cannot_make_is_refused_in_one_line(tmp_path, case):
    out = tmp_path / "deploy.json"
    if case == "above-the-ceiling":  # the hallway's ceiling is 4 m: the vehicle refuses 5 m
        world, policy, args = "hallway", POLICY, ("--takeoff-altitude", "5")
        message = (r"the vehicle refused the takeoff to 5\.00 m \(MAV_RESULT 2: Takeoff altitude "
                   r"5\.00 m outside \(0\.3, 3\.70\] m\); take off from a ground station")
    else:  # a policy trained on a world deploy does not know: no altitude to take off to
        world, args = "forest", ()
        policy = policy_model(tmp_path / "p.onnx",
                              policy_metadata(dict(TRAINING, task="my-own-world")))
        message = (r"cannot take off: the policy's training task 'my-own-world' names no "
                   r"built-in world.*; give --takeoff-altitude M, or take off from a ground")
    with running_vehicle(tmp_path, "--world", world, *ON_THE_GROUND) as vehicle:
        gcs = vehicle.gcs()
        wait_heartbeat(gcs)
        cmd = deploy_cmd(vehicle, "--takeover", "--lockstep", "--timing-json", str(out), *args,
                         policy=policy)
        run = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
        beats = [m for m in collect(gcs, ("HEARTBEAT",), max_s=2.5)
                 if m.get_srcComponent() == 1]
    assert run.returncode == 1, run.stdout + run.stderr[-3000:]
    errors = error_lines(run.stderr)
    assert len(errors) == 1 and re.search(message, errors[0]), errors
    summary = json.loads(out.read_text())
    assert summary["end_reason"] == "takeoff-refused" and summary["flights"] == []
    assert summary["takeoff"] is None and summary["takeover"] is None
    assert "deploy: takeoff-refused; flew 0.00 s (no takeover)" in run.stdout
    # left on the ground disarmed (the arming before a refused takeoff is undone)
    assert beats and not beats[-1].base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED


def test_a_flight_that_never_leaves_the_ground_is_not_reported_as_flown(tmp_path):
    # An operator engages OFFBOARD on the ground (deploy without --takeover) with a policy
    # below hover thrust: the vehicle sits there to the run's cap, and its flight ends
    # never-airborne, with nothing flown.
    below_hover = policy_model(tmp_path / "below_hover.onnx", policy_metadata(TRAINING), 600.0)
    out = tmp_path / "deploy.json"
    with running_vehicle(tmp_path, "--world", "empty", *ON_THE_GROUND) as vehicle:
        gcs = vehicle.gcs()
        wait_heartbeat(gcs)
        proc, reader = start_deploy(deploy_cmd(vehicle, "--lockstep", "--max-duration", "3",
                                               "--timing-json", str(out), policy=below_hover))
        try:
            reader.wait_for(r"connected to vehicle 1", time.monotonic() + 20)
            for cmd, params in ((mavlink.MAV_CMD_DO_SET_MODE, OFFBOARD),
                                (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,))):
                operator_command(gcs, vehicle, cmd, *params)
            proc.wait(30)
        finally:
            code = finish(proc, reader)
        texts = [m.text for m in collect(gcs, ("STATUSTEXT",), max_s=2.0)]
    output = "\n".join(reader.seen)
    assert code == 0, output[-3000:]
    summary = json.loads(out.read_text())
    assert summary["end_reason"] == "max-duration" and summary["crash"] is None
    flight, = summary["flights"]
    assert flight["by"] == "operator" and flight["end"] == "never-airborne"
    assert not flight["left_ground"] and flight["altitude_max_m"] < 0.1
    assert flight["duration_s"] == 3.0 and summary["flight_duration_s"] == 0.0
    assert not any(t.startswith("CRASH") for t in texts), texts
    assert re.search(r"deploy: max-duration; never left the ground in 3\.00 s armed in "
                     r"OFFBOARD from t=", output), output[-3000:]


@pytest.mark.parametrize("value", ["0.2", "nan", "-1"])
def test_a_takeoff_altitude_not_clear_of_the_ground_is_one_clear_line(value):
    run = subprocess.run([sys.executable, "-m", "deploy", "--policy", str(POLICY), "--takeover",
                          "--takeoff-altitude", value, "--api-port", "0"],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2, run.stderr
    assert run.stderr.strip() == (f"mpcgps deploy: --takeoff-altitude must be > 0.3 m (clear "
                                  f"of the ground), got {float(value)}"), run.stderr
