"""The IRIS+ 3S pack: the current the motors draw, the charge used, the voltage and the charge
left, a simple discharge model.

The current is computed once a control step, from that step's motor outputs, integrated into
the charge used, and the same value is what SYS_STATUS and BATTERY_STATUS report (the status
record, flightstack/core/layout.py).
"""

from __future__ import annotations

CAPACITY_MAH = 5100.0
"""The pack's capacity."""
FULL_CURRENT_A = 12.0 / 0.7
"""Current at full output on all the motors (12 A at a mean output of 0.7)."""
IDLE_CURRENT_A = 0.4
"""Current while disarmed (the electronics)."""
EMPTY_V = 11.1
"""Voltage of the empty pack (3 cells of 3.7 V)."""
FULL_V = 12.6
"""Voltage of the full pack (3 cells of 4.2 V)."""
COULOMBS_PER_MAH = 3.6
"""One mAh in A·s."""


class Battery:
    """The pack's state: what it has given so far and what it gives now."""

    def __init__(self):
        self.consumed_mah = 0.0
        """Charge used since boot."""
        self.current_a = IDLE_CURRENT_A
        """The current of the latest step."""

    def draw(self, motor_outputs: list[float], armed: bool, dt_s: float) -> None:
        """One step of ``dt_s`` at these normalized motor outputs in [0, 1]."""
        self.current_a = (FULL_CURRENT_A * sum(motor_outputs) / len(motor_outputs) if armed
                          else IDLE_CURRENT_A)
        self.consumed_mah += self.current_a * dt_s / COULOMBS_PER_MAH

    @property
    def remaining(self) -> float:
        """Charge left, a fraction of the capacity in [0, 1]."""
        return max(0.0, 1.0 - self.consumed_mah / CAPACITY_MAH)

    @property
    def voltage_v(self) -> float:
        """Pack voltage, linear in the charge left."""
        return EMPTY_V + (FULL_V - EMPTY_V) * self.remaining


ESC_CURRENT_PER_OUTPUT_A = 35.0
"""What a simulated ESC reports drawing per unit of its motor's normalized output: PX4's
default MOTFAIL_C2T, as PX4 SITL's ESC telemetry meets it, so that FD_ACT_EN's current check
passes a healthy motor at PX4's defaults on any airframe. The pack's current is the battery's
own model (``Battery.draw``)."""


def esc_currents_a(motor_outputs: list[float]) -> list[float]:
    """The current each ESC reports at its motor's actual normalized output."""
    return [ESC_CURRENT_PER_OUTPUT_A * c for c in motor_outputs]
