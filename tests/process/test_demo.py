"""`mpcgps demo` end to end: the real vehicle takes off, holds and lands."""

import json

from flightstack.cli import main


def test_demo_takes_off_holds_and_lands(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--speed", "6", "--hold", "3"]) == 0
    figures = json.loads((tmp_path / "demo.json").read_text())
    assert abs(figures["hold_altitude_mean_m"] - 2.5) < 0.2
    assert figures["final_altitude_m"] < 0.1
    assert len(list((tmp_path / "tlogs").glob("*.tlog"))) == 2
    assert "tlog:" in capsys.readouterr().out


def test_unknown_command_is_an_error(capsys):
    assert main(["fly-to-the-moon"]) == 2
    assert "unknown command" in capsys.readouterr().err
