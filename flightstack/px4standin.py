"""A pytest plugin for PX4's geofence MAVSDK tests where a copy of the suite lacks their
tester (``mpcgps px4-suite --plugin flightstack.px4standin``).

PX4's contingency and emergency geofence cases (test/mavsdk_tests/
test_multicopter_*_geofence.py, test_fence_upload.py) take a ``tester_geofence`` fixture and
call tester methods that the copies of PX4's conftest.py and autopilot_tester*.py at hand do
not define. This plugin defines only those: the fixture, built as PX4's conftest.py builds its
other tester fixtures (``connected_tester``), on a subclass of the suite's own
AutopilotTesterGeofence with the missing methods, each doing no more than the cases' use of it
says. Where the suite defines them itself, leave this plugin out. It imports nothing of this
project (it runs in the suite's Python).
"""

import contextlib
import threading
from collections.abc import Iterator
from typing import Any

import pytest


def _tester_class() -> type:
    # Imported when the fixture runs: the suite's folder is on sys.path only once pytest has
    # loaded its conftest.py, after -p plugins.
    from autopilot_tester import MANUAL_CONTROL_RATE_HZ
    from autopilot_tester_geofence import AutopilotTesterGeofence

    class StandinTesterGeofence(AutopilotTesterGeofence):

        def arm_and_take_off(self, altitude_m: float) -> None:
            """Arm, take off to altitude_m above Home and wait until it is reached."""
            self.set_takeoff_altitude(altitude_m)
            self.arm()
            self.takeoff()
            self.wait_until_altitude(altitude_m, 60)

        @contextlib.contextmanager
        def keep_manual_control_alive(self) -> Iterator[None]:
            """Send centred sticks at the manual control rate for the block, so that no manual
            control loss is detected while the test waits."""
            stop = threading.Event()

            def send() -> None:
                while not stop.is_set():
                    self._manual_control.set_manual_control_input(0.0, 0.0, 0.5, 0.0)
                    stop.wait(1.0 / MANUAL_CONTROL_RATE_HZ)

            thread = threading.Thread(target=send, daemon=True)
            thread.start()
            try:
                yield
            finally:
                stop.set()
                thread.join()

        @contextlib.contextmanager
        def observe_event(self, *texts: str, name: str = "") -> Iterator[threading.Event]:
            """An Event that is set once the vehicle sends an event whose message contains each
            of texts and, if name is given, whose event name is name."""
            seen = threading.Event()

            def on_event(event: Any, _user_data: Any) -> None:
                if (all(text in event.message for text in texts)
                        and (not name or event.event_name == name)):
                    seen.set()

            handle = self._events.subscribe_events(on_event)
            try:
                yield seen
            finally:
                self._events.unsubscribe_events(handle)

        def check_flight_mode_for(self, flight_mode: Any, duration_s: float) -> None:
            """The flight mode stays flight_mode for duration_s (autopilot time)."""
            assert self.poll_condition_with_timeout(
                lambda: self._telemetry.flight_mode() != flight_mode, duration_s) is False, \
                f"Flight mode left {flight_mode} within {duration_s} s"

        def ground_truth_horizontal_distance_to(self, latitude_deg: float,
                                                longitude_deg: float) -> float:
            """The stored autopilot_tester.py's _ground_truth_horizontal_distance_to, under the
            public name the tests call."""
            return self._ground_truth_horizontal_distance_to(latitude_deg, longitude_deg)

    return StandinTesterGeofence


@pytest.fixture
def tester_geofence(request: pytest.FixtureRequest) -> Iterator[Any]:
    """A tester for the emergency and the contingency geofence, connected to the vehicle."""
    from conftest import connected_tester
    yield from connected_tester(request, _tester_class())
