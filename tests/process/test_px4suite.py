"""``mpcgps px4-suite`` (flightstack/px4suite.py) on a stand-in of PX4's suite
(tests/data/px4suite: its options, a multicopter marker): each case collected by the marker runs
against its own vehicle process, at the URL and speed factor PX4's conftest takes, and its
outcome and first failure line come back; a folder pytest cannot collect is a one-line error."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

SUITE = Path(__file__).resolve().parents[1] / "data" / "px4suite"


def px4_suite(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "flightstack.cli", "px4-suite", *args],
                          capture_output=True, text=True, timeout=240, env=env)


def test_each_case_flies_against_its_own_vehicle(tmp_path):
    done = px4_suite(str(SUITE), "--out", str(tmp_path))
    assert done.returncode == 1, done.stderr  # one case fails on purpose
    record = json.loads((tmp_path / "px4-suite.json").read_text())
    outcomes = {case["case"]: case for case in record["cases"]}
    assert set(outcomes) == {"test_stand_in.py::test_heartbeat_from_a_px4_autopilot",
                             "test_stand_in.py::test_that_fails"}
    assert outcomes["test_stand_in.py::test_heartbeat_from_a_px4_autopilot"]["outcome"] == "passed"
    failed = outcomes["test_stand_in.py::test_that_fails"]
    assert failed["outcome"] == "failed" and "on purpose" in failed["reason"]
    assert record["counts"]["passed"] == 1 and record["counts"]["failed"] == 1
    assert (tmp_path / "cases" / "01" / "vehicle.log").is_file()
    assert "1 of 2 cases passed" in done.stdout


def test_the_airframe_reaches_each_vehicle(tmp_path):
    """PX4 flies its motor_failure_injection cases on its SIH hexarotor: ``--airframe hex``
    starts each case's vehicle as one (HEARTBEAT type HEXAROTOR)."""
    done = px4_suite(str(SUITE), "-m", "motor_failure_injection", "--airframe", "hex",
                     "--out", str(tmp_path))
    assert done.returncode == 0, done.stdout + done.stderr
    record = json.loads((tmp_path / "px4-suite.json").read_text())
    assert record["airframe"] == "hex" and record["counts"]["passed"] == 1


def test_a_folder_without_a_suite_is_a_one_line_error(tmp_path):
    (tmp_path / "test_broken.py").write_text("import no_such_module_here\n")
    done = px4_suite(str(tmp_path), "--out", str(tmp_path / "out"))
    assert done.returncode == 2
    assert done.stderr.startswith("mpcgps px4-suite: ") and done.stderr.count("\n") == 1


def test_a_plugin_gives_the_fixture_the_suite_lacks_and_ignore_leaves_out_a_file(tmp_path):
    """``--plugin`` loads a pytest plugin into the collection and every case (as
    flightstack.px4standin gives PX4's geofence cases their tester); ``--ignore`` leaves out a
    file that would stop the collection."""
    suite = tmp_path / "suite"
    shutil.copytree(SUITE, suite)
    (suite / "test_needs_a_fixture.py").write_text(
        "import pytest\n\n\n@pytest.mark.multicopter\n"
        "def test_with_the_plugins_fixture(tester_from_plugin):\n"
        "    assert tester_from_plugin == 'given'\n")
    (suite / "test_broken.py").write_text("import no_such_module_here\n")
    (tmp_path / "suite_plugin.py").write_text(
        "import pytest\n\n\n@pytest.fixture\ndef tester_from_plugin():\n"
        "    return 'given'\n")
    env = os.environ | {"PYTHONPATH": str(tmp_path)}
    done = px4_suite(str(suite), "-k", "plugins_fixture", "--plugin", "suite_plugin",
                     "--ignore", "test_broken.py", "--out", str(tmp_path / "out"), env=env)
    assert done.returncode == 0, done.stdout + done.stderr
    record = json.loads((tmp_path / "out" / "px4-suite.json").read_text())
    assert [case["case"] for case in record["cases"]] == [
        "test_needs_a_fixture.py::test_with_the_plugins_fixture"]
    assert "--plugin" in record["command"]
    without = px4_suite(str(suite), "-k", "plugins_fixture", "--out", str(tmp_path / "o2"),
                        env=env)
    assert without.returncode == 2 and "could not collect" in without.stderr
