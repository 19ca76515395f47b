"""`mpcgps fly --spawn`: an MPC flight over MAVLink in lockstep against a real vehicle process."""

import socket
import time

import numpy as np
import pytest

from flightstack.cli import main
from groundstation.rollout import Rollout


@pytest.mark.parametrize("cost", ["task", "tracking"])
def test_fly_spawns_a_vehicle_and_flies_the_mpc(tmp_path, cost, capsys):
    code = main(["fly", "--spawn", "--cost", cost, "--condition", "9", "--steps", "60",
                 "--out", str(tmp_path), "--seed", "1"])
    out = capsys.readouterr().out
    assert code == 0, out
    rollout = Rollout.load(next(tmp_path.glob("*.npz")))
    assert rollout.steps == 60 and rollout.complete and not rollout.crashed
    assert rollout.K.shape == (60, 4, 13) and np.all(np.isfinite(rollout.K))
    assert not rollout.fallback.any(), "the MPC answered every step"
    assert rollout.x[-1][0] > rollout.x[0][0] + 3.0, "flew forward along the task velocity"
    assert np.all(np.linalg.eigvalsh(rollout.Quu) > 0)
    assert any(tmp_path.glob("*.tlog")) and any((tmp_path / "tlogs").glob("*.tlog"))


def test_an_infeasible_condition_is_a_clear_error(tmp_path, capsys):
    assert main(["fly", "--condition", "99", "--out", str(tmp_path)]) == 2
    assert "cylinder" in capsys.readouterr().err


@pytest.mark.slow  # the real-time loop; lockstep flights cover the ground station by default
def test_fly_against_the_wall_clock(tmp_path, capsys):
    started = time.monotonic()
    code = main(["fly", "--spawn", "--realtime", "--cost", "task", "--condition", "4",
                 "--steps", "40", "--out", str(tmp_path)])
    assert code == 0, capsys.readouterr().out
    rollout = Rollout.load(next(tmp_path.glob("*.npz")))
    assert rollout.steps == 40 and rollout.complete and not rollout.crashed
    assert np.allclose(np.diff(rollout.t), 0.05, atol=1e-6), "a frame every control period"
    assert time.monotonic() - started > 40 * 0.05, "it flew against the wall clock"


def test_a_taken_api_port_is_one_line_naming_it(tmp_path, capsys):
    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for instance in range(100, 250):  # the first instance whose API port we can take
        try:
            busy.bind(("127.0.0.1", 14540 + instance))  # as mavsdk_server would
            break
        except OSError:
            continue
    try:
        code = main(["fly", "--instance", str(instance), "--out", str(tmp_path)])
    finally:
        busy.close()
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1
    assert f"cannot bind udp 127.0.0.1:{14540 + instance}" in err[0]
    assert err[0].endswith("--api-port P or --instance I binds another"), err[0]
