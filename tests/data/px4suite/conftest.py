"""A stand-in for PX4's test/mavsdk_tests conftest: its two options (tests/process/
test_px4suite.py runs ``mpcgps px4-suite`` on this folder)."""


def pytest_addoption(parser):
    parser.addoption("--url", default="udpin://0.0.0.0:14540")
    parser.addoption("--speed-factor", type=float, default=None)
