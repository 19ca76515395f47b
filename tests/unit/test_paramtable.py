"""The PARAM table (flightstack/autopilot/paramtable.py): PX4 bytewise INT32 on the wire,
refusals."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from flightstack.autopilot.paramtable import ParameterTable, param_specs
from flightstack.core.codec import PARAM_INT32_MAX, PARAM_TYPE_INT32, PARAM_TYPE_REAL32


@pytest.fixture
def table():
    """System 3, seed 42."""
    return ParameterTable(param_specs(system_id=3, seed=42))


def test_defaults_and_lookup(table):
    assert table["COM_OF_LOSS_T"] == 1.0
    assert table["MAV_SYS_ID"] == 3.0
    assert table["SIM_SEED"] == 42.0
    names = [spec.name for spec in table.specs]
    assert names == sorted(names), "PX4's index order: by name"
    assert table.index("COM_OF_LOSS_T") == names.index("COM_OF_LOSS_T")
    assert table.index("NO_SUCH_PARAM") == -1
    assert table.spec(table.index("SIM_SEED")).name == "SIM_SEED"
    assert len(table) == len(param_specs(3, 42))
    assert all(len(spec.name) <= 16 for spec in table.specs)  # PARAM param_id is char[16]
    assert len({spec.name for spec in table.specs}) == len(table)


def test_int32_bytewise_encoding_px4_style():
    table = ParameterTable(param_specs(system_id=1, seed=0))
    value, kind = table.wire_value("MAV_SYS_ID")
    assert kind == PARAM_TYPE_INT32 == 6
    # The bytes of int32 1 read as float32: the smallest denormal, 2^-149 = 1.4e-45.
    assert value == pytest.approx(1.401298464324817e-45, rel=1e-12)
    assert value == 2.0**-149
    assert np.float32(value) != 0.0
    assert struct.pack("<f", value) == struct.pack("<i", 1)
    assert table.from_wire("MAV_SYS_ID", value, PARAM_TYPE_INT32) == 1.0


def test_int32_round_trip_large_value(table):
    assert table.set("SIM_SEED", 123456789) == ""
    value, kind = table.wire_value("SIM_SEED")
    assert kind == PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", value))[0] == 123456789
    assert table.from_wire("SIM_SEED", value, PARAM_TYPE_INT32) == 123456789.0


def test_real32_is_sent_as_is(table):
    assert table.wire_value("MIS_TAKEOFF_ALT") == (2.5, PARAM_TYPE_REAL32)
    assert table.from_wire("MIS_TAKEOFF_ALT", 3.0, PARAM_TYPE_REAL32) == 3.0
    # A REAL32 parameter is never reinterpreted, even if the client says INT32.
    assert table.from_wire("MIS_TAKEOFF_ALT", 3.0, PARAM_TYPE_INT32) == 3.0


def test_set_and_get(table):
    assert table.set("COM_OF_LOSS_T", 2.5) == ""
    assert table["COM_OF_LOSS_T"] == 2.5
    assert table.set("SIM_SEED", 7.0) == ""
    assert table["SIM_SEED"] == 7.0
    assert table.set("COM_OF_LOSS_T", 0.0) == ""  # bounds are inclusive
    assert table.set("COM_OF_LOSS_T", 60.0) == ""


def test_range_refusal_names_the_range(table):
    assert table.set("MIS_TAKEOFF_ALT", 10.0) == ""  # PX4's range: at least 0 m
    reason = table.set("MIS_TAKEOFF_ALT", -1.0)
    assert reason == "MIS_TAKEOFF_ALT must be >= 0, got -1"
    assert table["MIS_TAKEOFF_ALT"] == 10.0  # unchanged
    assert "must be in [0, 60]" in table.set("COM_OF_LOSS_T", -0.1)


def test_non_finite_refused(table):
    assert table.set("COM_OF_LOSS_T", math.nan) == "COM_OF_LOSS_T: value is not finite"
    assert table.set("COM_OF_LOSS_T", math.inf) == "COM_OF_LOSS_T: value is not finite"
    assert table.set("SIM_SEED", math.nan) == "SIM_SEED: value is not finite"
    assert table["COM_OF_LOSS_T"] == 1.0


def test_read_only_refused(table):
    assert table.set("MAV_SYS_ID", 5) == "MAV_SYS_ID is read-only"
    assert table["MAV_SYS_ID"] == 3.0


def test_integer_refuses_fraction(table):
    assert table.set("SIM_SEED", 1.5) == "SIM_SEED takes an integer"
    assert table["SIM_SEED"] == 42.0


def test_unknown_refused(table):
    assert table.set("NO_SUCH_PARAM", 1.0) == "unknown parameter NO_SUCH_PARAM"


def test_int32_denormal_survives_the_mavlink_wire(table):
    # PARAM_VALUE's param_value is a float32 field: the denormal must not be flushed to 0.
    value, kind = table.wire_value("MAV_SYS_ID")
    msg = mavlink.MAVLink_param_value_message(b"MAV_SYS_ID", value, kind, len(table), 6)
    buf = msg.pack(mavlink.MAVLink(None, srcSystem=3, srcComponent=1))
    parsed = mavlink.MAVLink(None).parse_buffer(bytearray(buf))[0]
    assert parsed.param_id == "MAV_SYS_ID"
    assert parsed.param_type == PARAM_TYPE_INT32
    assert table.from_wire("MAV_SYS_ID", parsed.param_value, parsed.param_type) == 3.0
    set_msg = mavlink.MAVLink_param_set_message(
        3, 1, b"SIM_SEED", struct.unpack("<f", struct.pack("<i", 99))[0], PARAM_TYPE_INT32)
    buf = set_msg.pack(mavlink.MAVLink(None, srcSystem=255, srcComponent=190))
    parsed = mavlink.MAVLink(None).parse_buffer(bytearray(buf))[0]
    assert table.from_wire("SIM_SEED", parsed.param_value, parsed.param_type) == 99.0


def test_sim_seed_stops_where_int32_bytes_would_be_a_float_nan():
    table = ParameterTable(param_specs(1, 0))
    assert table.set("SIM_SEED", PARAM_INT32_MAX) == ""
    value, kind = table.wire_value("SIM_SEED")
    assert table.from_wire("SIM_SEED", float(np.float32(value)), kind) == PARAM_INT32_MAX
    assert "must be in" in table.set("SIM_SEED", PARAM_INT32_MAX + 1)


def test_px4s_parameters_with_px4s_types_defaults_and_ranges(table):
    """The table holds PX4's parameters of the emulated modules (data/px4_parameters.csv):
    the names PX4's own MAVSDK tests set, with PX4's types and defaults; those the vehicle acts
    on are marked, the others are accepted, stored and described as ignored."""
    for name, integer, default in (("EKF2_HGT_REF", True, 1.0), ("COM_RCL_EXCEPT", True, 0.0),
                                   ("RTL_TYPE", True, 0.0), ("MPC_XY_P", False, 0.95),
                                   ("PWM_MAIN_FUNC5", True, 0.0), ("SIM_GPS_USED", True, 10.0),
                                   ("NAV_ACC_RAD", False, 10.0), ("SYS_FAILURE_EN", True, 0.0)):
        spec = table.spec(table.index(name))
        assert (spec.integer, spec.default) == (integer, default), spec
    assert len(table) > 600
    ignored = table.spec(table.index("EKF2_HGT_REF"))
    assert not ignored.used and "accepted and ignored" in ignored.description
    assert table.set("EKF2_HGT_REF", 0) == "" and table["EKF2_HGT_REF"] == 0.0
    used = table.spec(table.index("MIS_TAKEOFF_ALT"))
    assert used.used and used.description == "takeoff altitude, m"
    assert "must be in" in table.set("MPC_MAN_TILT_MAX", 80.0)  # PX4's range: 1..70 deg


def test_airframe_defaults_are_px4s_airframe_parameters():
    """SYS_AUTOSTART, MAV_TYPE, CA_ROTOR_* and PWM_MAIN_FUNCn as PX4's airframe files set them,
    from the airframe's own geometry (the hexarotor's rotor 2: 90 degrees, clockwise)."""
    from flightstack.autopilot.paramtable import airframe_defaults
    from flightstack.core.params import airframe_params

    quad = ParameterTable(param_specs(1, 0))
    assert (quad["SYS_AUTOSTART"], quad["MAV_TYPE"], quad["CA_ROTOR_COUNT"]) == (10015, 2, 4)
    assert (quad["CA_ROTOR0_PX"], quad["CA_ROTOR0_PY"]) == (0.13, 0.22)
    assert [quad[f"PWM_MAIN_FUNC{n}"] for n in range(1, 6)] == [101, 102, 103, 104, 0]
    hexarotor = ParameterTable(param_specs(1, 0, airframe_defaults("hex", airframe_params("hex"))))
    assert (hexarotor["SYS_AUTOSTART"], hexarotor["MAV_TYPE"]) == (10044, 13)
    assert hexarotor["CA_ROTOR_COUNT"] == 6
    assert (hexarotor["CA_ROTOR1_PX"], hexarotor["CA_ROTOR1_PY"]) == (0.0, 0.2)
    assert (hexarotor["CA_ROTOR0_KM"], hexarotor["CA_ROTOR1_KM"]) == (0.02, -0.02)
    assert hexarotor["CA_ROTOR5_CT"] == pytest.approx(5.0, rel=1e-4)  # SIH_T_MAX
    assert [hexarotor[f"PWM_MAIN_FUNC{n}"] for n in range(1, 8)] == [101, 102, 103, 104, 105,
                                                                     106, 0]


def test_the_link_loss_timeouts_scale_with_the_speed_as_px4_sitls_rcs():
    """PX4 SITL's rcS sets COM_DL_LOSS_T, COM_RC_LOSS_T and COM_OF_LOSS_T to the real-time
    factor times 10, 0.5 and 0.5 s; at 1x PX4's defaults stand; a --param still wins."""
    from flightstack.server import SitlConfig, SitlServer

    at_1x = SitlServer(SitlConfig(log_dir=None)).params
    assert (at_1x["COM_DL_LOSS_T"], at_1x["COM_RC_LOSS_T"], at_1x["COM_OF_LOSS_T"]) == (
        10, 0.5, 1.0)
    at_4x = SitlServer(SitlConfig(log_dir=None, speed=4.0)).params
    assert (at_4x["COM_DL_LOSS_T"], at_4x["COM_RC_LOSS_T"], at_4x["COM_OF_LOSS_T"]) == (
        40, 2.0, 2.0)
    chosen = SitlServer(SitlConfig(log_dir=None, speed=4.0,
                                   params=(("COM_RC_LOSS_T", 0.7),))).params
    assert chosen["COM_RC_LOSS_T"] == 0.7
    fastest = SitlServer(SitlConfig(log_dir=None, speed=100.0)).params
    assert (fastest["COM_DL_LOSS_T"], fastest["COM_RC_LOSS_T"]) == (300, 35.0)  # their maxima
