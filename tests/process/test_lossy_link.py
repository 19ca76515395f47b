"""Lockstep over a lossy link (issue I): through a fault-injecting relay that drops, duplicates,
reorders and corrupts datagrams, an episode recovers each lost frame or command in
milliseconds (the vehicle sends an unanswered frame again, the client repeats its answer to a
frame it answered) and flies exactly the states of a clean link."""

from __future__ import annotations

import time

import numpy as np

from flightstack.processes import free_udp_port
from flightstack.relay import Faults, Relay
from groundstation.client import VehicleClient
from groundstation.episode import BuiltinHoldController, StartState, fly_episode
from tests.vehicle_process import running_vehicle

START = StartState((0.0, 0.0, -1.5), 0.0, (0.8, 0.2, 0.0))
STEPS = 120
LOSSY = Faults(drop=0.05, duplicate=0.03, reorder=0.03, corrupt=0.02)


def episode_through(tmp_path, faults: Faults, seed: int):
    """One hold episode with action noise, through a relay; (rollout, stats, relay counts,
    wall seconds, vehicle log)."""
    client_port = free_udp_port()
    with Relay(client_port, faults, seed) as relay, \
            running_vehicle(tmp_path, "--lockstep", "--no-tlog", "--api-remote-port",
                            str(relay.vehicle_side)) as proc, \
            VehicleClient.connect(client_port, proc.system_id) as vehicle:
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
