"""The vehicle's parameter table, served over the MAVLink PARAM protocol.

Names follow PX4 where PX4 has the parameter (COM_OF_LOSS_T, MIS_TAKEOFF_ALT, ...); the
simulation's own settings start with SIM_. INT32 values travel PX4-style: the int's four bytes
reinterpreted as the float32 param_value (what MAVProxy and QGroundControl decode for
autopilot PX4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flightstack.core import codec


@dataclass(frozen=True)
class ParamSpec:
    """One parameter's definition."""

    name: str
    """Parameter id (at most 16 characters)."""
    default: float
    """Value at boot."""
    minimum: float
    """Smallest accepted value."""
    maximum: float
    """Largest accepted value."""
    integer: bool = False
    """INT32 rather than REAL32."""
    read_only: bool = False
    """Set at boot; PARAM_SET is refused."""
    description: str = ""
    """What it does, with its unit."""


def param_specs(system_id: int, seed: int) -> tuple[ParamSpec, ...]:
    """The table for a vehicle with this system id and noise seed."""
    return (
        ParamSpec("COM_OF_LOSS_T", 1.0, 0.0, 60.0,
                  description="offboard loss timeout before the LAND failsafe, s"),
        ParamSpec("COM_RC_LOSS_T", 0.5, 0.0, 35.0,
                  description="manual control loss timeout of the stick modes, s"),
        ParamSpec("COM_DISARM_LAND", 2.0, 0.0, 20.0,
                  description="disarm this long after landing, s"),
        ParamSpec("COM_DISARM_PRFLT", 10.0, 0.0, 30.0,
                  description="disarm when armed this long without taking off, s (0: never)"),
        ParamSpec("MIS_TAKEOFF_ALT", 2.5, 0.0, 80.0, description="takeoff altitude, m"),
        ParamSpec("MPC_LAND_SPEED", 0.7, 0.2, 1.2, description="landing descent speed, m/s"),
        ParamSpec("MPC_TKO_SPEED", 1.5, 0.5, 3.0, description="takeoff climb speed, m/s"),
        ParamSpec("MPC_XY_VEL_MAX", 12.0, 0.0, 20.0,
                  description="horizontal speed limit of the built-in controller, m/s"),
        ParamSpec("MPC_XY_CRUISE", 5.0, 3.0, 20.0,
                  description="horizontal speed of goto and return, m/s"),
        ParamSpec("MPC_Z_VEL_MAX_UP", 3.0, 0.5, 8.0, description="climb speed limit, m/s"),
        ParamSpec("MPC_Z_VEL_MAX_DN", 1.5, 0.5, 4.0, description="descent speed limit, m/s"),
        ParamSpec("MPC_VEL_MANUAL", 10.0, 3.0, 20.0,
                  description="horizontal speed at full stick in POSCTL, m/s"),
        ParamSpec("MPC_MAN_TILT_MAX", 35.0, 0.0, 90.0,
                  description="tilt at full stick in ALTCTL and STABILIZED, deg"),
        ParamSpec("MPC_MAN_Y_MAX", 150.0, 0.0, 400.0,
                  description="yaw rate at full stick, deg/s"),
        ParamSpec("MC_ACRO_R_MAX", 720.0, 0.0, 1800.0,
                  description="body rate at full stick in ACRO, deg/s"),
        ParamSpec("RTL_RETURN_ALT", 60.0, 0.0, 150.0,
                  description="return altitude above home (kept below a task world's "
                              "obstacles), m"),
        ParamSpec("RTL_DESCEND_ALT", 30.0, 2.0, 100.0,
                  description="altitude above home to descend to before landing, m"),
        ParamSpec("NAV_ACC_RAD", 2.0, 0.05, 200.0,
                  description="waypoint acceptance radius when the item gives none, m"),
        ParamSpec("GF_ACTION", 2, 0, 5, integer=True,
                  description="geofence breach: 0 none, 1 warning, 2 hold, 3 return, "
                              "4 terminate, 5 land"),
        ParamSpec("GF_MAX_HOR_DIST", 0.0, 0.0, 10000.0,
                  description="largest distance from home, m (0: none)"),
        ParamSpec("GF_MAX_VER_DIST", 0.0, 0.0, 10000.0,
                  description="largest altitude above home, m (0: none)"),
        ParamSpec("SYS_FAILURE_EN", 0, 0, 1, integer=True,
                  description="1 enables MAV_CMD_INJECT_FAILURE"),
        ParamSpec("MAV_SYS_ID", system_id, 1, 254, integer=True, read_only=True,
                  description="MAVLink system id (1 + instance)"),
        ParamSpec("SIM_NOISE_SCALE", 1.0, 0.0, 10.0,
                  description="multiplies every sensor noise standard deviation"),
        ParamSpec("SIM_LASER_STD", 0.02, 0.0, 1.0, description="laser range noise, m"),
        ParamSpec("SIM_ACC_STD", 0.05, 0.0, 5.0, description="accelerometer noise, m/s^2"),
        ParamSpec("SIM_GYRO_STD", 0.005, 0.0, 1.0, description="gyro noise, rad/s"),
        ParamSpec("SIM_ATT_STD", 0.005, 0.0, 0.5, description="attitude estimate noise, rad"),
        ParamSpec("SIM_VEL_STD", 0.05, 0.0, 2.0, description="velocity sensor noise, m/s"),
        ParamSpec("SIM_RNG_STD", 0.01, 0.0, 1.0, description="rangefinder noise, m"),
        ParamSpec("SIM_MOCAP_STD", 0.0, 0.0, 0.5, description="motion-capture noise, m"),
        ParamSpec("SIM_SEED", seed, 0, codec.PARAM_INT32_MAX, integer=True,
                  description="sensor noise seed; setting it restarts the noise stream"),
    )


class ParameterTable:
    """Current parameter values, by name and by index."""

    def __init__(self, specs: tuple[ParamSpec, ...]):
        self.specs = specs
        self._index = {spec.name: i for i, spec in enumerate(specs)}
        self.values = {spec.name: float(spec.default) for spec in specs}

    def __len__(self) -> int:
        return len(self.specs)

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def index(self, name: str) -> int:
        """Position of a parameter, or -1 if unknown."""
        return self._index.get(name, -1)

    def spec(self, index: int) -> ParamSpec:
        """Definition at a position."""
        return self.specs[index]

    def set(self, name: str, value: float) -> str:
        """Set a value; returns '' on success or the reason it was refused."""
        i = self.index(name)
        if i < 0:
            return f"unknown parameter {name}"
        spec = self.specs[i]
        if spec.read_only:
            return f"{name} is read-only"
        if not math.isfinite(value):
            return f"{name}: value is not finite"
        if spec.integer and value != int(value):
            return f"{name} takes an integer"
        if not spec.minimum <= value <= spec.maximum:
            return f"{name} must be in [{spec.minimum:g}, {spec.maximum:g}], got {value:g}"
        self.values[name] = float(value)
        return ""

    def wire_value(self, name: str) -> tuple[float, int]:
        """(param_value, param_type) as sent in PARAM_VALUE (INT32 bytewise, PX4 style)."""
        spec = self.specs[self._index[name]]
        return codec.param_to_wire(self.values[name], spec.integer)

    def from_wire(self, name: str, param_value: float, param_type: int) -> float:
        """Decode a PARAM_SET value: INT32 bytewise when the parameter is an integer."""
        i = self.index(name)
        if i >= 0 and self.specs[i].integer:
            return codec.param_from_wire(param_value, param_type)
        return float(param_value)
