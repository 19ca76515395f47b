"""`mpcgps demo` end to end: train a small policy, export it, deploy it in forest worlds."""

import json

import pytest

from flightstack.cli import main
from flightstack.core.policyfile import check_policy_model
from flightstack.processes import free_instance_block


@pytest.mark.slow
def test_demo_trains_exports_and_deploys(tmp_path, capsys):
    first = free_instance_block(3)
    assert main(["demo", "--out", str(tmp_path), "--flights", "2", "--max-duration", "10",
                 "--instance", str(first), "--workers", "2"]) == 0
    (run,) = list(tmp_path.iterdir())
    check_policy_model(run / "policy.onnx")
    evaluation = json.loads((run / "forest" / "evaluation.json").read_text())
    assert len(evaluation["flights"]) == 2
    assert all(f["duration_s"] > 0 for f in evaluation["flights"])
    assert len(list((run / "forest").glob("*.png"))) == 2
    out = capsys.readouterr().out
    assert "mean ± std duration" in out and "run folder" in out


def test_unknown_command_is_an_error(capsys):
    assert main(["fly-to-the-moon"]) == 2
    assert "unknown command" in capsys.readouterr().err
