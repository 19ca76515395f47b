"""Vehicle parameters: the IRIS+ of the package's ``iris_plus.toml``, and the airframes of
``mpcgps sitl --airframe`` (AIRFRAME_FILES: the IRIS+ quad and a hexarotor).

The vehicle always flies the *true* parameters; controllers (MPC, the built-in autopilot) use a
*nominal* model that may differ from them by one of the paper's model errors (§V-B), each
derived here from the base parameters and registered in flightstack/core/registry.py:
``mass`` (+0.05 kg on the vehicle), ``rotor-bias`` (+8 % speed on the two right-hand rotors),
``perturbed`` (the model's parameters rounded to one significant digit).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from flightstack.core.errors import ConfigError, unknown_key
from flightstack.core.registry import MODEL_ERRORS

GRAVITY_M_S2 = 9.80665
"""Standard gravity, the value iris_plus.toml's derived hover speed uses."""


AIRFRAME_FILES = {"quad": "iris_plus.toml", "hex": "hexarotor.toml"}
"""The packaged parameter file of each airframe, in flightstack/core/choices.py AIRFRAMES's
order."""


@dataclass(frozen=True)
class QuadrotorParams:
    """Physical parameters of a multirotor in body FRD; SI units throughout. The paper's
    IRIS+ quad-X has four rotors (``packed``: the quad's kernels, flightstack/core/dynamics.py);
    an airframe with more flies the N-rotor kernels (``packed_rotors``,
    flightstack/core/multirotor.py)."""

    mass_kg: float
    """Take-off mass."""
    inertia_kg_m2: tuple[float, float, float]
    """Diagonal of the inertia tensor about body x, y, z."""
    collision_box_m: tuple[float, float, float]
    """Length, width, height of the body's collision box (paper: 0.47 x 0.47 x 0.11 m)."""
    rotor_positions_frd_m: tuple[tuple[float, float, float], ...]
    """Rotor hub positions in body FRD, PX4's motor order (quad-X: FR, BL, FL, BR)."""
    rotor_spin: tuple[float, ...]
    """+1 for a rotor spinning counter-clockwise seen from above, -1 for clockwise."""
    thrust_coefficient: float
    """k_f in T_i = k_f w_i^2 (N s^2 / rad^2)."""
    moment_constant_m: float
    """k_m: yaw reaction torque = k_m T_i."""
    max_speed_rad_s: float
    """Upper rotor speed limit."""
    min_speed_rad_s: float
    """Lower rotor speed limit while spinning (PX4 maps command 0 to it)."""
    rotor_drag_coefficient: float
    """lambda_1 of Martin & Salaun: H-force = -|w_i| lambda_1 v_perp (N s / m per rad/s)."""
    rolling_moment_coefficient: float
    """mu_1: rolling moment = -|w_i| mu_1 v_perp."""
    time_constant_up_s: float
    """First-order motor lag while speeding up."""
    time_constant_down_s: float
    """First-order motor lag while slowing down."""
    body_drag_coefficient: float
    """K_DV of PX4's SIH (SIH_KDV, N/(m/s)): the body's first-order drag F = -K_DV v, in the
    NED frame on the velocity (sih.cpp: ``_Fa_E = -_KDV * _R_N2E * _v_apparent_N``). The
    N-rotor kernels only (flightstack/core/multirotor.py); 0 on the IRIS+, whose drag is its
    rotors'."""
    body_angular_drag_coefficient: float
    """K_DW of PX4's SIH (SIH_KDW, N m/(rad/s)): the body's first-order angular damper
    M = -K_DW w_B on the body rates (sih.cpp: ``_Ma_B = -_KDW * _w_B``). As
    body_drag_coefficient: the N-rotor kernels only, 0 on the IRIS+."""
    rotor_speed_scale: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)
    """Multiplicative speed bias per rotor (1.08 on the right rotors for ``rotor-bias``), one
    per rotor."""
    gravity_m_s2: float = GRAVITY_M_S2
    """Gravitational acceleration, along NED +z."""

    @property
    def rotor_count(self) -> int:
        """Number of rotors (motors)."""
        return len(self.rotor_positions_frd_m)

    @property
    def hover_speed_rad_s(self) -> float:
        """Rotor speed at which the N rotors carry the weight: sqrt(m g / (N k_f))."""
        return math.sqrt(self.mass_kg * self.gravity_m_s2
                         / (self.rotor_count * self.thrust_coefficient))

    @classmethod
    def from_toml(cls, path: str | Path | None = None) -> QuadrotorParams:
        """Read ``[body]`` and ``[rotors]`` of an iris_plus.toml; None reads the packaged copy."""
        data, source = read_iris_toml(path)
        return cls.from_dict(data, source)

    @classmethod
    def from_dict(cls, data: dict, source: str = "<dict>") -> QuadrotorParams:
        """Build from the parsed TOML tables, rejecting unknown or missing keys by name."""
        body = _table(data, "body", source, {
            "mass_kg", "inertia_kg_m2", "collision_box_m", "drag_coefficient_N_s_per_m",
            "angular_drag_coefficient_N_m_s_per_rad",
        })
        rotors = _table(
            data,
            "rotors",
            source,
            {
                "positions_flu_m", "spin", "thrust_coefficient_N_per_rad2_s2",
                "moment_constant_m", "max_speed_rad_s", "min_speed_rad_s",
                "rotor_drag_coefficient", "rolling_moment_coefficient",
                "time_constant_up_s", "time_constant_down_s",
            },
        )
        spins = {"ccw": 1.0, "cw": -1.0}
        try:
            spin = tuple(spins[s] for s in rotors["spin"])
        except KeyError as exc:
            raise ConfigError(f"{source}: rotors.spin entries must be 'ccw' or 'cw'") from exc
        positions = tuple((float(x), -float(y), -float(z)) for x, y, z in rotors["positions_flu_m"])
        params = cls(
            mass_kg=float(body["mass_kg"]),
            inertia_kg_m2=tuple(float(v) for v in body["inertia_kg_m2"]),
            collision_box_m=tuple(float(v) for v in body["collision_box_m"]),
            rotor_positions_frd_m=positions,
            rotor_spin=spin,
            thrust_coefficient=float(rotors["thrust_coefficient_N_per_rad2_s2"]),
            moment_constant_m=float(rotors["moment_constant_m"]),
            max_speed_rad_s=float(rotors["max_speed_rad_s"]),
            min_speed_rad_s=float(rotors["min_speed_rad_s"]),
            rotor_drag_coefficient=float(rotors["rotor_drag_coefficient"]),
            rolling_moment_coefficient=float(rotors["rolling_moment_coefficient"]),
            time_constant_up_s=float(rotors["time_constant_up_s"]),
            time_constant_down_s=float(rotors["time_constant_down_s"]),
            body_drag_coefficient=float(body["drag_coefficient_N_s_per_m"]),
            body_angular_drag_coefficient=float(body["angular_drag_coefficient_N_m_s_per_rad"]),
            rotor_speed_scale=(1.0,) * len(positions),
        )
        params.validate(source)
        return params

    def validate(self, source: str = "<params>") -> None:
        """Raise ConfigError naming the first field that is not physically meaningful."""
        positive = {
            "mass_kg": self.mass_kg,
            "thrust_coefficient": self.thrust_coefficient,
            "max_speed_rad_s": self.max_speed_rad_s,
            "time_constant_up_s": self.time_constant_up_s,
            "time_constant_down_s": self.time_constant_down_s,
        }
        for name, value in positive.items():
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"{source}: {name} must be a positive number, got {value}")
        if len(self.inertia_kg_m2) != 3 or min(self.inertia_kg_m2) <= 0:
            raise ConfigError(f"{source}: inertia_kg_m2 must be three positive numbers")
        n = self.rotor_count
        if n < 4 or len(self.rotor_spin) != n or len(self.rotor_speed_scale) != n:
            raise ConfigError(f"{source}: need at least 4 rotors, each with a position, a spin "
                              "and a speed scale")
        if not 0 <= self.min_speed_rad_s < self.max_speed_rad_s:
            raise ConfigError(f"{source}: need 0 <= min_speed_rad_s < max_speed_rad_s")
        drags = {
            "body_drag_coefficient": self.body_drag_coefficient,
            "body_angular_drag_coefficient": self.body_angular_drag_coefficient,
        }
        for name, value in drags.items():
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"{source}: {name} must be a number >= 0, got {value}")

    def packed(self) -> np.ndarray:
        """The parameters as one float64 vector for the quad's numba kernels (layout: ``P_*``);
        ConfigError for another rotor count (those fly ``packed_rotors``) or a body drag, which
        the quad's kernels (the paper's IRIS+, rotor drag only) do not model."""
        if self.rotor_count != 4:
            raise ConfigError(f"the quad's kernels take 4 rotors, not {self.rotor_count}")
        if self.body_drag_coefficient or self.body_angular_drag_coefficient:
            raise ConfigError("the quad's kernels have no body drag: its coefficients must be 0")
        vec = self._packed_common(P_SIZE)
        vec[P_ROTOR_POS:P_ROTOR_POS + 12] = np.asarray(self.rotor_positions_frd_m).ravel()
        vec[P_SPIN:P_SPIN + 4] = self.rotor_spin
        vec[P_SCALE:P_SCALE + 4] = self.rotor_speed_scale
        return vec

    def packed_rotors(self) -> np.ndarray:
        """The parameters as one float64 vector for the N-rotor kernels: the quad's layout with
        its four-rotor fields (P_ROTOR_POS, P_SPIN, P_SCALE) zero, then P_KDV and P_KDW the
        body drag, P_ROTORS the count and per rotor P_ROTOR_SIZE values (x, y, z FRD, spin,
        speed scale)."""
        n = self.rotor_count
        vec = self._packed_common(P_ROTORS + 1 + P_ROTOR_SIZE * n)
        vec[P_KDV] = self.body_drag_coefficient
        vec[P_KDW] = self.body_angular_drag_coefficient
        vec[P_ROTORS] = n
        rotors = vec[P_ROTORS + 1:].reshape(n, P_ROTOR_SIZE)
        rotors[:, 0:3] = self.rotor_positions_frd_m
        rotors[:, 3] = self.rotor_spin
        rotors[:, 4] = self.rotor_speed_scale
        return vec

    def _packed_common(self, size: int) -> np.ndarray:
        """A zero vector of ``size`` with the fields every layout shares at their P_* offsets."""
        vec = np.zeros(size)
        vec[P_MASS] = self.mass_kg
        vec[P_INERTIA:P_INERTIA + 3] = self.inertia_kg_m2
        vec[P_KF] = self.thrust_coefficient
        vec[P_KM] = self.moment_constant_m
        vec[P_LAMBDA] = self.rotor_drag_coefficient
        vec[P_MU] = self.rolling_moment_coefficient
        vec[P_TAU_UP] = self.time_constant_up_s
        vec[P_TAU_DOWN] = self.time_constant_down_s
        vec[P_W_MIN] = self.min_speed_rad_s
        vec[P_W_MAX] = self.max_speed_rad_s
        vec[P_GRAVITY] = self.gravity_m_s2
        vec[P_BOX:P_BOX + 3] = self.collision_box_m
        return vec


# Layout of QuadrotorParams.packed(), shared with the numba kernels in dynamics.py, and of
# packed_rotors() (multirotor.py's), which appends P_KDV, P_KDW and the rotors.
P_MASS = 0
P_INERTIA = 1
P_KF = 4
P_KM = 5
P_LAMBDA = 6
P_MU = 7
P_TAU_UP = 8
P_TAU_DOWN = 9
P_W_MIN = 10
P_W_MAX = 11
P_GRAVITY = 12
P_ROTOR_POS = 13
P_SPIN = 25
P_SCALE = 29
P_BOX = 33
P_SIZE = 36
P_KDV = P_SIZE
"""packed_rotors: the body drag coefficient (SIH_KDV), after the quad's layout."""
P_KDW = P_SIZE + 1
"""packed_rotors: the body angular drag coefficient (SIH_KDW)."""
P_ROTORS = P_SIZE + 2
"""packed_rotors: the rotor count, then the rotors' records."""
P_ROTOR_SIZE = 5
"""packed_rotors: values per rotor (x, y, z FRD, spin, speed scale)."""


def read_iris_toml(path: str | Path | None = None,
                   packaged: str = "iris_plus.toml") -> tuple[dict, str]:
    """(parsed tables, source name) of an iris_plus.toml; None reads the packaged file
    ``packaged`` (flightstack/core/data)."""
    if path is None:
        text = resources.files("flightstack.core").joinpath(f"data/{packaged}").read_text()
        source = packaged
    else:
        text = Path(path).read_text()
        source = str(path)
    try:
        return tomllib.loads(text), source
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML: {exc}") from exc


def _table(data: dict, name: str, source: str, keys: set[str]) -> dict:
    """Return table ``name`` after checking it has exactly ``keys``."""
    table = data.get(name)
    if not isinstance(table, dict):
        raise ConfigError(f"{source}: missing table [{name}]")
    unknown = sorted(set(table) - keys)
    if unknown:
        raise unknown_key(source, unknown[0], keys, name)
    missing = sorted(keys - set(table))
    if missing:
        raise ConfigError(f"{source}: missing key '{missing[0]}' in [{name}]")
    return table


def iris_plus() -> QuadrotorParams:
    """The nominal IRIS+ (packaged iris_plus.toml)."""
    return QuadrotorParams.from_toml()


def airframe_params(name: str) -> QuadrotorParams:
    """The nominal parameters of an airframe of AIRFRAME_FILES (ConfigError naming them)."""
    if name not in AIRFRAME_FILES:
        raise ConfigError(f"unknown airframe {name!r}: expected one of "
                          f"{', '.join(AIRFRAME_FILES)}")
    data, source = read_iris_toml(packaged=AIRFRAME_FILES[name])
    return QuadrotorParams.from_dict(data, source)


def round_significant(value: float, digits: int = 1) -> float:
    """Round to ``digits`` significant digits (the paper's 'perturbed model parameters')."""
    if value == 0 or not math.isfinite(value):
        return value
    return round(value, digits - 1 - int(math.floor(math.log10(abs(value)))))


def perturbed(params: QuadrotorParams, digits: int = 1) -> QuadrotorParams:
    """Every physical parameter rounded to ``digits`` significant digits (paper §V-B), the
    body drag too (a coefficient of the model like the rotors'; the IRIS+'s 0 stays 0, the
    SIH hex's 0.025 becomes 0.03)."""
    def rnd(v):
        return round_significant(v, digits)

    return dataclasses.replace(
        params,
        mass_kg=rnd(params.mass_kg),
        inertia_kg_m2=tuple(rnd(v) for v in params.inertia_kg_m2),
        rotor_positions_frd_m=tuple(tuple(rnd(v) for v in p) for p in params.rotor_positions_frd_m),
        thrust_coefficient=rnd(params.thrust_coefficient),
        moment_constant_m=rnd(params.moment_constant_m),
        rotor_drag_coefficient=rnd(params.rotor_drag_coefficient),
        rolling_moment_coefficient=rnd(params.rolling_moment_coefficient),
        time_constant_up_s=rnd(params.time_constant_up_s),
        time_constant_down_s=rnd(params.time_constant_down_s),
        body_drag_coefficient=rnd(params.body_drag_coefficient),
        body_angular_drag_coefficient=rnd(params.body_angular_drag_coefficient),
    )


def right_hand_rotors(params: QuadrotorParams) -> list[int]:
    """Indices of the rotors on the body's right side (FRD y > 0): FR and BR for a quad-X."""
    return [i for i, p in enumerate(params.rotor_positions_frd_m) if p[1] > 0]


Pair = tuple[QuadrotorParams, QuadrotorParams]
"""(true parameters the vehicle flies, nominal parameters controllers use)."""


def no_error(base: QuadrotorParams) -> Pair:
    """``none``: the vehicle flies the model."""
    return base, base


def mass_error(base: QuadrotorParams) -> Pair:
    """``mass``: the vehicle is 0.05 kg heavier than the model (paper §V-B)."""
    return dataclasses.replace(base, mass_kg=base.mass_kg + 0.05), base


def rotor_bias_error(base: QuadrotorParams) -> Pair:
    """``rotor-bias``: the vehicle's right-hand rotors spin 8 % faster than commanded."""
    scale = [1.0] * base.rotor_count
    for i in right_hand_rotors(base):
        scale[i] = 1.08
    return dataclasses.replace(base, rotor_speed_scale=tuple(scale)), base


def perturbed_error(base: QuadrotorParams) -> Pair:
    """``perturbed``: the model's parameters rounded to one significant digit."""
    return base, perturbed(base)


def model_error_pair(kind: str, base: QuadrotorParams | None = None) -> Pair:
    """(true, nominal) of the registered model error kind (ConfigError naming the choices
    otherwise). For scripts and tests: a run receives the pair in its Scenario
    (flightstack/core/scenario.py)."""
    return MODEL_ERRORS[kind].pair(base)


def nominal_model(kind: str) -> QuadrotorParams:
    """The model a controller should use under model error ``kind`` (never the true one)."""
    return model_error_pair(kind)[1]
