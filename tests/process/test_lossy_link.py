"""Lockstep over a lossy link (issue I): through a fault-injecting relay that drops, duplicates,
reorders and corrupts datagrams, an episode recovers each lost frame or command in
milliseconds (the vehicle sends an unanswered frame again, the client repeats its answer to a
frame it answered) and flies exactly the states of a clean link."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np

from flightstack.mavlink.relay import Faults, Relay
from groundstation.client import VehicleClient
from groundstation.episode import BuiltinHoldController, StartState, fly_episode
from tests.vehicle_process import running_vehicle, wait_heartbeat

START = StartState((0.0, 0.0, -1.5), 0.0, (0.8, 0.2, 0.0))
STEPS = 120
LOSSY = Faults(drop=0.05, duplicate=0.03, reorder=0.03, corrupt=0.02)


def episode_through(tmp_path, faults: Faults, seed: int):
    """One hold episode with action noise, through a relay; (rollout, stats, relay counts,
    wall seconds, vehicle log)."""
    with VehicleClient.bind(0, 1) as vehicle, Relay(vehicle.port, faults, seed) as relay, \
            running_vehicle(tmp_path, "--lockstep", "--no-tlog", "--api-remote-port",
                            str(relay.vehicle_side)):
        vehicle.wait_for_vehicle(30.0)
        wall0 = time.monotonic()
        rollout = fly_episode(vehicle, BuiltinHoldController(), START, STEPS,
                              np.random.default_rng(4), 1.0)
        wall = time.monotonic() - wall0
        stats = vehicle.stats
    return rollout, stats, relay.counts, wall, (tmp_path / "vehicle.log").read_text()


def test_lockstep_recovers_lost_frames_and_commands_and_stays_deterministic(tmp_path):
    clean, _, _, clean_wall, _ = episode_through(tmp_path / "clean", Faults(), 0)
    lossy, stats, counts, lossy_wall, log = episode_through(tmp_path / "lossy", LOSSY, 1)
    assert counts.dropped > 10 and counts.corrupted > 3 and counts.reordered > 3, counts
    assert lossy.complete and lossy.steps == clean.steps == STEPS
    np.testing.assert_array_equal(lossy.x, clean.x)  # the same flight, step for step
    np.testing.assert_array_equal(lossy.u, clean.u)
    np.testing.assert_array_equal(lossy.o, clean.o)  # no frame with a lost message was used
    assert stats.duplicate_frames > 0, "no frame was ever sent again"
    assert "controller silent" not in log, "recovery waited for the 5 s fallback"
    assert lossy_wall < clean_wall + 5.0, (lossy_wall, clean_wall)


def test_deploy_keeps_flying_in_real_time_through_a_link_losing_a_tenth(tmp_path):
    """The deployed policy, vehicle in real time, 10 % of the API link's datagrams dropped
    both ways (and some duplicated and reordered): it flies its 8 s without a crash, and its
    watchdog's view of the late frames is in the summary."""
    from tests.process.test_deploy import IN_THE_AIR, POLICY, reset_in_the_air

    out = tmp_path / "deploy.json"
    faults = Faults(drop=0.10, duplicate=0.02, reorder=0.02)
    with Relay(0, faults, 7) as relay, \
            running_vehicle(tmp_path, "--world", "empty", "--api-link", "onboard", "--no-tlog",
                            "--api-remote-port", str(relay.vehicle_side)) as vehicle:
        gcs = vehicle.gcs()
        wait_heartbeat(gcs)
        reset_in_the_air(gcs, vehicle, IN_THE_AIR)
        run = subprocess.run(
            [sys.executable, "-m", "deploy", "--policy", str(POLICY),
             "--vehicle-port", str(relay.client_side), "--takeover", "--max-duration", "8",
             "--timing-json", str(out)],
            capture_output=True, text=True, timeout=60)
        gcs.close()
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    summary = json.loads(out.read_text())
    assert summary["end_reason"] == "max-duration" and summary["crash"] is None, summary
    assert relay.counts.dropped > 20, relay.counts
    steps = summary["steps"]
    print("deploy under 10 % loss:", steps, "watchdog events:", summary["watchdog_events"])
    assert steps["commands"] > 100
