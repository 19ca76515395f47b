"""The failure detector's motor checks (flightstack/autopilot/failuredetector.py) and the
commander's COM_ACT_FAIL_ACT response, on ESC telemetry made by hand.

Reference behaviour, PX4's: a dead ESC's motor is failed at once and recovers with its
telemetry; FD_ACT_EN's current check fails a motor whose current misses MOTFAIL_C2T x its
command by more than MOTFAIL_OFF for MOTFAIL_TIME, latched until disarmed; COM_ACT_FAIL_ACT
0..4 warn, hold, land, return, terminate.
"""

from __future__ import annotations

import numpy as np
import pytest

from flightstack.autopilot.commander import (
    FAILURE_TYPE_OFF,
    FAILURE_TYPE_WRONG,
    FAILURE_UNIT_MOTOR,
    Commander,
    VehicleState,
)
from flightstack.autopilot.events import Events
from flightstack.autopilot.failuredetector import EscStatus, MotorFailureDetector
from flightstack.autopilot.navigator import Navigator
from flightstack.autopilot.paramtable import ParameterTable, param_specs
from flightstack.core import modes
from flightstack.core.errors import Unsupported
from flightstack.sim.simulation import DEFAULT_HOME

HOVER_X = np.array([0.0, 0.0, -10.0, 0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0])
"""Level at 10 m, at rest."""
HEALTHY = EscStatus((True,) * 6, (2.0,) * 6, (0.7,) * 6)
"""Six ESCs at a 0.7 command drawing 2 A each (MOTFAIL_C2T 2.86 A x 0.7)."""


def table(**values) -> ParameterTable:
    params = ParameterTable(param_specs(1, 0))
    for name, value in {"MOTFAIL_C2T": 2.86, "MOTFAIL_OFF": 1.0, **values}.items():
        assert params.set(name, value) == ""
    return params


def test_a_dead_esc_fails_its_motor_at_once_until_it_reports_again():
    detector = MotorFailureDetector(table(), 6)
    assert detector.update(0.0, True, HEALTHY) == [] and not any(detector.failed)
    dead = HEALTHY._replace(online=(True, False) + (True,) * 4,
                            current_a=(2.0, 0.0) + (2.0,) * 4)
    assert detector.update(0.05, True, dead) == ["ESC2 offline. Land now!"]
    assert detector.failed == (False, True, False, False, False, False)
    assert detector.update(0.10, True, dead) == []  # said once
    assert detector.update(0.15, True, HEALTHY) == [] and not any(detector.failed)


def test_the_current_check_needs_fd_act_en_and_motfail_time():
    low = HEALTHY._replace(current_a=(0.2,) + (2.0,) * 5)
    off = MotorFailureDetector(table(), 6)
    assert all(off.update(t, True, low) == [] for t in np.arange(0.0, 3.0, 0.05))
    assert not any(off.failed)  # FD_ACT_EN 0: not checked
    detector = MotorFailureDetector(table(FD_ACT_EN=1, MOTFAIL_TIME=0.5), 6)
    detector.update(0.0, True, HEALTHY)
    said = [(t, detector.update(t, True, low)) for t in np.arange(0.05, 1.0, 0.05)]
    first = next(t for t, texts in said if texts)
    assert first == pytest.approx(0.55)
    assert dict(said)[first] == ["Motor failure: Motor 1 undercurrent detected"]
    assert detector.update(1.0, True, HEALTHY) == [] and detector.failed[0]  # latched
    assert detector.update(1.05, False, HEALTHY) == [] and not any(detector.failed)
    high = HEALTHY._replace(current_a=(2.0,) * 5 + (4.0,))
    said = [text for t in np.arange(2.0, 2.8, 0.05) for text in detector.update(t, True, high)]
    assert said == ["Motor failure: Motor 6 overcurrent detected"]


def test_a_mismatch_shorter_than_motfail_time_is_not_a_failure():
    detector = MotorFailureDetector(table(FD_ACT_EN=1, MOTFAIL_TIME=0.5), 6)
    detector.update(0.0, True, HEALTHY)
    low = HEALTHY._replace(current_a=(0.2,) + (2.0,) * 5)
    for t in np.arange(0.05, 3.0, 0.05):
        detector.update(t, True, low if int(t / 0.4) % 2 else HEALTHY)
    assert not any(detector.failed)


def hexarotor(**values) -> Commander:
    params = table(SYS_FAILURE_EN=1, **values)
    events = Events()
    return Commander(params, Navigator(params, DEFAULT_HOME, 40.0, events), events, 6)


def fly(c: Commander) -> None:
    state = VehicleState(0.0, HOVER_X.copy(), True, False)
    assert c.request_arm(True, False, state) == ""
    c.events.texts.clear()


def lose_motor(c: Commander, t_s: float = 1.0) -> list[str]:
    """Motor 1 OFF; one step of the checks on its dead ESC; what was said."""
    assert c.inject_failure(FAILURE_UNIT_MOTOR, FAILURE_TYPE_OFF, 1) == ""
    dead = HEALTHY._replace(online=(False,) + (True,) * 5)
    c.check_motors(t_s, lambda: dead, lambda: VehicleState(t_s, HOVER_X.copy(), True, False))
    c.publish()
    return [text for _, text in c.events.texts]


@pytest.mark.parametrize("action, mode, said", [
    (0, modes.LOITER, "Failsafe: motor failure"),
    (1, modes.LOITER, "Failsafe: motor failure, holding"),
    (2, modes.LAND, "Failsafe: motor failure, landing"),
    (3, modes.RTL, "Failsafe: motor failure, returning"),
])
def test_com_act_fail_act_responds_once(action, mode, said):
    c = hexarotor(COM_ACT_FAIL_ACT=action)
    fly(c)
    texts = lose_motor(c)
    assert "ESC1 offline. Land now!" in texts and texts[-1] == said
    assert c.status.mode == mode and c.status.armed
    assert c.status.motor_failures == (True,) + (False,) * 5
    assert c.status.motor_faults == (FAILURE_TYPE_OFF,) + (0,) * 5
    c.events.texts.clear()
    c.request_mode(modes.LOITER, VehicleState(2.0, HOVER_X.copy(), True, False))
    dead = HEALTHY._replace(online=(False,) + (True,) * 5)
    c.check_motors(2.0, lambda: dead, lambda: VehicleState(2.0, HOVER_X.copy(), True, False))
    assert "Failsafe" not in " ".join(text for _, text in c.events.texts)  # not again


def test_com_act_fail_act_terminates():
    c = hexarotor(COM_ACT_FAIL_ACT=4)
    fly(c)
    assert "Flight termination: motors off" in lose_motor(c)
    assert not c.status.armed


def test_motor_injection_types_and_instances():
    c = hexarotor()
    assert c.inject_failure(FAILURE_UNIT_MOTOR, FAILURE_TYPE_WRONG, 6) == ""
    assert c.publish().motor_faults == (0,) * 5 + (FAILURE_TYPE_WRONG,)
    assert "outside 0 (all) .. 6" in c.inject_failure(FAILURE_UNIT_MOTOR, FAILURE_TYPE_OFF, 7)
    with pytest.raises(Unsupported):
        c.inject_failure(FAILURE_UNIT_MOTOR, 3, 1)  # GARBAGE
    assert c.inject_failure(FAILURE_UNIT_MOTOR, 0, 0) == ""
    assert c.publish().motor_faults == (0,) * 6
