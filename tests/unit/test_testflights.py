"""``mpcgps evaluate`` (groundstation/testflights.py) without a vehicle: the flight duration
from a deploy report, and the bad input refused before any process starts."""

from __future__ import annotations

from pathlib import Path

import pytest

from flightstack.core.errors import ConfigError
from flightstack.server import SitlConfig, SitlServer
from groundstation.evaluatecli import main
from groundstation.robustnesscli import main as robustness_main
from groundstation.testflights import duration_of

TAKEOVER_USEC = 3_150_000


def report(crash_text: str | None, crash_usec: int = 0, flown_s: float = 0.0) -> dict:
    """A deploy process's JSON summary, the fields duration_of reads."""
    crash = None if crash_text is None else {"text": crash_text, "time_usec": crash_usec}
    return {"crash": crash, "end_reason": "crash" if crash else "max-duration",
            "flight_duration_s": flown_s, "takeover": {"time_usec": TAKEOVER_USEC}}


def test_a_crash_lasts_from_the_takeover_to_the_time_in_the_vehicles_report():
    text = "CRASH: hit an obstacle at n=20.85 e=0.29 alt=0.64 t=17.10 s"
    crashed, duration, got_text, reason = duration_of(report(text, 17_150_000), 120.0)
    assert crashed and reason == "crash" and got_text == text
    assert duration == pytest.approx(17.10 - 3.15)  # the text's t, not the frame's stamp


def test_a_crash_report_without_a_time_falls_back_to_its_stamp():
    crashed, duration, _, _ = duration_of(report("CRASH: (system_status EMERGENCY)",
                                                 9_150_000), 120.0)
    assert crashed and duration == pytest.approx(6.0)


def test_no_crash_is_the_flown_time_capped_at_the_maximum():
    assert duration_of(report(None, flown_s=30.0), 120.0)[:2] == (False, 30.0)
    assert duration_of(report(None, flown_s=120.05), 120.0)[:2] == (False, 120.0)


def test_a_corrupt_policy_is_refused_with_exit_2_before_flying(tmp_path, capsys):
    bad = tmp_path / "policy.onnx"
    bad.write_bytes(b"not onnx")
    assert main(["--policy", str(bad), "--world", "forest", "--out", str(tmp_path)]) == 2
    assert "policy.onnx" in capsys.readouterr().err
    assert not (tmp_path / "tlogs").exists()


@pytest.mark.parametrize("args", [["--sensor-noise", "20"], ["--sensor-noise", "nan"],
                                  ["--instance", "300"]])
def test_out_of_range_arguments_exit_2_naming_the_flag(tmp_path, args, capsys):
    policy = Path(__file__).resolve().parents[1] / "data" / "policy_cylinder.onnx"
    assert main(["--policy", str(policy), "--world", "forest", "--out", str(tmp_path),
                 *args]) == 2
    assert args[0] in capsys.readouterr().err
    assert not (tmp_path / "tlogs").exists()


def test_robustness_refuses_a_bad_policy_and_bad_axes_with_exit_2(tmp_path, capsys):
    bad = tmp_path / "policy.onnx"
    bad.write_bytes(b"not onnx")
    assert robustness_main(["--policy", str(bad), "--out", str(tmp_path)]) == 2
    assert "policy.onnx" in capsys.readouterr().err
    for axis in (["--speeds", "1,x"], ["--altitudes", "0"], ["--headings", "nan"]):
        with pytest.raises(SystemExit) as exit_:
            robustness_main(["--policy", str(bad), *axis])
        assert exit_.value.code == 2


def test_the_vehicle_refuses_a_sensor_noise_out_of_its_parameters_range():
    with pytest.raises(ConfigError, match="SIM_NOISE_SCALE must be in"):
        SitlServer(SitlConfig(noise_scale=20.0, log_dir=None))
