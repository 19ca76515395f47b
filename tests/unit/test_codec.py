"""MAVLink codec round trips: encode -> pack -> parse -> decode, units checked by hand (codec.py;
the vehicle's messages in tests/unit/test_messages.py).

Each message goes through a real pymavlink MAVLink 2 packer and parser, so field types (int16
cm/s, uint16 cm, float32) and their truncation are exercised as on the wire.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from flightstack.core import codec, messages
from flightstack.core.quaternion import quat_from_euler

HOME = (47.397742, 8.545594, 488.0)
"""PX4 SITL's default home: lat deg, lon deg, alt AMSL m."""


def wire(msg):
    """Pack ``msg`` as MAVLink 2 from system 1, component 1 and parse it back."""
    sender = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    buf = msg.pack(sender)
    assert buf[0] == 0xFD  # MAVLink 2 magic
    receiver = mavlink.MAVLink(None)
    parsed = receiver.parse_buffer(bytearray(buf))
    assert parsed is not None and len(parsed) == 1
    out = parsed[0]
    assert out.get_type() == msg.get_type()
    return out


def f32(values):
    """Values as float32 round-trips them (MAVLink float fields)."""
    return np.asarray(values, dtype=np.float32).astype(np.float64)


# ---- time ---------------------------------------------------------------------------------

def test_time_conversions():
    assert codec.time_usec(1.2345678) == 1234568
    assert codec.time_boot_ms(1.2345678) == 1235
    assert codec.time_usec(0.05) == 50000
    assert codec.time_usec(1234.05) == 1234050000  # no float drift at large t
    assert codec.seconds_from_usec(1234568) == pytest.approx(1.234568, abs=1e-15)
    for t in (0.0, 0.05, 7.5, 3600.0 + 0.15):
        assert codec.seconds_from_usec(codec.time_usec(t)) == pytest.approx(t, abs=5e-7)


# ---- motor commands -----------------------------------------------------------------------

def test_actuator_control_target_round_trip():
    w = np.array([100.0, 600.0, 793.5, 1100.0])
    msg = wire(codec.actuator_control_target(123456789, w, target_system=3))
    assert msg.time_usec == 123456789
    assert msg.group_mlx == 0
    assert (msg.target_system, msg.target_component) == (3, 1)
    c = codec.decode_actuator_controls(msg)
    np.testing.assert_allclose(c, [0.0, 0.5, 0.6935, 1.0], atol=1e-7)  # c = (w - 100) / 1000
    np.testing.assert_array_equal(msg.controls[4:], 0.0)
    np.testing.assert_allclose(codec.rotor_speed_from_command(c), w, atol=1e-4)


def test_rotor_speed_command_mapping_and_clamping():
    np.testing.assert_allclose(codec.rotor_speed_from_command([0.0, 0.25, 0.5, 1.0]),
                               [100.0, 350.0, 600.0, 1100.0], rtol=1e-15)
    np.testing.assert_allclose(codec.rotor_speed_from_command([-0.5, 1.7, -1e9, 1e9]),
                               [100.0, 1100.0, 100.0, 1100.0], rtol=1e-15)
    np.testing.assert_allclose(codec.command_from_rotor_speed([100.0, 1100.0, 50.0]),
                               [0.0, 1.0, -0.05], rtol=1e-15)  # unclamped on the way out


def test_decode_actuator_controls_keeps_out_of_range_raw():
    msg = wire(mavlink.MAVLink_set_actuator_control_target_message(
        0, 0, 1, 1, [1.5, -0.25, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0]))
    np.testing.assert_array_equal(codec.decode_actuator_controls(msg), [1.5, -0.25, 0.0, 1.0])


# ---- decoders -----------------------------------------------------------------------------

def test_decode_odometry_ned_child_frame_keeps_velocity():
    msg = wire(mavlink.MAVLink_odometry_message(
        0, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_NED, 1.0, 2.0, 3.0,
        list(quat_from_euler(0.0, 0.0, 1.0)), 0.5, -0.5, 0.25, 0.0, 0.0, 0.0,
        codec.NAN_COVARIANCE, codec.NAN_COVARIANCE))
    np.testing.assert_allclose(codec.decode_odometry(msg)[3:6], [0.5, -0.5, 0.25])


# ---- position -----------------------------------------------------------------------------

@pytest.mark.parametrize("p_ned", [(0.0, 0.0, 0.0), (300.0, -250.0, -40.0),
                                   (-400.0, 500.0, 2.0), (12.34, 56.78, -9.1)])
def test_geodetic_round_trip(p_ned):
    lat, lon, alt = codec.geodetic_from_ned(p_ned, *HOME)
    np.testing.assert_allclose(codec.ned_from_geodetic(lat, lon, alt, *HOME), p_ned, atol=1e-6)
    # Through the 1e-7 deg integer fields: 1e-7 deg of latitude is 1.1 cm.
    lat_i, lon_i = codec.degrees_e7(lat), codec.degrees_e7(lon)
    back = codec.ned_from_geodetic(lat_i * 1e-7, lon_i * 1e-7, alt, *HOME)
    np.testing.assert_allclose(back, p_ned, atol=0.01)


def test_geodetic_scale_by_hand():
    # 1 km north = 1000 / 6378137 rad; 1 km east is longer in degrees by 1 / cos(lat).
    lat, lon, alt = codec.geodetic_from_ned([1000.0, 1000.0, -30.0], *HOME)
    assert lat - HOME[0] == pytest.approx(math.degrees(1000.0 / 6378137.0), rel=1e-12)
    assert lon - HOME[1] == pytest.approx(
        math.degrees(1000.0 / 6378137.0) / math.cos(math.radians(HOME[0])), rel=1e-12)
    assert alt == pytest.approx(518.0, abs=1e-12)  # 30 m up from 488 m AMSL


def test_degrees_e7():
    assert codec.degrees_e7(47.3977421) == 473977421
    assert codec.degrees_e7(-122.0) == -1220000000


# ---- commands and framing -----------------------------------------------------------------

def test_reset_command_decodes_degrees_and_unset_velocity():
    p, yaw, v = codec.decode_reset_command([1.0, -2.0, -1.5, 90.0, float("nan"), 2.0,
                                            float("nan")])
    assert list(p) == [1.0, -2.0, -1.5] and abs(yaw - math.pi / 2) < 1e-12
    assert list(v) == [0.0, 2.0, 0.0]
    with pytest.raises(ValueError, match="finite"):
        codec.decode_reset_command([float("nan"), 0, 0, 0, 0, 0, 0])
    with pytest.raises(ValueError, match="20 m/s"):
        codec.decode_reset_command([0, 0, -1, 0, 50.0, 0, 0])


def test_reset_command_round_trip():
    params = codec.reset_command([1.0, -2.0, -1.5], math.radians(30.0), [0.5, 0.0, -0.1])
    p, yaw, v = codec.decode_reset_command(params)
    assert list(p) == [1.0, -2.0, -1.5] and math.isclose(params[3], 30.0)
    assert math.isclose(yaw, math.radians(30.0)) and list(v) == [0.5, 0.0, -0.1]


def test_split_frames_walks_a_datagram_and_drops_garbage_and_a_torn_tail():
    from flightstack.core import wire

    sender = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    frames = [messages.build("ODOMETRY", messages.record()).pack(sender),
              mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 0, 3).pack(sender)]
    assert wire.split_frames(b"".join(frames)) == frames
    assert wire.split_frames(b"".join(frames) + frames[0][:5]) == frames
    assert wire.split_frames(b"junk" + frames[0] + b"\x00\x01" + frames[1]) == frames
    kinds = []
    data, i = b"ab" + frames[1] + frames[0][:7], 0
    while i < len(data):
        kind, _, i, _ = wire.scan(data, i)
        kinds.append(kind)
    assert kinds == [wire.GARBAGE, wire.FRAME, wire.TORN]


def test_statustext_chunks_are_assembled_into_one_text():
    from flightstack.core.codec import STATUSTEXT_CHUNK, StatusTextAssembler

    texts = StatusTextAssembler()
    assert texts.add(0, b"CRASH: short\x00\x00") == "CRASH: short"
    long_text = "x" * STATUSTEXT_CHUNK + "tail"
    assert texts.add(7, long_text[:STATUSTEXT_CHUNK].encode()) is None
    assert texts.add(7, long_text[STATUSTEXT_CHUNK:]) == long_text
    assert texts.add(7, "next") == "next"  # the id is free again


def test_command_int_coordinates_in_degrees_and_int32_max_unset():
    msg = wire(mavlink.MAVLink_command_int_message(
        1, 1, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_DO_REPOSITION, 0, 0, -1.0, 1.0, 0.0,
        math.nan, 473977421, codec.INT32_UNSET, 512.5))
    params = codec.decode_command_int(msg)
    assert params[:4] == [-1.0, 1.0, 0.0, pytest.approx(math.nan, nan_ok=True)]
    assert params[4] == pytest.approx(47.3977421, abs=1e-12) and math.isnan(params[5])
    assert params[6] == 512.5


def test_mission_item_coordinates_round_trip_both_frames():
    assert codec.mission_xy_int(47.3977421, -122.0, True) == (473977421, -1220000000)
    assert codec.mission_xy_int(12.34567, math.nan, False) == (123457, 0)  # m * 1e4; unset 0
    lat, lon = codec.mission_xy_float(473977421, -1220000000, True)
    assert (lat, lon) == (pytest.approx(47.3977421), pytest.approx(-122.0))
    assert codec.mission_xy_float(123457, -5, False) == (pytest.approx(12.3457),
                                                         pytest.approx(-0.0005))


def test_command_params_and_sticks_in_si():
    assert codec.yaw_param_rad(90.0) == pytest.approx(math.pi / 2)
    assert math.isnan(codec.yaw_param_rad(math.nan))
    assert codec.fraction_from_percent(35.0) == pytest.approx(0.35)
    sticks = wire(mavlink.MAVLink_manual_control_message(1, 500, -1000, 250, 1200, 0))
    assert codec.decode_manual_control(sticks) == (0.5, -1.0, 0.25, 1.2)  # not clamped here
    assert codec.time_nsec(1.25) == 1_250_000_000
    assert codec.usec_from_boot_ms(1500) == 1_500_000
    assert codec.tlog_record(b"\xfd", 1.5) == (1_500_000).to_bytes(8, "big") + b"\xfd"
    assert codec.motor_outputs([100.0, 600.0, 1100.0, 50.0, 2000.0]) == [0.0, 0.5, 1.0, 0.0, 1.0]


def test_virtual_rc_follows_px4s_receiver():
    """PX4's mavlink_receiver.cpp: x, y, r as 1500 + v / 2 (C's division truncates toward
    zero), z as z / 0.9 + 800 within 1000..2000."""
    assert codec.virtual_rc_us(0.3, -0.201, 0.7, 0.1) == (1650, 1400, 1550, 1577)
    assert codec.virtual_rc_us(-1.0, 1.0, 0.0, -0.001) == (1000, 2000, 1500, 1000)
    assert codec.virtual_rc_us(0.0, 0.0, 1.0, 0.0)[3] == 1911
    assert codec.virtual_rc_us(0.0, 0.0, 0.1, 0.0)[3] == 1000


def test_milliseconds_and_millimetres_convert_by_a_thousand():
    assert codec.seconds_from_ms(1250.0) == 1.25
    assert codec.seconds_from_ms(codec.time_boot_ms(3.7)) == pytest.approx(3.7, abs=5e-4)
    assert codec.mm_from_m(-0.006) == pytest.approx(-6.0)
