"""The launcher's kernel preparation: what it compiles, each group announced with its own
time as it finishes, silence when all are cached, and which stages a machine has not compiled
yet (those go to child processes in parallel)."""

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flightstack import kernels
from groundstation.kernels import GROUND_STATION_STAGES
from tests.unit import toystages

STAGES = kernels.VEHICLE_STAGES + GROUND_STATION_STAGES
ROOT = Path(__file__).resolve().parents[2]
"""The repository, where the compiling children import the toy stages from."""


def test_prepare_says_nothing_when_every_group_is_compiled(capsys):
    kernels.prepare()  # compiles them first if this machine has not yet
    capsys.readouterr()
    assert kernels.prepare() > 0
    assert capsys.readouterr().err == ""


def stderr_lines(code: str, cache_dir: Path) -> list[tuple[float, str]]:
    """Each stderr line of ``python -c code`` with that numba cache, and the seconds after the
    start at which it arrived."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache_dir))
    t0 = time.monotonic()
    child = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, env=env,
                             stderr=subprocess.PIPE, text=True)
    lines = [(time.monotonic() - t0, line.rstrip("\n")) for line in child.stderr]
    assert child.wait(timeout=120) == 0, "\n".join(line for _, line in lines)
    return lines


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_first_run_announces_each_group_with_its_own_time_as_it_finishes(tmp_path, jobs):
    code = ("from flightstack import kernels; from tests.unit import toystages; "
            f"kernels.prepare(toystages.STAGES, jobs={jobs})")
    lines = stderr_lines(code, tmp_path)
    done = {}
    for arrived_s, line in lines:
        match = re.fullmatch(r"  kernels (\d)/2: (.+) compiled in (\d+\.\d) s", line)
        if match:
            done[match[2]] = (int(match[1]), arrived_s, float(match[3]))
    quick, slow = (done.get(stage.what) for stage in toystages.STAGES)
    assert quick and slow, lines
    assert (quick[0], slow[0]) == (1, 2)
    assert slow[2] > quick[2] + toystages.SLOW_EXTRA_S / 2, lines  # each group's own time
    assert slow[1] - quick[1] > toystages.SLOW_EXTRA_S / 2, lines  # said as it finished
    assert "compiling 2 of 2 kernel groups" in lines[1][1]
    assert stderr_lines(code, tmp_path) == []  # the second run: all cached, nothing said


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


def test_a_stage_is_compiled_after_the_one_whose_kernels_it_shares():
    long, short, other = (kernels.Stage(name, f"m:{name}", f"m:{name}_kernel", cold_s, after)
                          for name, cold_s, after in (("long", 10.0, ""), ("short", 1.0, "m:long"),
                                                      ("other", 9.0, "")))
    # Alone, short would go with other (9 < 10); after long it goes behind long.
    assert kernels.groups([long, short, other], 2) == [[long, short], [other]]
    for part in kernels.groups(STAGES, 2):
        runs = [stage.run for stage in part]
        for stage in part:
            assert not stage.after or runs.index(stage.after) < runs.index(stage.run)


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
