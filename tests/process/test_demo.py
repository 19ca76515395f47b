"""`mpcgps demo` end to end: train a small policy, export it, deploy it in forest worlds."""

import contextlib
import json
import socket

import pytest

from flightstack.cli import main
from flightstack.core import ports
from flightstack.core.policyfile import check_policy_model


@pytest.mark.slow
def test_demo_trains_exports_and_deploys_beside_px4_and_qgc_holding_the_default_ports(
        tmp_path, capsys):
    held = []
    # As a PX4 SITL, a mavsdk_server and QGroundControl would, if they are free.
    for port in (ports.api_peer_port(0), ports.api_port(0), ports.gcs_port(0), ports.GCS_PEER_PORT):
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        with contextlib.suppress(OSError):
            sock.bind(("127.0.0.1", port))
        held.append(sock)
    try:
        assert main(["demo", "--out", str(tmp_path), "--flights", "2", "--max-duration", "10",
                     "--workers", "2"]) == 0
    finally:
        for sock in held:
            sock.close()
    (run,) = list(tmp_path.iterdir())
    check_policy_model(run / "policy.onnx")
    evaluation = json.loads((run / "forest" / "evaluation.json").read_text())
    assert len(evaluation["flights"]) == 2
    assert all(f["duration_s"] > 0 for f in evaluation["flights"])
    assert len(list((run / "forest").glob("*.png"))) == 2
    out = capsys.readouterr().out
    assert "duration s, mean ± std [95 % interval]" in out and "run folder" in out


def test_unknown_command_is_an_error(capsys):
    assert main(["fly-to-the-moon"]) == 2
    assert "unknown command" in capsys.readouterr().err


def test_version_names_the_installed_package(capsys):
    assert main(["--version"]) == 0
    out = capsys.readouterr().out.strip()
    assert out.startswith("mpcgps ") and out.split()[1][0].isdigit()
