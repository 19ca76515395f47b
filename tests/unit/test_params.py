"""Vehicle parameters: the packaged IRIS+, validation, and the paper's model errors (params.py)."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from importlib import resources

import numpy as np
import pytest

from flightstack.core.errors import ConfigError
from flightstack.core.params import (
    P_GRAVITY,
    P_KF,
    P_MASS,
    P_ROTOR_POS,
    P_SCALE,
    P_SIZE,
    P_SPIN,
    QuadrotorParams,
    airframe_params,
    iris_plus,
    model_error_pair,
    nominal_model,
    perturbed,
    right_hand_rotors,
    round_significant,
)
from flightstack.core.registry import MODEL_ERRORS

PACKAGED = tomllib.loads(
    resources.files("flightstack.core").joinpath("data/iris_plus.toml").read_text())


def write_toml(tmp_path, data: dict) -> str:
    """Write the [body] and [rotors] tables of ``data`` as a TOML file; returns its path."""
    lines = []
    for table in ("body", "rotors"):
        if table not in data:
            continue
        lines.append(f"[{table}]")
        for key, value in data[table].items():
            lines.append(f"{key} = {toml_value(value)}")
    path = tmp_path / "vehicle.toml"
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def toml_value(value) -> str:
    """A TOML literal for numbers, strings and (nested) lists."""
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    return repr(value)


def packaged_tables() -> dict:
    """A deep copy of the packaged [body] and [rotors] tables."""
    return {"body": dict(PACKAGED["body"]), "rotors": dict(PACKAGED["rotors"])}


# ---- the packaged IRIS+ -------------------------------------------------------------------

def test_packaged_iris_plus_loads():
    p = iris_plus()
    assert p.mass_kg == 1.5
    assert p.inertia_kg_m2 == (0.029125, 0.029125, 0.055225)
    assert p.collision_box_m == (0.47, 0.47, 0.11)
    assert p.thrust_coefficient == 5.84e-6
    assert p.moment_constant_m == 0.06
    assert (p.min_speed_rad_s, p.max_speed_rad_s) == (100.0, 1100.0)
    assert p.rotor_drag_coefficient == 1.75e-4
    assert p.rolling_moment_coefficient == 1.0e-6
    assert (p.time_constant_up_s, p.time_constant_down_s) == (0.0125, 0.025)
    assert p.rotor_speed_scale == (1.0, 1.0, 1.0, 1.0)
    assert p.gravity_m_s2 == 9.80665


def test_packaged_derived_values_agree_with_the_physical_tables():
    # [derived] is documentation, not input: it must still match what [body]/[rotors] imply.
    p = iris_plus()
    assert PACKAGED["derived"]["hover_speed_rad_s"] == pytest.approx(p.hover_speed_rad_s, abs=0.5)
    thrust_to_weight = 4 * p.thrust_coefficient * p.max_speed_rad_s**2 / (p.mass_kg * 9.80665)
    assert PACKAGED["derived"]["thrust_to_weight"] == pytest.approx(thrust_to_weight, abs=0.01)


def test_rotor_positions_flu_to_frd():
    p = iris_plus()
    expected = (
        (0.13, 0.22, -0.023),   # front-right: FLU y -0.22 -> FRD y +0.22 (right), z up -> -z
        (-0.13, -0.20, -0.023),  # back-left
        (0.13, -0.22, -0.023),  # front-left
        (-0.13, 0.20, -0.023),  # back-right
    )
    assert p.rotor_positions_frd_m == expected
    assert p.rotor_positions_frd_m[0][1] > 0  # front-right rotor is on the right (FRD +y)
    assert right_hand_rotors(p) == [0, 3]


def test_spins():
    assert iris_plus().rotor_spin == (1.0, 1.0, -1.0, -1.0)  # ccw, ccw, cw, cw


def test_hover_speed():
    p = iris_plus()
    assert p.hover_speed_rad_s == pytest.approx(793.7, abs=0.5)
    assert p.hover_speed_rad_s == pytest.approx(math.sqrt(1.5 * 9.80665 / (4 * 5.84e-6)))
    # Four rotors at hover carry exactly the weight.
    assert 4 * p.thrust_coefficient * p.hover_speed_rad_s**2 == pytest.approx(1.5 * 9.80665)


def test_packed_layout():
    p = iris_plus()
    vec = p.packed()
    assert vec.shape == (P_SIZE,)
    assert vec[P_MASS] == 1.5
    assert vec[P_KF] == 5.84e-6
    assert vec[P_GRAVITY] == 9.80665
    np.testing.assert_array_equal(vec[P_ROTOR_POS:P_ROTOR_POS + 3], [0.13, 0.22, -0.023])
    np.testing.assert_array_equal(vec[P_SPIN:P_SPIN + 4], [1, 1, -1, -1])
    np.testing.assert_array_equal(vec[P_SCALE:P_SCALE + 4], [1, 1, 1, 1])


def test_params_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        iris_plus().mass_kg = 2.0


# ---- validation ---------------------------------------------------------------------------

def test_from_toml_reads_a_file(tmp_path):
    data = packaged_tables()
    data["body"]["mass_kg"] = 2.0
    p = QuadrotorParams.from_toml(write_toml(tmp_path, data))
    assert p.mass_kg == 2.0
    assert p.hover_speed_rad_s == pytest.approx(math.sqrt(2.0 * 9.80665 / (4 * 5.84e-6)))


def test_unknown_key_raises_naming_it(tmp_path):
    data = packaged_tables()
    data["rotors"]["k_dd"] = 0.1
    with pytest.raises(ConfigError, match=r"unknown key 'k_dd' in \[rotors\]"):
        QuadrotorParams.from_toml(write_toml(tmp_path, data))
    data = packaged_tables()
    data["rotors"]["max_sped_rad_s"] = data["rotors"].pop("max_speed_rad_s")  # a typo
    with pytest.raises(ConfigError, match=r"in \[rotors\]; did you mean 'max_speed_rad_s'\?"):
        QuadrotorParams.from_toml(write_toml(tmp_path, data))


def test_missing_key_raises_naming_it(tmp_path):
    data = packaged_tables()
    del data["body"]["inertia_kg_m2"]
    with pytest.raises(ConfigError, match=r"missing key 'inertia_kg_m2' in \[body\]"):
        QuadrotorParams.from_toml(write_toml(tmp_path, data))


def test_missing_table_raises(tmp_path):
    data = packaged_tables()
    del data["rotors"]
    with pytest.raises(ConfigError, match=r"missing table \[rotors\]"):
        QuadrotorParams.from_toml(write_toml(tmp_path, data))


def test_bad_spin_raises(tmp_path):
    data = packaged_tables()
    data["rotors"]["spin"] = ["ccw", "ccw", "cw", "clockwise"]
    with pytest.raises(ConfigError, match="rotors.spin"):
        QuadrotorParams.from_toml(write_toml(tmp_path, data))


def test_non_positive_mass_raises(tmp_path):
    data = packaged_tables()
    data["body"]["mass_kg"] = -1.5
    with pytest.raises(ConfigError, match="mass_kg must be a positive number"):
        QuadrotorParams.from_toml(write_toml(tmp_path, data))


def test_speed_limits_order_raises(tmp_path):
    data = packaged_tables()
    data["rotors"]["min_speed_rad_s"] = 1200.0
    with pytest.raises(ConfigError, match="min_speed_rad_s < max_speed_rad_s"):
        QuadrotorParams.from_toml(write_toml(tmp_path, data))


def test_invalid_toml_raises(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("[body\nmass_kg = 1.5\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        QuadrotorParams.from_toml(path)


# ---- model errors -------------------------------------------------------------------------

def test_model_error_none():
    true, nominal = model_error_pair("none")
    assert true == nominal == iris_plus()


def test_model_error_mass_only_on_true_side():
    true, nominal = model_error_pair("mass")
    assert true.mass_kg == pytest.approx(1.55, abs=1e-15)
    assert nominal == iris_plus()
    assert dataclasses.replace(true, mass_kg=1.5) == nominal  # nothing else differs


def test_model_error_rotor_bias_on_right_rotors_of_true_side():
    true, nominal = model_error_pair("rotor-bias")
    assert true.rotor_speed_scale == (1.08, 1.0, 1.0, 1.08)  # front-right, back-right
    assert nominal == iris_plus()
    assert dataclasses.replace(true, rotor_speed_scale=(1.0,) * 4) == nominal


def test_model_error_perturbed_changes_only_nominal_side():
    true, nominal = model_error_pair("perturbed")
    base = iris_plus()
    assert true == base
    assert nominal.mass_kg == 2.0  # 1.5 -> 2 (one significant digit)
    assert nominal.inertia_kg_m2 == (0.03, 0.03, 0.06)  # 0.029125 -> 0.03, 0.055225 -> 0.06
    assert nominal.thrust_coefficient == pytest.approx(6e-6, rel=1e-12)
    assert nominal.moment_constant_m == 0.06
    assert nominal.rotor_drag_coefficient == pytest.approx(2e-4, rel=1e-12)
    assert nominal.rolling_moment_coefficient == pytest.approx(1e-6, rel=1e-12)
    assert nominal.time_constant_up_s == 0.01
    assert nominal.time_constant_down_s == 0.03
    assert nominal.rotor_positions_frd_m == (
        (0.1, 0.2, -0.02), (-0.1, -0.2, -0.02), (0.1, -0.2, -0.02), (-0.1, 0.2, -0.02))
    values = [nominal.mass_kg, *nominal.inertia_kg_m2, nominal.thrust_coefficient,
              nominal.moment_constant_m, nominal.rotor_drag_coefficient,
              nominal.rolling_moment_coefficient, nominal.time_constant_up_s,
              nominal.time_constant_down_s,
              *(c for pos in nominal.rotor_positions_frd_m for c in pos)]
    for v in values:
        assert one_significant_digit(v), v
    assert not one_significant_digit(base.inertia_kg_m2[0])  # the check can fail
    # Spins, limits and gravity are not model parameters to perturb.
    assert nominal.rotor_spin == base.rotor_spin
    assert (nominal.min_speed_rad_s, nominal.max_speed_rad_s) == (100.0, 1100.0)
    assert nominal.gravity_m_s2 == base.gravity_m_s2


def one_significant_digit(v: float) -> bool:
    """True when v = d x 10^k for an integer digit d in 1..9."""
    exponent = math.floor(math.log10(abs(v)))
    mantissa = abs(v) / 10.0**exponent
    return abs(mantissa - round(mantissa)) < 1e-9 and 1 <= round(mantissa) <= 9


def test_round_significant_by_hand():
    assert round_significant(0.029125) == 0.03
    assert round_significant(5.84e-6) == pytest.approx(6e-6, rel=1e-12)
    assert round_significant(-0.22) == -0.2
    assert round_significant(1100.0) == 1000.0
    assert round_significant(0.0) == 0.0
    assert round_significant(0.029125, digits=2) == 0.029
    assert round_significant(793.54, digits=3) == 794.0


def test_perturbed_two_digits():
    p = perturbed(iris_plus(), digits=2)
    assert p.inertia_kg_m2 == (0.029, 0.029, 0.055)
    assert p.thrust_coefficient == pytest.approx(5.8e-6, rel=1e-12)


def test_perturbed_rounds_the_body_drag_and_keeps_the_quads_zero():
    hexarotor = perturbed(airframe_params("hex"))
    assert hexarotor.body_drag_coefficient == 1.0  # SIH_KDV
    assert hexarotor.body_angular_drag_coefficient == 0.03  # SIH_KDW 0.025, one digit
    quad = perturbed(iris_plus())
    assert quad.body_drag_coefficient == quad.body_angular_drag_coefficient == 0.0


def test_negative_body_drag_raises(tmp_path):
    data = packaged_tables()
    data["body"]["angular_drag_coefficient_N_m_s_per_rad"] = -0.1
    with pytest.raises(ConfigError, match="body_angular_drag_coefficient must be a number >= 0"):
        QuadrotorParams.from_toml(write_toml(tmp_path, data))


def test_unknown_model_error_raises():
    with pytest.raises(ConfigError, match="model error must be one of .*got 'wind'"):
        model_error_pair("wind")


def test_nominal_model_is_the_controllers_side():
    assert MODEL_ERRORS.names() == ("none", "mass", "rotor-bias", "perturbed")
    for kind in MODEL_ERRORS.names():
        assert nominal_model(kind) == model_error_pair(kind)[1]
    assert nominal_model("mass").mass_kg == 1.5
