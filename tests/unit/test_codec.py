"""MAVLink codec round trips: encode -> pack -> parse -> decode, units checked by hand (codec.py).

Each message goes through a real pymavlink MAVLink 2 packer and parser, so field types (int16
cm/s, uint16 cm, float32) and their truncation are exercised as on the wire.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from flightstack.core import codec
from flightstack.core.layout import N_LASERS
from flightstack.core.quaternion import quat_from_euler, quat_to_matrix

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


# ---- laser fan ----------------------------------------------------------------------------

def test_obstacle_distance_round_trip():
    ranges = np.full(N_LASERS, 5.0)
    ranges[0] = 1.234
    ranges[1] = 0.0
    ranges[5] = 4.994
    ranges[10] = 2.5
    ranges[11] = math.inf
    ranges[12] = 7.0
    ranges[29] = 0.016
    msg = wire(codec.obstacle_distance(2.5, ranges))
    assert msg.time_usec == 2_500_000
    assert msg.frame == mavlink.MAV_FRAME_BODY_FRD == 12
    assert msg.angle_offset == -90.0
    assert msg.increment_f == pytest.approx(180.0 / 29, rel=1e-7)
    assert msg.increment == 0
    assert (msg.min_distance, msg.max_distance) == (0, 500)
    assert msg.sensor_type == mavlink.MAV_DISTANCE_SENSOR_LASER
    d = list(msg.distances)
    assert len(d) == 72
    assert d[0] == 123  # 1.234 m -> 123 cm
    assert d[1] == 0
    assert d[5] == 499
    assert d[10] == 250
    assert d[11] == d[12] == 501  # no return: max_distance + 1
    assert d[2] == 501  # exactly the maximum range is no return too
    assert d[29] == 2
    assert d[30:] == [65535] * 42
    decoded = codec.decode_obstacle_distance(msg)
    assert decoded.shape == (N_LASERS,)
    expected = np.full(N_LASERS, 5.0)
    expected[[0, 1, 5, 10, 29]] = [1.23, 0.0, 4.99, 2.5, 0.02]
    np.testing.assert_allclose(decoded, expected, atol=1e-12)


def test_obstacle_distances_nan_is_no_return_and_unused_bins_are_max():
    assert codec.obstacle_distances_cm([math.nan, 3.0, -1.0, 7.0]) == [501, 300, 0, 501]
    msg = wire(codec.obstacle_distance(1.0, [math.nan, 3.0]))
    assert list(msg.distances[:2]) == [501, 300] and list(msg.distances[2:]) == [65535] * 70


def test_distance_sensor_round_trip():
    msg = wire(codec.distance_sensor(1.5, 1.234, 0.05, 8.0, variance_m2=1e-4))
    assert msg.time_boot_ms == 1500
    assert msg.current_distance == 123  # cm
    assert (msg.min_distance, msg.max_distance) == (5, 800)
    assert msg.orientation == mavlink.MAV_SENSOR_ROTATION_PITCH_270 == 25
    assert msg.covariance == 1  # 1e-4 m^2 = 1 cm^2
    assert msg.type == mavlink.MAV_DISTANCE_SENSOR_LASER
    assert codec.decode_distance_sensor(msg) == pytest.approx(1.23, abs=1e-12)


def test_distance_sensor_clamps_to_limits_and_unknown_covariance():
    below = wire(codec.distance_sensor(0.0, 0.01, 0.05, 8.0))
    above = wire(codec.distance_sensor(0.0, 20.0, 0.05, 8.0))
    assert below.current_distance == 5
    assert above.current_distance == 800
    assert below.covariance == 255  # UINT8_MAX: unknown


# ---- attitude and velocity ----------------------------------------------------------------

def test_vision_speed_estimate_round_trip():
    v = np.array([1.5, -0.25, 0.125])
    msg = wire(codec.vision_speed_estimate(3.0, v, variance_m2_s2=0.0025))
    assert msg.usec == 3_000_000
    np.testing.assert_array_equal(codec.decode_vision_speed(msg), v)  # exact in float32
    np.testing.assert_allclose(msg.covariance, f32([0.0025, 0, 0, 0, 0.0025, 0, 0, 0, 0.0025]))
    unknown = wire(codec.vision_speed_estimate(3.0, v))
    assert math.isnan(unknown.covariance[0])


def test_attitude_quaternion_round_trip():
    q = quat_from_euler(0.1, -0.2, 2.5)
    w = np.array([0.3, -0.4, 1.1])
    msg = wire(codec.attitude_quaternion(0.75, q, w))
    assert msg.time_boot_ms == 750
    q_out, w_out = codec.decode_attitude_quaternion(msg)
    np.testing.assert_allclose(q_out, q, atol=1e-7)
    np.testing.assert_allclose(w_out, w, atol=1e-7)


def test_attitude_message_carries_euler_and_rates():
    msg = wire(codec.attitude(0.5, 0.1, -0.2, 3.0, [0.3, -0.4, 1.1]))
    assert msg.time_boot_ms == 500
    np.testing.assert_allclose([msg.roll, msg.pitch, msg.yaw], [0.1, -0.2, 3.0], atol=1e-7)
    np.testing.assert_allclose([msg.rollspeed, msg.pitchspeed, msg.yawspeed], [0.3, -0.4, 1.1],
                               atol=1e-7)


def test_odometry_velocity_in_body_frd_and_back_to_ned():
    q = quat_from_euler(0.0, 0.0, math.pi / 2)  # nose east
    x = np.concatenate([[1.0, -2.0, -1.5], [0.0, 2.0, 0.5], q, [0.1, -0.2, 0.3]])
    msg = wire(codec.odometry(4.0, x, pose_variance=1e-6))
    assert msg.time_usec == 4_000_000
    assert msg.frame_id == mavlink.MAV_FRAME_LOCAL_NED
    assert msg.child_frame_id == mavlink.MAV_FRAME_BODY_FRD
    assert msg.estimator_type == mavlink.MAV_ESTIMATOR_TYPE_MOCAP
    # Flying east with the nose east: body forward 2 m/s, down 0.5 m/s.
    np.testing.assert_allclose([msg.vx, msg.vy, msg.vz], [2.0, 0.0, 0.5], atol=1e-6)
    diagonal = [msg.pose_covariance[k] for k in (0, 6, 11, 15, 18, 20)]  # upper triangle
    np.testing.assert_allclose(diagonal, 1e-6, rtol=1e-6)
    assert msg.pose_covariance[1] == 0.0
    assert math.isnan(msg.velocity_covariance[0])
    np.testing.assert_allclose(codec.decode_odometry(msg), x, atol=1e-6)


def test_odometry_round_trip_tilted():
    q = quat_from_euler(0.4, -0.3, -2.0)
    v_ned = np.array([1.2, -0.7, 0.3])
    x = np.concatenate([[3.0, 4.0, -2.0], v_ned, q, [0.5, 0.0, -0.5]])
    msg = wire(codec.odometry(0.0, x))
    v_frd = quat_to_matrix(q).T @ v_ned
    np.testing.assert_allclose([msg.vx, msg.vy, msg.vz], v_frd, atol=1e-6)
    assert math.isnan(msg.pose_covariance[0])
    np.testing.assert_allclose(codec.decode_odometry(msg), x, atol=1e-6)


def test_decode_odometry_ned_child_frame_keeps_velocity():
    msg = wire(mavlink.MAVLink_odometry_message(
        0, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_NED, 1.0, 2.0, 3.0,
        list(quat_from_euler(0.0, 0.0, 1.0)), 0.5, -0.5, 0.25, 0.0, 0.0, 0.0,
        codec.NAN_COVARIANCE, codec.NAN_COVARIANCE))
    np.testing.assert_allclose(codec.decode_odometry(msg)[3:6], [0.5, -0.5, 0.25])


# ---- position -----------------------------------------------------------------------------

def test_local_position_ned_round_trip():
    msg = wire(codec.local_position_ned(1.0, [10.5, -3.25, -1.5], [1.5, 0.0, -0.25]))
    assert msg.time_boot_ms == 1000
    assert [msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz] == [10.5, -3.25, -1.5, 1.5, 0.0, -0.25]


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


def test_global_position_int_units():
    p = np.array([100.0, -50.0, -12.345])
    v = np.array([1.234, -0.5, 0.256])
    msg = wire(codec.global_position_int(2.0, p, v, math.radians(-90.0), HOME))
    lat, lon, _ = codec.geodetic_from_ned(p, *HOME)
    assert msg.time_boot_ms == 2000
    assert msg.lat == round(lat * 1e7)
    assert msg.lon == round(lon * 1e7)
    assert msg.alt == 500345  # (488 + 12.345) m -> mm
    assert msg.relative_alt == 12345  # mm above home
    assert (msg.vx, msg.vy, msg.vz) == (123, -50, 26)  # cm/s
    assert msg.hdg == 27000  # -90 deg -> 270.00 deg
    back = codec.ned_from_geodetic(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3, *HOME)
    np.testing.assert_allclose(back, p, atol=0.01)


def test_gps_raw_int_units():
    p = np.array([20.0, 10.0, -5.0])
    msg = wire(codec.gps_raw_int(1.0, p, [3.0, 4.0, 0.0], HOME))
    assert msg.time_usec == 1_000_000
    assert msg.fix_type == 3
    assert msg.vel == 500  # |(3, 4)| = 5 m/s -> cm/s
    assert msg.cog == round(math.degrees(math.atan2(4.0, 3.0)) * 100)  # 53.13 deg
    assert msg.alt == 493000
    slow = wire(codec.gps_raw_int(1.0, p, [0.05, 0.0, 0.0], HOME))
    assert slow.cog == 0


def test_heading_cdeg_wraps():
    assert codec.heading_cdeg(0.0) == 0
    assert codec.heading_cdeg(math.pi / 2) == 9000
    assert codec.heading_cdeg(math.pi) == 18000
    assert codec.heading_cdeg(-math.pi / 2) == 27000
    assert codec.heading_cdeg(2 * math.pi) == 0
    assert codec.heading_cdeg(5 * math.pi / 2) == 9000
    assert codec.heading_cdeg(math.radians(-0.001)) == 0  # 359.999 deg rounds to 36000 -> 0
    assert codec.heading_cdeg(math.radians(359.994)) == 35999
    assert codec.heading_cdeg(math.radians(-0.01)) == 35999


def test_degrees_e7():
    assert codec.degrees_e7(47.3977421) == 473977421
    assert codec.degrees_e7(-122.0) == -1220000000


# ---- other telemetry ----------------------------------------------------------------------

def test_servo_output_raw_pwm():
    msg = wire(codec.servo_output_raw(1.0, [0.0, 0.5, 1.0, 1.3]))
    assert [msg.servo1_raw, msg.servo2_raw, msg.servo3_raw, msg.servo4_raw] == [
        1000, 1500, 2000, 2000]
    assert msg.servo5_raw == 0
    assert msg.time_usec == 1_000_000


def test_highres_imu_round_trip():
    msg = wire(codec.highres_imu(0.5, [0.1, -0.2, -9.80665], [0.01, 0.02, 0.03],
                                 [0.21, 0.016, 0.43], 955.0, 488.0, 15.0))
    np.testing.assert_allclose([msg.xacc, msg.yacc, msg.zacc], [0.1, -0.2, -9.80665], rtol=1e-7)
    np.testing.assert_allclose([msg.xgyro, msg.ygyro, msg.zgyro], [0.01, 0.02, 0.03], rtol=1e-7)
    assert msg.abs_pressure == pytest.approx(955.0)
    assert msg.pressure_alt == pytest.approx(488.0)


def test_battery_and_sys_status_units():
    battery = wire(codec.battery_status(12.15, 10.5, 250.4, 80))
    assert battery.voltages[0] == 12150  # mV
    assert battery.voltages[1] == 65535
    assert battery.current_battery == 1050  # cA
    assert battery.current_consumed == 250
    assert battery.battery_remaining == 80
    status = wire(codec.sys_status(1, 1, 1, 12.15, 10.5, 80, drop_rate_pct=1.5))
    assert status.voltage_battery == 12150
    assert status.current_battery == 1050
    assert status.drop_rate_comm == 150  # 0.01 %


def test_home_position_and_system_time():
    home = wire(codec.home_position(HOME))
    assert (home.latitude, home.longitude, home.altitude) == (473977420, 85455940, 488000)
    assert (home.x, home.y, home.z) == (0.0, 0.0, 0.0)
    st = wire(codec.system_time(1_700_000_000.5, 12.0))
    assert st.time_unix_usec == 1_700_000_000_500_000
    assert st.time_boot_ms == 12000


def test_reset_command_decodes_degrees_and_unset_velocity():
    p, yaw, v = codec.decode_reset_command([1.0, -2.0, -1.5, 90.0, float("nan"), 2.0,
                                            float("nan")])
    assert list(p) == [1.0, -2.0, -1.5] and abs(yaw - math.pi / 2) < 1e-12
    assert list(v) == [0.0, 2.0, 0.0]
    with pytest.raises(ValueError, match="finite"):
        codec.decode_reset_command([float("nan"), 0, 0, 0, 0, 0, 0])
    with pytest.raises(ValueError, match="20 m/s"):
        codec.decode_reset_command([0, 0, -1, 0, 50.0, 0, 0])


@pytest.mark.parametrize("encoded", [
    codec.odometry(4.0, np.r_[1.0, -2.0, -1.5, 0.5, 0.25, -0.1, 0.9, 0.1, -0.2, 0.3, 0.1, 0.2,
                               0.3] / np.r_[np.ones(6), np.full(4, 1.0), np.ones(3)]),
    codec.odometry(4.0, np.r_[1.0, -2.0, -1.5, 0.5, 0.25, -0.1, 1.0, 0.0, 0.0, 0.0, 0.1, 0.2,
                               0.3], pose_variance=0.01),
    codec.obstacle_distance(2.5, np.linspace(0.2, 6.0, 30)),
    codec.highres_imu(0.5, [0.1, -0.2, -9.8], [0.01, 0.02, 0.03], [0.2, 0.0, 0.4], 950.0,
                      490.0, 25.0),
    codec.attitude_quaternion(0.75, [0.9, 0.1, -0.2, 0.3], [0.1, 0.2, 0.3]),
    codec.vision_speed_estimate(3.0, [1.0, 0.0, -0.5]),
    codec.distance_sensor(1.5, 1.234, 0.05, 8.0),
    codec.attitude(0.5, 0.1, -0.2, 3.0, np.array([0.3, -0.4, 1.1])),
    codec.local_position_ned(1.0, np.array([10.5, -3.25, -1.5]), np.array([1.5, 0.0, -0.25])),
    codec.global_position_int(2.0, np.array([3.0, -4.0, -1.5]), np.array([1.0, -0.5, 0.1]),
                              0.3, HOME),
    codec.gps_raw_int(2.0, np.array([3.0, -4.0, -1.5]), np.array([1.0, -0.5, 0.1]), HOME),
    codec.servo_output_raw(0.5, np.array([0.1, 0.5, 0.55, 1.2])),
    codec.sys_status(0x3F, 0x3E, 0x3C, 12.15, 10.5, 80, errors_comm=3, drop_rate_pct=1.5),
])
def test_fast_encoders_lay_out_what_pymavlink_would(encoded):
    """Decode the fast frame, rebuild the message with pymavlink, compare the bytes."""
    sender = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    fast = encoded.pack(sender)
    parsed = mavlink.MAVLink(None).parse_buffer(bytearray(fast))[0]
    fields = [getattr(parsed, name) for name in parsed.fieldnames]
    rebuilt = type(parsed)(*fields)
    assert rebuilt.pack(sender) == fast
    assert parsed.get_type() == encoded.get_type()


def test_reset_command_round_trip():
    params = codec.reset_command([1.0, -2.0, -1.5], math.radians(30.0), [0.5, 0.0, -0.1])
    p, yaw, v = codec.decode_reset_command(params)
    assert list(p) == [1.0, -2.0, -1.5] and math.isclose(params[3], 30.0)
    assert math.isclose(yaw, math.radians(30.0)) and list(v) == [0.5, 0.0, -0.1]


def test_split_frames_walks_a_datagram_and_drops_garbage_and_a_torn_tail():
    from flightstack.core import wire

    sender = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    frames = [codec.odometry(0.0, np.r_[np.zeros(6), 1.0, np.zeros(6)]).pack(sender),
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
