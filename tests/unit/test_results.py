"""docs/results.md is what its stored result files render (training/results.py), and a file
without its command, commit, date and machine is refused."""

import json

import pytest

from training import results

PROVENANCE = {"command": "mpcgps evaluate --policy p.onnx --world forest --split test",
              "commit": "0123456789abcdef", "date_utc": "2026-12-23T12:00:00+00:00",
              "machine": {"cpu_model": "AMD EPYC", "cpu_count": 2, "python": "3.11.7"}}


def estimate(mean, std, low, high):
    return {"mean": mean, "std": std, "low": low, "high": high, "flights": 20, "seeds": 1}


EVALUATION = {"format": "mpcgps-evaluation/2", **PROVENANCE,
              "config": {"world": "forest", "max_duration_s": "120.0"},
              "worlds": {"split": "test", "first_seed": 100000, "last_seed": 100019},
              "duration_s": estimate(95.3, 39.1, 78.0, 111.0),
              "progress_m": estimate(130.2, 55.0, 106.0, 153.0),
              "along_task_share": estimate(0.91, 0.05, 0.89, 0.93),
              "endings": {"reached the cap": 13, "stalled": 0, "tree": 7},
              "flights": [{}] * 20}


def test_docs_results_md_is_what_its_stored_files_render():
    text = results.DOC.read_text()
    assert results.rendered(text) == text, "docs/results.md is stale: run mpcgps results"


def test_an_evaluation_block_renders_its_figures_and_its_command(tmp_path):
    (tmp_path / "forest-s100.json").write_text(json.dumps(EVALUATION))
    body = results.render_block(["forest-s100"], tmp_path)
    assert "| forest-s100 | forest | test 100000–100019 | 20 | 95.3 ± 39.1 [78.0, 111.0] |" in body
    assert "13 reached the 120 s cap, 7 tree" in body and "stalled" not in body
    assert "`mpcgps evaluate --policy p.onnx --world forest --split test`" in body
    assert "commit 0123456789ab" in body
    doc = "a\n<!-- results: forest-s100 -->\nold figures\n<!-- end results -->\nb\n"
    new = results.rendered(doc, tmp_path)
    assert new.startswith("a\n<!-- results: forest-s100 -->\n| result |")
    assert new.endswith("<!-- end results -->\nb\n") and "old figures" not in new


def test_a_file_without_its_provenance_is_refused(tmp_path):
    bare = tmp_path / "bare.json"
    bare.write_text(json.dumps({"format": "mpcgps-evaluation/2", "flights": []}))
    with pytest.raises(results.ResultsError, match="no command, commit, date_utc, machine"):
        results.add("bare", bare, tmp_path / "store")
    good = tmp_path / "good.json"
    good.write_text(json.dumps(EVALUATION))
    assert results.add("good", good, tmp_path / "store").read_text() == good.read_text()
    with pytest.raises(results.ResultsError, match="lower-case"):
        results.add("Bad Name", good, tmp_path / "store")
    with pytest.raises(results.ResultsError, match="cannot read"):
        results.render_block(["absent"], tmp_path / "store")


def test_a_px4_suite_block_lists_every_case_and_the_counts(tmp_path):
    run = {"format": "mpcgps-px4-suite/1", **PROVENANCE, "suite": "mavsdk_tests",
           "marker": "multicopter", "speed": 3.0, "world": "empty", "airframe": "quad",
           "counts": {"passed": 1, "failed": 1, "error": 0, "skipped": 0, "timeout": 0},
           "cases": [{"case": "test_a.py::test_one", "outcome": "passed", "seconds": 4.2,
                      "reason": ""},
                     {"case": "test_a.py::test_two", "outcome": "failed", "seconds": 55.0,
                      "reason": "AssertionError: x | y"}]}
    (tmp_path / "suite.json").write_text(json.dumps(run))
    body = results.render_block(["suite"], tmp_path)
    assert "| suite | `test_a.py::test_one` | passed | 4 |  |" in body
    assert "| suite | `test_a.py::test_two` | **failed** | 55 | AssertionError: x \\| y |" in body
    assert "suite: 2 cases (marker `multicopter`, airframe quad, `--speed 3`, world empty): " \
           "1 passed, 1 failed." in body
