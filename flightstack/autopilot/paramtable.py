"""The vehicle's parameter table, served over the MAVLink PARAM protocol.

The table is PX4's: every parameter of the modules this vehicle emulates (commander, navigator
with mission, RTL and geofence, multicopter position / attitude / rate control, land and failure
detector, control allocation, sensors, EKF2, battery, PWM outputs, simulation, MAVLink), with
PX4's names, types, defaults and ranges, as data in data/px4_parameters.csv (taken from PX4's
module YAML and parameter definitions; its ``source`` column names each one's file and
commit). ``USED`` names those the vehicle acts on, each with what it does here; every other
one is accepted, stored, served and ignored, as docs/design.md §1 says. The simulation's own
settings (``SIM_*`` beyond PX4's) are declared in ``simulation_specs``. Parameters are sorted
by name, PX4's index order. INT32 values travel PX4-style: the int's four bytes reinterpreted
as the float32 param_value (what MAVProxy and QGroundControl decode for autopilot PX4).
"""

from __future__ import annotations

import csv
import functools
import math
from dataclasses import dataclass, replace
from pathlib import Path

from flightstack.core import codec
from flightstack.core.codec import mavlink
from flightstack.core.params import QuadrotorParams, airframe_params

PX4_PARAMETERS = Path(__file__).with_name("data") / "px4_parameters.csv"
"""PX4's parameter metadata: name, type (INT32 or FLOAT), default, min, max (empty: none), unit,
group, source."""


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
    used: bool = True
    """The vehicle acts on it (False: accepted, stored, served and ignored)."""


USED = {
    "COM_OF_LOSS_T": "offboard loss timeout before the LAND failsafe, s",
    "COM_RC_LOSS_T": "manual control loss timeout of the stick modes, s",
    "COM_DISARM_LAND": "disarm this long after landing, s",
    "COM_DISARM_PRFLT": "disarm when armed this long without taking off, s (0: never)",
    "MIS_TAKEOFF_ALT": "takeoff altitude, m",
    "MPC_LAND_SPEED": "landing descent speed, m/s",
    "MPC_TKO_SPEED": "takeoff climb speed, m/s",
    "MPC_XY_VEL_MAX": "horizontal speed limit of the built-in controller, m/s",
    "MPC_XY_CRUISE": "horizontal speed of goto and return, m/s",
    "MPC_Z_VEL_MAX_UP": "climb speed limit, m/s",
    "MPC_Z_VEL_MAX_DN": "descent speed limit, m/s",
    "MPC_VEL_MANUAL": "horizontal speed at full stick in POSCTL, m/s",
    "MPC_MAN_TILT_MAX": "tilt at full stick in ALTCTL and STABILIZED, deg",
    "MPC_MAN_Y_MAX": "yaw rate at full stick, deg/s",
    "MPC_ACC_HOR": "deceleration of a hold's braking distance (its stopping point), m/s^2",
    "MPC_JERK_AUTO": "jerk of a hold's braking delay (its stopping point), m/s^3",
    "MC_ACRO_R_MAX": "body rate at full stick in ACRO, deg/s",
    "RTL_RETURN_ALT": "return altitude above home (kept below a task world's obstacles), m",
    "RTL_DESCEND_ALT": "altitude above home to descend to before landing, m",
    "NAV_ACC_RAD": "waypoint acceptance radius when the item gives none; RTL's cone floor, m",
    "RTL_CONE_ANG": "half angle of RTL's return cone about home, deg (0: always RTL_RETURN_ALT)",
    "RTL_MIN_DIST": "within this of home RTL returns inside the cone, m",
    "GF_ACTION": "geofence breach: 0 none, 1 warning, 2 hold, 3 return, 4 terminate, 5 land",
    "GF_MAX_HOR_DIST": "largest distance from home, m (0: none)",
    "GF_MAX_VER_DIST": "largest altitude above home, m (0: none)",
    "GF_CONT_H_MARGIN": "contingency geofence: GF_CONT_ACTION this far inside GF_MAX_HOR_DIST "
                        "and the fence plan's polygons and circles, m (0: off)",
    "GF_CONT_ACTION": "within GF_CONT_H_MARGIN: 1 warning, 2 hold, 3 return, 5 land",
    "SYS_FAILURE_EN": "1 enables MAV_CMD_INJECT_FAILURE",
    "CA_FAILURE_MODE": "motor failure handling: 0 ignore, 1 remove the first failed motor and "
                       "stop its opposite (PX4 main's; flightstack/autopilot/allocation.py)",
    "COM_ACT_FAIL_ACT": "motor failure response: 0 warning, 1 hold, 2 land, 3 return, "
                        "4 terminate",
    "FD_ACT_EN": "1 adds the ESC current check of a motor failure (MOTFAIL_*)",
    "MOTFAIL_C2T": "a motor's expected current at full command, A (the simulated ESCs draw "
                   "17.1 A / motors: 4.29 A on the quad, 2.86 A on the hex)",
    "MOTFAIL_OFF": "current off the expected one that counts as a failure, A",
    "MOTFAIL_TIME": "how long the current must be off before the motor has failed, s",
    "MAV_SYS_ID": "MAVLink system id (1 + instance; set at boot)",
    "FLW_TGT_HT": "AUTO.FOLLOW_TARGET's height above home (or the target), m",
    "FLW_TGT_DST": "AUTO.FOLLOW_TARGET's distance from the target, m",
    "FLW_TGT_FA": "AUTO.FOLLOW_TARGET's angle from the target's course, deg (0 in front)",
    "FLW_TGT_ALT_M": "AUTO.FOLLOW_TARGET's height: 0 and 1 above home, 2 above the target",
    "FLW_TGT_MAX_VEL": "AUTO.FOLLOW_TARGET's top speed around the target, m/s",
    "FLW_TGT_RS": "follow target estimate: 0 follows each report, 1 barely moves",
    "MAV_HB_FORW_EN": "1: a HEARTBEAT one link receives is forwarded to the others, as every "
                      "other message (0: kept)",
    "MC_AIRMODE": "airmode: 0 off (the thrust only lowered, yaw given up first), 1 "
                  "roll/pitch, 2 roll/pitch/yaw keep the torque by moving the thrust "
                  "(flightstack/autopilot/allocation.py)",
    "MAV_TYPE": "HEARTBEAT's vehicle type (the airframe's: 2 quadrotor, 13 hexarotor)",
    **{f"PWM_MAIN_{kind}{n}": what.format(n) for n in range(1, 17) for kind, what in (
        ("FUNC", "output {}'s function: 101..108 motor 1..8, 301..306 actuator set 1..6, 0 none"),
        ("DIS", "output {}'s pulse width while disarmed (or its actuator unset), us"),
        ("MIN", "output {}'s pulse width at the lowest command, us"),
        ("MAX", "output {}'s pulse width at the highest command, us"))},
}
"""The PX4 parameters the vehicle acts on, with what each does here."""
AIRFRAME_IDS = {"quad": (10015, mavlink.MAV_TYPE_QUADROTOR),
                "hex": (10044, mavlink.MAV_TYPE_HEXAROTOR)}
"""Each airframe's PX4 SYS_AUTOSTART and MAV_TYPE: PX4's ROMFS init.d-posix airframes
10015_gazebo-classic_iris (the IRIS whose model the quad is) and 10044_sihsim_hex (the SIH
hexarotor whose motor layout the hexarotor has)."""


def airframe_defaults(name: str, nominal: QuadrotorParams) -> dict[str, float]:
    """PX4's parameters an airframe file sets (``param set-default``), from the nominal
    airframe: SYS_AUTOSTART and MAV_TYPE (AIRFRAME_IDS), CA_ROTOR_COUNT and per rotor i
    CA_ROTORi_PX/_PY/_PZ (its hub in FRD, m), _KM (spin x k_m: positive counter-clockwise, as
    PX4's) and _CT (its thrust at full speed, N), and outputs 1..N driving motors 1..N."""
    autostart, mav_type = AIRFRAME_IDS[name]
    defaults = {"SYS_AUTOSTART": autostart, "MAV_TYPE": mav_type,
                "CA_ROTOR_COUNT": nominal.rotor_count}
    full_thrust_n = nominal.thrust_coefficient * nominal.max_speed_rad_s ** 2
    for i, (x, y, z) in enumerate(nominal.rotor_positions_frd_m):
        defaults.update({f"CA_ROTOR{i}_PX": x, f"CA_ROTOR{i}_PY": y, f"CA_ROTOR{i}_PZ": z,
                         f"CA_ROTOR{i}_KM": nominal.rotor_spin[i] * nominal.moment_constant_m,
                         f"CA_ROTOR{i}_CT": full_thrust_n,
                         f"PWM_MAIN_FUNC{i + 1}": 101 + i})
    return {key: float(value) for key, value in defaults.items()}


SPEED_SCALED_TIMEOUTS_S = {"COM_DL_LOSS_T": 10.0, "COM_RC_LOSS_T": 0.5, "COM_OF_LOSS_T": 0.5}
"""PX4 SITL's rcS: when the simulation runs faster or slower than real time
(PX4_SIM_SPEED_FACTOR), these link-loss timeouts are set to the real-time factor times these
seconds, so that a client's wall-clock pauses cost it no more than at 1x."""


def speed_scaled_timeouts(speed: float) -> dict[str, float]:
    """The values rcS sets at this real-time factor, within each parameter's range; none at
    1x (PX4's defaults stand)."""
    if speed == 1.0:
        return {}
    out = {}
    for name, seconds in SPEED_SCALED_TIMEOUTS_S.items():
        spec = px4_specs()[name]
        value = min(max(speed * seconds, spec.minimum), spec.maximum)
        out[name] = float(round(value)) if spec.integer else value
    return out


@functools.lru_cache(maxsize=1)
def px4_specs() -> dict[str, ParamSpec]:
    """PX4's parameters (PX4_PARAMETERS) by name, USED ones with their description, the rest
    described as accepted and ignored; a missing bound is the type's range."""
    specs = {}
    with open(PX4_PARAMETERS, newline="") as f:
        for row in csv.DictReader(f):
            integer = row["type"] == "INT32"
            low, high = ((-codec.PARAM_INT32_MAX - 1, codec.PARAM_INT32_MAX) if integer
                         else (-math.inf, math.inf))
            name = row["name"]
            unit = f", {row['unit']}" if row["unit"] else ""
            specs[name] = ParamSpec(
                name, float(row["default"]), float(row["min"]) if row["min"] else low,
                float(row["max"]) if row["max"] else high, integer,
                description=USED.get(name, f"PX4 {row['group']}{unit}: accepted and ignored"),
                used=name in USED)
    return specs


def simulation_specs(seed: int) -> tuple[ParamSpec, ...]:
    """The simulation's own settings (PX4 has no such parameters)."""
    return (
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


def param_specs(system_id: int, seed: int,
                airframe: dict[str, float] | None = None) -> tuple[ParamSpec, ...]:
    """The table for a vehicle with this system id and noise seed, sorted by name, with the
    airframe's defaults (``airframe_defaults``; None: the quad's)."""
    specs = dict(px4_specs())
    specs["MAV_SYS_ID"] = replace(specs["MAV_SYS_ID"], default=float(system_id), read_only=True)
    if airframe is None:
        airframe = airframe_defaults("quad", airframe_params("quad"))
    for name, value in airframe.items():
        specs[name] = replace(specs[name], default=value)
    for spec in simulation_specs(seed):
        specs[spec.name] = spec
    return tuple(sorted(specs.values(), key=lambda spec: spec.name))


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
            if spec.maximum == math.inf:
                return f"{name} must be >= {spec.minimum:g}, got {value:g}"
            if spec.minimum == -math.inf:
                return f"{name} must be <= {spec.maximum:g}, got {value:g}"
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
