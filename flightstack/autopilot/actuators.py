"""The PWM outputs PX4's simulated output driver (pwm_out_sim) drives, as ACTUATOR_OUTPUT_STATUS
reports them, and the actuator set DO_SET_ACTUATOR writes.

Each of the 16 outputs n has PX4's function parameter PWM_MAIN_FUNCn (101..108: motor 1..8;
301..306: "Peripheral via Actuator Set 1..6"; 0: none) and its disarmed, minimum and maximum
pulse widths PWM_MAIN_DISn, _MINn, _MAXn (µs). A motor output is its normalized command c
mapped onto [MIN, MAX] while the motors run, the disarmed width while they are stopped; an
actuator-set output is MIN + (v + 1) / 2 (MAX - MIN) of the set's value v in [-1, 1], the
disarmed width until it is first set; an output without a function, or for a motor the
airframe lacks, reads 0. The airframe routes outputs 1..N to its motors 1..N
(PWM_MAIN_FUNC1..N = 101..100+N, as PX4's airframes do; flightstack/autopilot/paramtable.py).
"""

from __future__ import annotations

import math

import numpy as np

from flightstack.autopilot.paramtable import ParameterTable
from flightstack.core import codec

OUTPUTS = 16
"""PWM_MAIN outputs of pwm_out_sim."""
MOTOR_1 = 101
"""Output function of motor 1 (motor m is MOTOR_1 + m - 1)."""
ACTUATOR_SET_1 = 301
"""Output function of "Peripheral via Actuator Set 1" (set value k is ACTUATOR_SET_1 + k - 1)."""
SET_VALUES = 6
"""Values of the actuator set (DO_SET_ACTUATOR params 1..6)."""


class ActuatorSet:
    """DO_SET_ACTUATOR's six values (NaN until set) of actuator set index 0."""

    def __init__(self) -> None:
        self.values = np.full(SET_VALUES, math.nan)

    def set(self, params: tuple[float, ...]) -> str:
        """DO_SET_ACTUATOR params 1..6 (NaN: leave that one) and the set index (param 7, only
        0); '' or why not."""
        if params[6] != 0:
            return f"Actuator set index {params[6]:g} not available (only 0)"
        new = [v for v in params[:SET_VALUES] if not math.isnan(v)]
        if any(not -1.0 <= v <= 1.0 for v in new):
            return "Actuator values must lie in [-1, 1] (NaN: unchanged)"
        for k, value in enumerate(params[:SET_VALUES]):
            if not math.isnan(value):
                self.values[k] = value
        return ""

    def reset(self) -> None:
        """Every value unset again (an episode reset)."""
        self.values[:] = math.nan


OUTPUT_PARAMS = tuple(tuple(f"PWM_MAIN_{kind}{n}" for kind in ("FUNC", "DIS", "MIN", "MAX"))
                      for n in range(1, OUTPUTS + 1))
"""Each output's function, disarmed, minimum and maximum parameter names."""


def output_widths_s(params: ParameterTable, motor_outputs, motors_running: bool,
                    set_values: tuple[float, ...],
                    stopped: tuple[bool, ...] = ()) -> np.ndarray:
    """The 16 outputs' pulse widths in seconds (module docstring), the actuator set's values
    as the commander publishes them; a motor in ``stopped`` (its output stopped, PX4's NaN
    actuator) reads its disarmed width."""
    out = np.zeros(OUTPUTS)
    for n, (func, dis, lo, hi) in enumerate(OUTPUT_PARAMS, 1):
        function = int(params[func])
        disarmed, low, high = params[dis], params[lo], params[hi]
        if MOTOR_1 <= function < MOTOR_1 + len(motor_outputs):
            motor = function - MOTOR_1
            running = motors_running and not (stopped and stopped[motor])
            width = low + motor_outputs[motor] * (high - low) if running else disarmed
        elif ACTUATOR_SET_1 <= function < ACTUATOR_SET_1 + SET_VALUES:
            value = set_values[function - ACTUATOR_SET_1]
            width = disarmed if math.isnan(value) else low + (value + 1.0) / 2.0 * (high - low)
        else:
            width = 0.0
        out[n - 1] = codec.seconds_from_usec(width)  # the parameters' µs, the record's s
    return out
