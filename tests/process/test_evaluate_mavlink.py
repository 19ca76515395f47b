"""`mpcgps evaluate` over MAVLink against the in-process flights of training.

The trained cylinder policy, deployed onboard (sensor messages only) from three training
starts, has the same crash/no-crash outcome as training.inprocess's in-process flights from the
same starts; and a short forest evaluation writes its table, JSON, plots and tlogs.
"""

from __future__ import annotations

import json
import socket
from dataclasses import replace
from pathlib import Path

import pytest

from flightstack.core import ports
from flightstack.core.scenario import resolve_scenario
from groundstation.evaluatecli import main
from groundstation.outcome import CRASH_ENDINGS, ENDINGS
from groundstation.report.page import report_line
from groundstation.robustness import grid
from groundstation.robustness import run as robustness
from groundstation.testflights import EvaluationConfig, run
from tests.reportpage import page_rows, page_survival
from training.inprocess import evaluate_conditions, onnx_policy

POLICY = Path(__file__).resolve().parents[1] / "data" / "policy_cylinder.onnx"
FOREST = resolve_scenario(world="forest")


def test_deployed_outcomes_match_the_in_process_flights(tmp_path):
    starts = 3
    cylinder = resolve_scenario(world="cylinder", task="cylinder")
    summary = run(EvaluationConfig(POLICY, cylinder, starts, 7.5, out=tmp_path, instance=5))
    over_mavlink = [f["ending"] in CRASH_ENDINGS for f in summary["flights"]]
    in_process = [f.crashed for f in evaluate_conditions(onnx_policy(POLICY), cylinder,
                                                         steps=150)[:starts]]
    assert over_mavlink == in_process
    assert all(abs(f["duration_s"] - 7.5) < 0.06 or f["ending"] in CRASH_ENDINGS
               for f in summary["flights"])


def test_forest_evaluation_writes_table_json_plots_and_tlogs(tmp_path, capsys):
    summary = run(EvaluationConfig(POLICY, FOREST, 2, 8.0, out=tmp_path,
                                   instance=5, seed=5))
    assert [f["seed"] for f in summary["flights"]] == [5, 6]
    saved = json.loads((tmp_path / "evaluation.json").read_text())
    assert saved["duration_s"] == summary["duration_s"]
    assert saved["worlds"] == {"split": "training", "first_seed": 5, "last_seed": 6,
                               "generated": True}
    assert saved["command"].startswith("mpcgps evaluate --policy ") and saved["commit"]
    assert len(list(tmp_path.glob("flight_*_forest_s*.png"))) == 2
    assert len(list((tmp_path / "tlogs").rglob("*.tlog"))) >= 2
    for f in summary["flights"]:
        assert 0.0 < f["duration_s"] <= 8.0 and f["path_length_m"] > 5.0
        # progress counts from the start, the path from the first position after the
        # takeover, up to one 10 Hz sample (0.15 m at the task speed) later
        assert 5.0 < f["progress_m"] <= f["path_length_m"] + 0.2
        assert f["ending"] in ENDINGS and f["ending"] != "stalled"
        assert f["altitude_min_m"] <= 1.5 + 0.05 and f["altitude_max_m"] >= 1.5 - 0.05
        assert abs(f["sink_rate_m_s"]) < 1.5 / 8.0 + 0.2  # at most the whole height in 8 s
    assert sum(saved["endings"].values()) == 2
    printed = capsys.readouterr().out
    assert "duration s, mean ± std [95 % interval]" in printed and "progress m" in printed
    # A second run into the same folder reads its own tlogs, not the first run's.
    again = run(EvaluationConfig(POLICY, FOREST, 1, 3.0, out=tmp_path,
                                 instance=5, seed=5))
    assert again["flights"][0]["path_length_m"] < summary["flights"][0]["path_length_m"]


def test_a_robustness_sweep_flies_each_start_and_counts_survival(tmp_path, capsys):
    starts = grid([0.0, 2.0], [1.5], [20.0], [0.0])
    config = EvaluationConfig(POLICY, FOREST, len(starts), 3.0, out=tmp_path,
                              instance=5, seed=3)
    summary = robustness(config, starts)
    flights = summary["flights"]
    assert [f["speed_m_s"] for f in flights] == [0.0, 2.0]
    assert [f["seed"] for f in flights] == [3, 4]
    # Each flight took over at its own grid start: the faster one covers more ground.
    assert flights[1]["path_length_m"] > flights[0]["path_length_m"] + 1.0
    assert summary["all"]["flights"] == 2 and set(summary["axes"]) == {"speed_m_s"}
    assert json.loads((tmp_path / "robustness.json").read_text())["all"] == summary["all"]
    printed = capsys.readouterr().out
    assert "all starts" in printed and f"report: {tmp_path / 'report.html'}" in printed
    rows, scenes = page_rows(tmp_path / "report.html")
    assert [(float(r["speed_m_s"]), r["ending"]) for r in rows] == \
        [(f["speed_m_s"], f["ending"]) for f in flights]
    assert scenes == ["flight 0, forest seed 3", "flight 1, forest seed 4"]
    shown = page_survival(tmp_path / "report.html")
    assert set(shown) == {"all starts", "speed_m_s = 0", "speed_m_s = 2"}
    assert float(shown["all starts"]["duration_mean_s"]) == pytest.approx(
        summary["all"]["duration_mean_s"], abs=0.051)
    assert int(shown["speed_m_s = 2"]["flights"]) == summary["axes"]["speed_m_s"]["2"]["flights"]
    # A robustness.json whose axis row lost its figures: one line, and the results are kept.
    saved = json.loads((tmp_path / "robustness.json").read_text())
    del saved["axes"]["speed_m_s"]["2"]["duration_mean_s"]
    (tmp_path / "robustness.json").write_text(json.dumps(saved))
    line = report_line(tmp_path)
    assert line.startswith("report: not written: ") and "speed_m_s = 2" in line
    assert "\n" not in line and (tmp_path / "robustness.json").is_file()


@pytest.mark.slow
def test_flights_in_parallel_match_one_at_a_time_and_a_resume_keeps_them(tmp_path):
    one = run(EvaluationConfig(POLICY, FOREST, 3, 4.0, out=tmp_path / "one",
                               instance=5, seed=11))
    config = EvaluationConfig(POLICY, FOREST, 3, 4.0, out=tmp_path / "two",
                              instance=8, seed=11, jobs=2)
    two = run(config)
    keys = ("seed", "ending")
    assert [[f[k] for k in keys] for f in one["flights"]] == \
           [[f[k] for k in keys] for f in two["flights"]]
    for a, b in zip(one["flights"], two["flights"], strict=True):
        assert abs(a["duration_s"] - b["duration_s"]) < 0.06
        assert abs(a["path_length_m"] - b["path_length_m"]) < 0.5
    # Resume: flight 1's record removed, flight 2's made another evaluation's.
    (tmp_path / "two" / "flight_01.json").unlink()
    other = json.loads((tmp_path / "two" / "flight_02.json").read_text())
    other["key"]["seed"] = 99
    (tmp_path / "two" / "flight_02.json").write_text(json.dumps(other))
    kept = (tmp_path / "two" / "flight_00.json").stat().st_mtime_ns
    again = run(replace(config, resume=True))
    assert (tmp_path / "two" / "flight_00.json").stat().st_mtime_ns == kept
    assert [f["seed"] for f in again["flights"]] == [11, 12, 13]
    assert all((tmp_path / "two" / f"flight_{i:02d}.json").is_file() for i in range(3))
    assert again["flights"][0] == two["flights"][0]


def test_an_evaluation_flies_while_the_px4_ports_of_its_instance_are_taken(tmp_path):
    instance = 7
    taken = []
    for port in (ports.api_peer_port(instance), ports.api_port(instance), ports.gcs_port(instance),
                 ports.GCS_PEER_PORT):  # a PX4 SITL and a QGroundControl
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind(("127.0.0.1", port))
        except OSError:  # already held by another program: just as taken
            sock.close()
            continue
        taken.append(sock)
    try:
        code = main(["--policy", str(POLICY), "--world", "forest", "--flights", "1",
                     "--max-duration", "3", "--instance", str(instance),
                     "--out", str(tmp_path)])
    finally:
        for sock in taken:
            sock.close()
    assert code == 0
    record = json.loads((tmp_path / "flight_00.json").read_text())
    assert record["result"]["duration_s"] > 0
