"""The launcher's kernel preparation: what it compiles, how far along it is, and which
stages a machine has not compiled yet (those go to child processes in parallel)."""

import os
import subprocess
import sys

import pytest

from flightstack import kernels
from groundstation.kernels import GROUND_STATION_STAGES

STAGES = kernels.VEHICLE_STAGES + GROUND_STATION_STAGES


def test_prepare_announces_each_kernel_group_in_turn(capsys):
    seconds = kernels.prepare()
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("preparing the compiled kernels")
    stages = [line for line in err if line.strip().startswith("kernels ")]
    n = len(kernels.VEHICLE_STAGES)
    assert [line.split()[1] for line in stages] == [f"{k}/{n}:" for k in range(1, n + 1)]
    assert all(line.rstrip().endswith(" s") for line in stages)
    assert not any("processes at once" in line for line in err)  # all cached by now
    assert seconds > 0


def test_every_stage_probes_a_cached_numba_kernel():
    for stage in STAGES:
        probe = kernels._resolve(stage.probe)
        assert hasattr(probe, "_cache"), f"{stage.probe} is not a cached numba kernel"
        kernels._resolve(stage.run)  # the stage's function exists


def test_cold_stages_are_split_into_balanced_groups():
    parts = kernels.groups(STAGES, 2)
    assert sorted(s.run for p in parts for s in p) == sorted(s.run for s in STAGES)
    loads = [sum(s.cold_s for s in p) for p in parts]
    assert len(parts) == 2 and max(loads) - min(loads) <= max(s.cold_s for s in STAGES)
    assert len(kernels.groups(STAGES[:1], 4)) == 1


@pytest.mark.slow
def test_a_first_run_compiles_the_cold_stages_in_parallel_children(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    done = subprocess.run([sys.executable, "-c", "from flightstack import kernels; "
                           "kernels.prepare(jobs=2)"], env=env, capture_output=True, text=True,
                          timeout=900)
    assert done.returncode == 0, done.stderr
    n = len(kernels.VEHICLE_STAGES)
    assert f"compiling {n} of {n} kernel groups in 2 processes at once" in done.stderr
    assert f"kernels {n}/{n}:" in done.stderr and "failed" not in done.stderr


@pytest.mark.slow
def test_a_vehicle_launched_on_a_first_run_starts_within_a_short_timeout(tmp_path):
    # The launcher compiles first, then starts its clock: 15 s is far less than the compile.
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    args = ["--no-tlog", "--gcs-remote-port", "0", "--api-remote-port", "0"]
    code = ("from flightstack.launch import launch_vehicle\n"
            f"v = launch_vehicle({args!r}, {str(tmp_path / 'vehicle.log')!r}, timeout_s=15.0)\n"
            "print(v.ports['api_local'] > 0, v.stop())")
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True, timeout=900)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split()[0] == "True"
    assert "preparing the compiled kernels" in done.stderr
