"""The pytest plugin of ``mpcgps px4-suite`` (flightstack/px4ports.py): a PX4 SITL port a test
names in a loopback udpout URL becomes the vehicle's, in every MAVSDK method that opens one."""

import json

from mavsdk import Mavsdk

from flightstack import px4ports


def test_a_named_px4_port_becomes_the_vehicles_and_nothing_else_changes():
    own = {14280: 40123}
    assert px4ports.vehicle_url("udpout://127.0.0.1:14280", own) == "udpout://127.0.0.1:40123"
    assert px4ports.vehicle_url("udpout://localhost:14280", own) == "udpout://localhost:40123"
    for url in ("udpout://127.0.0.1:14281", "udpin://0.0.0.0:14280", "udpout://10.0.0.2:14280",
                "tcpout://127.0.0.1:14280", "udpout://127.0.0.1:142800"):
        assert px4ports.vehicle_url(url, own) == url


def test_the_plugin_wraps_every_connection_method_only_when_a_map_is_given(monkeypatch, capsys):
    opened = []
    for name in px4ports.CONNECTIONS:
        monkeypatch.setattr(Mavsdk, name, lambda self, url, *rest, _name=name:
                            opened.append((_name, url, rest)))
    monkeypatch.delenv(px4ports.PORTS_VARIABLE, raising=False)
    px4ports.pytest_configure(None)
    Mavsdk.add_any_connection(None, "udpout://127.0.0.1:14280")
    assert opened.pop() == ("add_any_connection", "udpout://127.0.0.1:14280", ())
    monkeypatch.setenv(px4ports.PORTS_VARIABLE, json.dumps({"14280": 40123}))
    px4ports.pytest_configure(None)
    for name in px4ports.CONNECTIONS:
        getattr(Mavsdk, name)(None, "udpout://127.0.0.1:14280", "extra")
        assert opened.pop() == (name, "udpout://127.0.0.1:40123", ("extra",))
    assert "udpout://127.0.0.1:14280 -> udpout://127.0.0.1:40123" in capsys.readouterr().out
