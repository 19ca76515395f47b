"""``mpcgps px4-suite``: PX4's own MAVSDK integration tests, run unmodified against this vehicle.

PX4-Autopilot's ``test/mavsdk_tests`` is a pytest suite over MAVSDK's native Python binding
(``mavsdk`` 4.x): each case connects with ``--url``, flies and asserts. PX4's runner gives every
case a fresh PX4 SITL instance; this command does the same with the vehicle process: for each
case of the marker expression (``multicopter`` by default) it starts ``mpcgps sitl`` on ports
the OS picks (the GCS link sending nowhere, so that a QGroundControl or PX4 running beside it is
never disturbed), runs that one case with ``--url udpout://127.0.0.1:<API port>`` (MAVSDK sends
first; the API link answers whoever sends to it) and ``--speed-factor``, stops the vehicle by its
pid, and records the outcome and the first line of the failure. A case that names a local port of
PX4 SITL instance 0 in its source (the payload link's 14280) reaches the vehicle's own port of
that link through the plugin flightstack/px4ports.py, since the vehicle never binds PX4's. The
suite's files are the user's checkout of PX4 (they are PX4's, not this project's); the Python that
runs them needs ``mavsdk`` 4.x and pytest (``--python``; the suite's
Tools/setup/test-requirements.txt).

Output: a table on stdout (case, outcome, seconds, why) and ``--out``/px4-suite.json, one record
per case, with the counts, the suite's path, the vehicle's arguments and provenance.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
import xml.etree.ElementTree as ElementTree
from dataclasses import asdict, dataclass
from pathlib import Path

from flightstack import px4ports
from flightstack.core import ports
from flightstack.core.choices import AIRFRAMES
from flightstack.core.help import HelpFormatter

CASE_TIMEOUT_S = 900.0
"""Wall seconds a case may take before it counts as failed (PX4's configs give 10 minutes a
case at speed factor 1 to 10)."""
OUTCOMES = ("passed", "failed", "error", "skipped", "timeout")
PROJECT = Path(__file__).resolve().parents[1]
"""The folder flightstack is imported from: on the suite's PYTHONPATH for the plugin."""


@dataclass(frozen=True)
class CaseResult:
    """One case's outcome."""

    case: str
    """pytest's node id (file::function[parameters])."""
    outcome: str
    """One of OUTCOMES."""
    seconds: float
    """Wall time of the case, the vehicle's start included."""
    reason: str
    """The first line of the failure ('' for a pass)."""


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mpcgps px4-suite", formatter_class=HelpFormatter,
                                description="PX4's own MAVSDK integration tests (its "
                                "test/mavsdk_tests), each case against a fresh vehicle")
    p.add_argument("suite", type=Path, help="PX4-Autopilot's test/mavsdk_tests folder")
    p.add_argument("--python", default=sys.executable,
                   help="the Python with mavsdk 4.x and pytest that runs the suite")
    p.add_argument("-m", "--marker", default="multicopter",
                   help="pytest marker expression of the cases to run")
    p.add_argument("-k", "--keyword", default=None, help="pytest -k expression among them")
    p.add_argument("--speed", type=float, default=3.0,
                   help="the vehicle's real-time factor (the suite's --speed-factor)")
    p.add_argument("--world", default="empty", help="the vehicle's world")
    p.add_argument("--airframe", choices=AIRFRAMES, default=AIRFRAMES[0],
                   help="the vehicle's airframe (PX4's suite flies its motor_failure_injection "
                        "cases on the SIH hex: --airframe hex)")
    p.add_argument("--vehicle-arg", action="append", default=[], metavar="ARG",
                   help="another mpcgps sitl argument, repeatable")
    p.add_argument("--plugin", action="append", default=[], metavar="MODULE",
                   help="a pytest plugin for the suite (pytest -p MODULE), repeatable; "
                        "flightstack.px4standin defines the geofence tester fixture that "
                        "PX4's geofence cases need where a copy of the suite lacks it")
    p.add_argument("--ignore", action="append", default=[], metavar="PATH",
                   help="a file of the suite that pytest leaves out (pytest --ignore), "
                        "repeatable")
    p.add_argument("--timeout", type=float, default=CASE_TIMEOUT_S,
                   help="wall seconds per case")
    p.add_argument("--out", type=Path, default=Path("runs/px4-suite"),
                   help="folder of the JSON result and each case's logs")
    return p


def pytest_options(args: argparse.Namespace) -> list[str]:
    """The plugins and left-out files asked for, as pytest's options."""
    return ([arg for plugin in args.plugin for arg in ("-p", plugin)]
            + [f"--ignore={path}" for path in args.ignore])


def collect(args: argparse.Namespace) -> list[str]:
    """The node ids pytest collects for the marker (and keyword) expression; RuntimeError with
    pytest's last line when collection fails."""
    cmd = [args.python, "-m", "pytest", "--collect-only", "-q", "-m", args.marker,
           *pytest_options(args)]
    if args.keyword:
        cmd += ["-k", args.keyword]
    done = subprocess.run(cmd, cwd=args.suite, capture_output=True, text=True, env=_env({}))
    ids = [line for line in done.stdout.splitlines() if "::" in line and " " not in line]
    if done.returncode not in (0, 5) or (done.returncode == 0 and not ids):
        last = (done.stdout + done.stderr).strip().splitlines()[-1:] or ["no output"]
        raise RuntimeError(f"pytest could not collect the suite in {args.suite}: {last[0]}")
    return ids


def run_case(case: str, args: argparse.Namespace, folder: Path) -> CaseResult:
    """One case against a fresh vehicle (module docstring)."""
    from flightstack.launch import launch_vehicle

    folder.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    vehicle_args = ["--world", args.world, "--airframe", args.airframe,
                    "--speed", f"{args.speed:g}", "--gcs-remote-port",
                    "0", "--api-remote-port", "0", "--log-dir", str(folder), *args.vehicle_arg]
    try:
        vehicle = launch_vehicle(vehicle_args, folder / "vehicle.log")
    except (RuntimeError, TimeoutError) as exc:
        return CaseResult(case, "error", time.monotonic() - t0, f"vehicle: {exc}")
    junit = folder / "junit.xml"
    cmd = [args.python, "-m", "pytest", case, "-q", "-p", "no:cacheprovider",
           "-p", px4ports.__name__, f"--url=udpout://127.0.0.1:{vehicle.api_port}",
           f"--speed-factor={args.speed:g}", f"--junitxml={junit}", *pytest_options(args)]
    own = {px4: mine for px4, mine in ((ports.gcs_port(0), vehicle.gcs_port),
                                       (ports.api_port(0), vehicle.api_port),
                                       (ports.payload_port(0), vehicle.payload_port)) if mine}
    env = _env({px4ports.PORTS_VARIABLE: json.dumps(own)})
    try:
        with open(folder / "pytest.log", "wb") as log:
            done = subprocess.run(cmd, cwd=args.suite, stdout=log, stderr=subprocess.STDOUT,
                                  timeout=args.timeout, env=env)
        outcome, reason = _outcome(junit, done.returncode)
    except subprocess.TimeoutExpired:
        outcome, reason = "timeout", f"no result within {args.timeout:g} s"
    finally:
        vehicle.stop()
    return CaseResult(case, outcome, round(time.monotonic() - t0, 1), reason)


def _env(extra: dict[str, str]) -> dict[str, str]:
    """The suite's environment: this one with flightstack on PYTHONPATH (for the plugins)."""
    return os.environ | {"PYTHONPATH": os.pathsep.join(filter(None, (
        str(PROJECT), os.environ.get("PYTHONPATH"))))} | extra


def _outcome(junit: Path, returncode: int) -> tuple[str, str]:
    """(outcome, first line of why) from pytest's JUnit XML of one case."""
    try:
        case = ElementTree.parse(junit).getroot().find(".//testcase")
    except (OSError, ElementTree.ParseError):
        case = None
    if case is None:
        return "error", f"pytest exited with {returncode} and no result"
    for tag, outcome in (("failure", "failed"), ("error", "error"), ("skipped", "skipped")):
        found = case.find(tag)
        if found is not None:
            text = (found.get("message") or found.text or "").strip().splitlines()
            return outcome, text[0][:300] if text else tag
    return "passed", ""


def main(argv: list[str] | None = None) -> int:
    """Collect, run every case against its own vehicle, write and print the results; 0 when
    every case passed, 1 otherwise, 2 for a suite that cannot be collected."""
    args = parser().parse_args(argv)
    args.suite = args.suite.resolve()
    try:
        cases = collect(args)
    except (RuntimeError, OSError) as exc:
        print(f"mpcgps px4-suite: {exc}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    results = []
    for n, case in enumerate(cases, 1):
        result = run_case(case, args, args.out / "cases" / f"{n:02d}")
        results.append(result)
        print(f"[{n}/{len(cases)}] {result.outcome:7} {result.seconds:6.0f} s  {case}"
              + (f"  — {result.reason}" if result.reason else ""), file=sys.stderr, flush=True)
    from flightstack.core.files import atomic_write
    from flightstack.core.provenance import provenance

    counts = {o: sum(r.outcome == o for r in results) for o in OUTCOMES}
    record = {"format": "mpcgps-px4-suite/1", **provenance(["mpcgps", "px4-suite",
                                                            *(argv or sys.argv[1:])]),
              "suite": str(args.suite), "marker": args.marker, "speed": args.speed,
              "world": args.world, "airframe": args.airframe, "counts": counts,
              "cases": [asdict(r) for r in results]}
    path = args.out / "px4-suite.json"
    atomic_write(path, lambda f: f.write(json.dumps(record, indent=2).encode()))
    print(f"{counts['passed']} of {len(results)} cases passed "
          + ", ".join(f"{counts[o]} {o}" for o in OUTCOMES[1:] if counts[o]) + f"; {path}")
    return 0 if results and counts["passed"] == len(results) else 1


if __name__ == "__main__":
    sys.exit(main())
