"""The message table (flightstack/core/messages.py): units checked by hand, the wire layout
against pymavlink's, and the table's own checks against the MAVLink XML's units.

Each message is built from a status record, packed and parsed back by pymavlink, so field
types (int16 cm/s, uint16 cm, float32) and their truncation are exercised as on the wire.
"""

from __future__ import annotations

import math
import re
import struct

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from flightstack.core import codec, messages
from flightstack.core.layout import N_LASERS, STATUS
from flightstack.core.messages import CM, MESSAGES, Layout, Message, Source
from flightstack.core.quaternion import quat_from_euler, quat_to_matrix

HOME = (47.397742, 8.545594, 488.0)
"""PX4 SITL's default home: lat deg, lon deg, alt AMSL m."""
ORIGIN = {"origin_lat_deg": HOME[0], "origin_lon_deg": HOME[1], "origin_alt_m": HOME[2]}
"""The record fields of that origin."""


def wire(name: str, **fields):
    """The message ``name`` of a record with ``fields``, packed as MAVLink 2 from 1/1 and
    parsed back by pymavlink."""
    sender = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    buf = messages.build(name, messages.record(**fields)).pack(sender)
    assert buf[0] == 0xFD  # MAVLink 2 magic
    parsed = mavlink.MAVLink(None).parse_buffer(bytearray(buf))
    assert parsed is not None and len(parsed) == 1 and parsed[0].get_type() == name
    return parsed[0]


def f32(values):
    """Values as float32 round-trips them (MAVLink float fields)."""
    return np.asarray(values, dtype=np.float32).astype(np.float64)


# ---- laser fan and rangefinder ------------------------------------------------------------

def test_obstacle_distance_in_cm_and_no_return():
    ranges = np.full(N_LASERS, 5.0)
    ranges[[0, 1, 5, 10, 11, 12, 13, 29]] = [1.234, 0.0, 4.994, 2.5, math.inf, 7.0, math.nan,
                                               0.016]
    ranges[3] = -1.0
    msg = wire("OBSTACLE_DISTANCE", t_s=2.5, ranges_m=ranges)
    assert msg.time_usec == 2_500_000
    assert msg.frame == mavlink.MAV_FRAME_BODY_FRD == 12
    assert msg.angle_offset == -90.0
    assert msg.increment_f == pytest.approx(180.0 / 29, rel=1e-7)
    assert msg.increment == 0
    assert (msg.min_distance, msg.max_distance) == (0, 500)
    assert msg.sensor_type == mavlink.MAV_DISTANCE_SENSOR_LASER
    d = list(msg.distances)
    assert len(d) == 72
    assert (d[0], d[1], d[3], d[5], d[10], d[29]) == (123, 0, 0, 499, 250, 2)
    assert d[11] == d[12] == d[13] == 501  # no return (inf, beyond, NaN): max_distance + 1
    assert d[2] == 501  # exactly the maximum range is no return too
    assert d[30:] == [65535] * 42
    decoded = codec.decode_obstacle_distance(msg)
    expected = np.full(N_LASERS, 5.0)
    expected[[0, 1, 3, 5, 10, 29]] = [1.23, 0.0, 0.0, 4.99, 2.5, 0.02]
    np.testing.assert_allclose(decoded, expected, atol=1e-12)


def test_distance_sensor_in_cm_clamped_to_its_limits():
    msg = wire("DISTANCE_SENSOR", t_s=1.5, range_down_m=1.234)
    assert msg.time_boot_ms == 1500
    assert msg.current_distance == 123  # cm
    assert (msg.min_distance, msg.max_distance) == (5, 800)
    assert msg.orientation == mavlink.MAV_SENSOR_ROTATION_PITCH_270 == 25
    assert msg.covariance == 255  # UINT8_MAX: unknown
    assert msg.type == mavlink.MAV_DISTANCE_SENSOR_LASER
    assert codec.decode_distance_sensor(msg) == pytest.approx(1.23, abs=1e-12)
    assert wire("DISTANCE_SENSOR", range_down_m=0.01).current_distance == 5
    assert wire("DISTANCE_SENSOR", range_down_m=20.0).current_distance == 800


# ---- attitude and velocity ----------------------------------------------------------------

def test_vision_speed_estimate_in_m_s():
    v = np.array([1.5, -0.25, 0.125])
    msg = wire("VISION_SPEED_ESTIMATE", t_s=3.0, v_est_ned_m_s=v)
    assert msg.usec == 3_000_000
    np.testing.assert_array_equal(codec.decode_vision_speed(msg), v)  # exact in float32
    assert math.isnan(msg.covariance[0])


def test_attitude_quaternion_has_w_at_least_zero():
    q = quat_from_euler(0.1, -0.2, 2.5)
    w = np.array([0.3, -0.4, 1.1])
    for sign in (1.0, -1.0):
        msg = wire("ATTITUDE_QUATERNION", t_s=0.75, q_est_wxyz=sign * q, gyro_frd_rad_s=w)
        assert msg.time_boot_ms == 750
        q_out, w_out = codec.decode_attitude_quaternion(msg)
        np.testing.assert_allclose(q_out, q, atol=1e-7)
        np.testing.assert_allclose(w_out, w, atol=1e-7)


def test_attitude_carries_euler_angles_and_rates():
    msg = wire("ATTITUDE", t_s=0.5, q_wxyz=quat_from_euler(0.1, -0.2, 3.0),
               w_frd_rad_s=[0.3, -0.4, 1.1])
    assert msg.time_boot_ms == 500
    np.testing.assert_allclose([msg.roll, msg.pitch, msg.yaw], [0.1, -0.2, 3.0], atol=1e-6)
    np.testing.assert_allclose([msg.rollspeed, msg.pitchspeed, msg.yawspeed], [0.3, -0.4, 1.1],
                               atol=1e-7)


def test_odometry_velocity_in_body_frd_and_back_to_ned():
    q = quat_from_euler(0.0, 0.0, math.pi / 2)  # nose east
    x = np.concatenate([[1.0, -2.0, -1.5], [0.0, 2.0, 0.5], q, [0.1, -0.2, 0.3]])
    msg = wire("ODOMETRY", t_s=4.0, mocap_state=x)
    assert msg.time_usec == 4_000_000
    assert msg.frame_id == mavlink.MAV_FRAME_LOCAL_NED
    assert msg.child_frame_id == mavlink.MAV_FRAME_BODY_FRD
    assert msg.estimator_type == mavlink.MAV_ESTIMATOR_TYPE_MOCAP
    # Flying east with the nose east: body forward 2 m/s, down 0.5 m/s.
    np.testing.assert_allclose([msg.vx, msg.vy, msg.vz], [2.0, 0.0, 0.5], atol=1e-6)
    assert math.isnan(msg.pose_covariance[0]) and math.isnan(msg.velocity_covariance[0])
    np.testing.assert_allclose(codec.decode_odometry(msg), x, atol=1e-6)


def test_odometry_round_trip_tilted():
    q = quat_from_euler(0.4, -0.3, -2.0)
    v_ned = np.array([1.2, -0.7, 0.3])
    x = np.concatenate([[3.0, 4.0, -2.0], v_ned, q, [0.5, 0.0, -0.5]])
    msg = wire("ODOMETRY", mocap_state=x)
    np.testing.assert_allclose([msg.vx, msg.vy, msg.vz], quat_to_matrix(q).T @ v_ned, atol=1e-6)
    np.testing.assert_allclose(codec.decode_odometry(msg), x, atol=1e-6)


def test_highres_imu_in_si_units():
    msg = wire("HIGHRES_IMU", t_s=0.5, specific_force_frd_m_s2=[0.1, -0.2, -9.80665],
               gyro_frd_rad_s=[0.01, 0.02, 0.03], mag_frd_gauss=[0.21, 0.016, 0.43],
               pressure_hpa=955.0, pressure_alt_m=488.0)
    np.testing.assert_allclose([msg.xacc, msg.yacc, msg.zacc], [0.1, -0.2, -9.80665], rtol=1e-7)
    np.testing.assert_allclose([msg.xgyro, msg.ygyro, msg.zgyro], [0.01, 0.02, 0.03], rtol=1e-7)
    np.testing.assert_allclose([msg.xmag, msg.ymag, msg.zmag], f32([0.21, 0.016, 0.43]))
    assert (msg.abs_pressure, msg.pressure_alt, msg.temperature) == (955.0, 488.0, 25.0)
    assert msg.fields_updated == 0x1FFF


# ---- position -----------------------------------------------------------------------------

def test_local_position_ned_in_m():
    msg = wire("LOCAL_POSITION_NED", t_s=1.0, p_ned_m=[10.5, -3.25, -1.5],
               v_ned_m_s=[1.5, 0.0, -0.25])
    assert msg.time_boot_ms == 1000
    assert [msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz] == [10.5, -3.25, -1.5, 1.5, 0.0, -0.25]


def test_global_position_int_units():
    p = np.array([100.0, -50.0, -12.345])
    msg = wire("GLOBAL_POSITION_INT", t_s=2.0, p_ned_m=p, v_ned_m_s=[1.234, -0.5, 0.256],
               q_wxyz=quat_from_euler(0.0, 0.0, math.radians(-90.0)), **ORIGIN)
    lat, lon, _ = codec.geodetic_from_ned(p, *HOME)
    assert msg.time_boot_ms == 2000
    assert (msg.lat, msg.lon) == (round(lat * 1e7), round(lon * 1e7))
    assert msg.alt == 500345  # (488 + 12.345) m -> mm
    assert msg.relative_alt == 12345  # mm above home
    assert (msg.vx, msg.vy, msg.vz) == (123, -50, 26)  # cm/s
    assert msg.hdg == 27000  # -90 deg -> 270.00 deg
    back = codec.ned_from_geodetic(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3, *HOME)
    np.testing.assert_allclose(back, p, atol=0.01)
    above_home = wire("GLOBAL_POSITION_INT", p_ned_m=p, home_ned_m=[0.0, 0.0, -2.0], **ORIGIN)
    assert above_home.relative_alt == 10345


@pytest.mark.parametrize(("yaw_deg", "cdeg"), [
    (0.0, 0), (90.0, 9000), (180.0, 18000), (-90.0, 27000), (360.0, 0), (450.0, 9000),
    (-0.001, 0), (359.994, 35999), (-0.01, 35999)])
def test_heading_wraps_to_centidegrees_below_36000(yaw_deg, cdeg):
    """-0.001 deg is 359.999, which rounds to 36000: 0."""
    wire_value = messages.convert(math.radians(yaw_deg), *messages.CDEG.params, True)
    assert wire_value == cdeg


def test_gps_raw_int_units():
    p = np.array([20.0, 10.0, -5.0])
    msg = wire("GPS_RAW_INT", t_s=1.0, p_ned_m=p, v_ned_m_s=[3.0, 4.0, 0.0], gps_fix_type=3,
               gps_satellites=10, **ORIGIN)
    assert msg.time_usec == 1_000_000
    assert (msg.fix_type, msg.satellites_visible) == (3, 10)
    assert msg.vel == 500  # |(3, 4)| = 5 m/s -> cm/s
    assert msg.cog == round(math.degrees(math.atan2(4.0, 3.0)) * 100)  # 53.13 deg
    assert msg.alt == msg.alt_ellipsoid == 493000
    slow = wire("GPS_RAW_INT", p_ned_m=p, v_ned_m_s=[0.05, 0.0, 0.0], **ORIGIN)
    assert slow.cog == 0  # no course below 0.1 m/s


def test_home_position_and_system_time():
    east = [math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)]
    home = wire("HOME_POSITION", t_s=3.0, home_q_wxyz=east, **ORIGIN)
    assert (home.latitude, home.longitude, home.altitude) == (473977420, 85455940, 488000)
    assert (home.x, home.y, home.z) == (0.0, 0.0, 0.0)
    assert np.allclose(home.q, east)  # the heading at home, facing east
    assert home.time_usec == 3_000_000
    moved = wire("HOME_POSITION", home_ned_m=[5.0, 0.0, -2.0], **ORIGIN)
    assert moved.altitude == 490000 and moved.latitude == codec.degrees_e7(
        codec.geodetic_from_ned([5.0, 0.0, -2.0], *HOME)[0])
    st = wire("SYSTEM_TIME", t_s=12.0, unix_time_s=1_700_000_000.5)
    assert st.time_unix_usec == 1_700_000_000_500_000
    assert st.time_boot_ms == 12000


# ---- status -------------------------------------------------------------------------------

def test_servo_output_raw_pwm():
    nan = float("nan")
    msg = wire("SERVO_OUTPUT_RAW", t_s=1.0, motor_outputs=[0.0, 0.5, 1.0, 1.3] + [nan] * 4)
    assert [msg.servo1_raw, msg.servo2_raw, msg.servo3_raw, msg.servo4_raw] == [
        1000, 1500, 2000, 2000]
    assert msg.servo5_raw == 0  # no fifth motor
    hexarotor = wire("SERVO_OUTPUT_RAW", motor_outputs=[0.5] * 6 + [nan] * 2)
    assert [hexarotor.servo5_raw, hexarotor.servo6_raw, hexarotor.servo7_raw] == [1500, 1500, 0]
    assert msg.time_usec == 1_000_000
    assert wire("SERVO_OUTPUT_RAW", t_s=4295.0).time_usec == 4_295_000_000 - 2**32  # uint32


def test_battery_and_sys_status_units():
    battery = {"battery_voltage_v": 12.15, "battery_current_a": 10.5,
               "battery_consumed_mah": 250.4, "battery_remaining": 0.809}
    status = wire("BATTERY_STATUS", **battery)
    assert status.voltages[0] == 12150  # mV
    assert list(status.voltages[1:]) == [65535] * 9
    assert status.current_battery == 1050  # cA
    assert status.current_consumed == 250
    assert status.battery_remaining == 80  # whole percent below
    sys_status = wire("SYS_STATUS", health=0x3C, errors_comm=70000, **battery)
    assert sys_status.voltage_battery == 12150
    assert sys_status.current_battery == 1050
    assert sys_status.battery_remaining == 80
    assert sys_status.onboard_control_sensors_health == 0x3C
    assert sys_status.errors_comm == 65535  # saturated


def test_heartbeat_and_mission_current_carry_the_records_values():
    beat = wire("HEARTBEAT", base_mode=0x9D, custom_mode=6 << 16, system_status=4,
                mav_type=mavlink.MAV_TYPE_HEXAROTOR)
    assert (beat.type, beat.autopilot) == (mavlink.MAV_TYPE_HEXAROTOR, mavlink.MAV_AUTOPILOT_PX4)
    assert (beat.base_mode, beat.custom_mode, beat.system_status) == (0x9D, 6 << 16, 4)
    current = wire("MISSION_CURRENT", mission_seq=3, mission_total=7, mission_state=3,
                   mission_mode=1)
    assert (current.seq, current.total, current.mission_state, current.mission_mode) == (
        3, 7, 3, 1)


def test_protocol_version_frames_as_mavlink_300():
    frame = messages.build("PROTOCOL_VERSION", messages.record()).frame(7, 1, 1)
    assert frame[0] == 0xFD and frame[7:10] == (300).to_bytes(3, "little")
    payload = frame[10:-2] + bytes(22 - len(frame[10:-2]))
    assert struct.unpack_from("<HHH", payload) == (200, 100, 200)


# ---- on request: the streams PX4 SITL serves (src/modules/mavlink/streams/<NAME>.hpp) -----

TARGET = {"position_target_valid": 1, "position_target_ned_m": [12.5, -4.0, -10.0],
          "position_target_v_ned_m_s": [0.25, math.nan, -0.5],
          "position_target_a_ned_m_s2": [math.nan, 0.125, 0.0],
          "position_target_yaw_rad": 1.5, "position_target_yaw_rate_rad_s": math.nan}
"""A flown position-loop setpoint: one velocity and one acceleration part and the heading
rate not set."""


def test_vfr_hud_is_px4s_of_a_multicopter_without_airspeed_sensor():
    msg = wire("VFR_HUD", p_ned_m=[0.0, 0.0, -12.3], v_ned_m_s=[3.0, -4.0, -1.5],
               q_wxyz=quat_from_euler(0.0, 0.0, math.radians(-90.4)), throttle=0.555, **ORIGIN)
    assert math.isnan(msg.airspeed)  # PX4: NaN unless an airspeed sensor gives it
    assert msg.groundspeed == 5.0 and msg.climb == 1.5
    assert msg.heading == 269  # -90.4 deg is 269.6 deg, truncated
    assert msg.throttle == 55  # 0.555 -> 55 %
    assert msg.alt == pytest.approx(500.3, abs=1e-4)
    north = wire("VFR_HUD", q_wxyz=quat_from_euler(0.0, 0.0, -1e-4))
    assert north.heading == 359 and north.throttle == 0  # just west of north; motors stopped
    assert wire("VFR_HUD", throttle=1.2).throttle == 100


def test_altitude_from_the_barometer_the_position_home_and_the_rangefinder():
    roll = math.radians(60.0)  # the rangefinder's beam 60 deg off the vertical
    fields = {"t_s": 2.5, "p_ned_m": [0.0, 0.0, -12.5], "home_ned_m": [0.0, 0.0, -2.0],
              "pressure_alt_m": 500.25, "range_down_m": 3.0, **ORIGIN}
    msg = wire("ALTITUDE", q_est_wxyz=quat_from_euler(roll, 0.0, 0.3), **fields)
    assert msg.time_usec == 2_500_000
    assert (msg.altitude_monotonic, msg.altitude_amsl) == (500.25, 500.5)
    assert (msg.altitude_local, msg.altitude_relative) == (12.5, 10.5)
    assert msg.bottom_clearance == pytest.approx(1.5) and msg.altitude_terrain == (
        pytest.approx(11.0))
    for no_return in ({"range_down_m": 8.0}, {"q_est_wxyz": quat_from_euler(math.pi, 0, 0)}):
        blind = wire("ALTITUDE", **{**fields, **no_return})
        assert math.isnan(blind.bottom_clearance) and math.isnan(blind.altitude_terrain)


def test_position_target_local_ned_marks_what_is_not_set():
    msg = wire("POSITION_TARGET_LOCAL_NED", t_s=3.0, **TARGET)
    assert msg.time_boot_ms == 3000 and msg.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED
    assert msg.type_mask == (mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE
                             | mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
                             | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
    assert (msg.x, msg.y, msg.z, msg.vx, msg.vz, msg.afy, msg.afz, msg.yaw) == (
        12.5, -4.0, -10.0, 0.25, -0.5, 0.125, 0.0, 1.5)
    assert math.isnan(msg.vy) and math.isnan(msg.afx) and math.isnan(msg.yaw_rate)
    unset = wire("POSITION_TARGET_LOCAL_NED", position_target_valid=1,
                 position_target=[math.nan] * 11)
    assert unset.type_mask == 0b1101_1111_1111  # all but FORCE_SET (512)


def test_position_target_global_int_is_the_target_in_degrees_and_amsl():
    msg = wire("POSITION_TARGET_GLOBAL_INT", t_s=3.0, **TARGET, **ORIGIN)
    lat, lon, _ = codec.geodetic_from_ned(TARGET["position_target_ned_m"], *HOME)
    assert msg.coordinate_frame == mavlink.MAV_FRAME_GLOBAL and msg.type_mask == 0
    assert (msg.lat_int, msg.lon_int) == (math.trunc(lat * 1e7), math.trunc(lon * 1e7))
    assert msg.alt == 498.0 and (msg.vx, msg.vz, msg.afy, msg.yaw) == (0.25, -0.5, 0.125, 1.5)
    assert math.isnan(msg.vy) and math.isnan(msg.yaw_rate)


def test_attitude_target_carries_the_flown_attitude_rates_and_thrust():
    q = quat_from_euler(0.1, -0.2, 0.3)
    msg = wire("ATTITUDE_TARGET", t_s=1.25, attitude_target_valid=1, attitude_target_q_wxyz=q,
               attitude_target_w_frd_rad_s=[0.5, -0.25, 0.125], attitude_target_thrust=0.52)
    assert msg.time_boot_ms == 1250 and msg.type_mask == 0
    np.testing.assert_allclose(msg.q, q, atol=1e-7)
    assert (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate) == (0.5, -0.25, 0.125)
    assert msg.thrust == pytest.approx(0.52)
    rates_only = wire("ATTITUDE_TARGET", attitude_target_q_wxyz=[math.nan] * 4)
    assert list(rates_only.q) == [0.0] * 4  # PX4's attitude setpoint never had


def test_barometer_origin_estimator_and_vibration():
    pressure = wire("SCALED_PRESSURE", t_s=0.5, pressure_hpa=955.25)
    assert (pressure.time_boot_ms, pressure.press_abs, pressure.temperature) == (500, 955.25,
                                                                                 2500)
    assert (pressure.press_diff, pressure.temperature_press_diff) == (0.0, 0)
    origin = wire("GPS_GLOBAL_ORIGIN", p_ned_m=[5.0, 5.0, -5.0], **ORIGIN)
    assert (origin.latitude, origin.longitude, origin.altitude) == (473977420, 85455940,
                                                                    488000)
    fixed = wire("ESTIMATOR_STATUS", t_s=1.0, gps_fix_type=3, range_down_m=2.0)
    assert fixed.time_usec == 1_000_000
    assert fixed.flags == (mavlink.ESTIMATOR_ATTITUDE | mavlink.ESTIMATOR_VELOCITY_HORIZ
                           | mavlink.ESTIMATOR_VELOCITY_VERT | mavlink.ESTIMATOR_POS_HORIZ_REL
                           | mavlink.ESTIMATOR_POS_HORIZ_ABS | mavlink.ESTIMATOR_POS_VERT_ABS
                           | mavlink.ESTIMATOR_POS_VERT_AGL
                           | mavlink.ESTIMATOR_PRED_POS_HORIZ_REL
                           | mavlink.ESTIMATOR_PRED_POS_HORIZ_ABS)
    assert (fixed.pos_horiz_accuracy, fixed.vel_ratio) == (0.5, 0.0)
    assert fixed.pos_vert_accuracy == pytest.approx(0.8)
    lost = wire("ESTIMATOR_STATUS", gps_fix_type=0, range_down_m=8.0)
    assert lost.flags == (mavlink.ESTIMATOR_ATTITUDE | mavlink.ESTIMATOR_VELOCITY_VERT
                          | mavlink.ESTIMATOR_POS_VERT_ABS)
    assert math.isnan(lost.pos_horiz_accuracy)
    vibration = wire("VIBRATION", t_s=2.0, specific_force_frd_m_s2=[3.0, 2.0, -30.0])
    assert vibration.time_usec == 2_000_000
    assert (vibration.vibration_x, vibration.vibration_y, vibration.vibration_z) == (0, 0, 0)
    assert (vibration.clipping_0, vibration.clipping_1, vibration.clipping_2) == (0, 0, 0)


def test_orbit_execution_status_is_the_orbit_in_degrees_and_amsl():
    msg = wire("ORBIT_EXECUTION_STATUS", t_s=4.0, orbit_active=1, orbit_radius_m=-7.5,
               orbit_centre_ned_m=[30.0, -20.0, -6.0], **ORIGIN)
    lat, lon, _ = codec.geodetic_from_ned([30.0, -20.0, -6.0], *HOME)
    assert (msg.time_usec, msg.radius, msg.frame) == (4_000_000, -7.5, mavlink.MAV_FRAME_GLOBAL)
    assert (msg.x, msg.y, msg.z) == (math.trunc(lat * 1e7), math.trunc(lon * 1e7), 494.0)


def test_the_targets_and_the_orbit_are_sent_only_while_flown():
    """SENT_WHEN: the position targets while a position-loop setpoint is flown (the global
    one only with a horizontal position), ATTITUDE_TARGET while an attitude or rate setpoint
    is, ORBIT_EXECUTION_STATUS while an orbit is; every other message always."""
    assert set(messages.SENT_WHEN) == {"POSITION_TARGET_LOCAL_NED", "POSITION_TARGET_GLOBAL_INT",
                                       "ATTITUDE_TARGET", "ORBIT_EXECUTION_STATUS"}
    names = ("HEARTBEAT", "POSITION_TARGET_LOCAL_NED", "ALTITUDE",
             "POSITION_TARGET_GLOBAL_INT", "ATTITUDE_TARGET", "ORBIT_EXECUTION_STATUS")
    idle = messages.record(**ORIGIN)
    assert messages.sendable(names, idle) == ("HEARTBEAT", "ALTITUDE")
    assert messages.unavailable("POSITION_TARGET_LOCAL_NED", idle) == (
        "no position setpoint is flown")
    assert messages.unavailable("ORBIT_EXECUTION_STATUS", idle) == "no orbit is flown"
    assert messages.unavailable("ALTITUDE", idle) == ""
    flying = messages.record(attitude_target_valid=1, orbit_active=1, **TARGET, **ORIGIN)
    assert messages.sendable(names, flying) == names
    vertical = messages.record(**{**TARGET, "position_target_ned_m": [math.nan, math.nan, -3]},
                               **ORIGIN)
    assert messages.sendable(names, vertical) == ("HEARTBEAT", "POSITION_TARGET_LOCAL_NED",
                                                  "ALTITUDE")
    assert messages.sendable(("HEARTBEAT", "ALTITUDE"), idle) == ("HEARTBEAT", "ALTITUDE")


# ---- the table's derivations and checks ---------------------------------------------------

@pytest.mark.parametrize("name", sorted(set(MESSAGES) - {"PROTOCOL_VERSION"}))
def test_the_builder_lays_out_what_pymavlink_would(name):
    """The builder's payload (pymavlink's struct, wire order) is what pymavlink's own class
    packs of the same field values; the derived offsets find each field where pymavlink's
    parser reads it."""
    rng = np.random.default_rng(len(name))
    r = messages.record(t_s=12.5, **ORIGIN)
    r[STATUS.readings] = rng.uniform(0.1, 4.0, STATUS.readings.stop)
    r[STATUS.state] = rng.uniform(-1.0, 1.0, 13)
    sender = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    ours = messages.build(name, r).pack(sender)
    layout = messages.LAYOUTS[name]
    theirs = layout.message.msg_class(**layout.values(r)).pack(sender)
    assert ours == theirs
    parsed = mavlink.MAVLink(None).parse_buffer(bytearray(ours))[0]
    payload = layout.payload(r)
    for field in layout.fields:
        code = {messages.FLOAT32: "f", messages.FLOAT64: "d", 1: "B", -1: "b", 2: "H", -2: "h",
                4: "I", -4: "i", 8: "Q", -8: "q"}[field.code]
        got = struct.unpack_from(f"<{field.length}{code}", payload, field.offset)
        want = getattr(parsed, field.name)
        want = tuple(want) if field.length > 1 else (want,)
        if field.code == 1 and isinstance(want[0], bytes | str):
            continue
        np.testing.assert_array_equal(got, want, err_msg=f"{name}.{field.name}")


def test_every_pymavlink_message_lays_out_as_its_struct():
    """The offsets derived from the field types are where pymavlink's struct format puts
    each field, for every message of the dialect."""
    classes = [c for c in vars(mavlink).values()
               if isinstance(c, type) and issubclass(c, mavlink.MAVLink_message)
               and hasattr(c, "unpacker")]
    assert len(classes) > 100
    for cls in classes:
        items = re.findall(r"(\d*)([a-zA-Z?])", cls.unpacker.format[1:])
        starts = np.cumsum([0] + [struct.calcsize(f"<{n or 1}{t}") for n, t in items])[:-1]
        fields = messages.wire_fields(cls)
        assert [f.name for f in fields] == list(cls.ordered_fieldnames)
        assert [f.offset for f in fields] == starts.tolist(), cls.msgname


def test_a_unit_the_xml_contradicts_is_refused():
    with pytest.raises(ValueError, match=r"GLOBAL_POSITION_INT.alt is in mm, its source gives cm"):
        Layout(Message("GLOBAL_POSITION_INT", alt=Source("alt_amsl_m", CM)))
    with pytest.raises(ValueError, match=r"m/s from p_ned_m in m"):
        Layout(Message("GLOBAL_POSITION_INT", vx=Source("p_ned_m", messages.CM_S, 0)))
    with pytest.raises(ValueError, match="has no field speed"):
        Message("GLOBAL_POSITION_INT", speed=Source("ground_speed_m_s", messages.CM_S))
    with pytest.raises(ValueError, match="no field 'speed_m_s'"):
        Layout(Message("GPS_RAW_INT", vel=Source("speed_m_s", messages.CM_S)))
    with pytest.raises(ValueError, match="has no element 3"):
        Layout(Message("LOCAL_POSITION_NED", x=Source("p_ned_m", element=3)))


def test_derive_writes_the_derived_fields_only():
    """From a record of random values, derive changes STATUS.step_derived and
    STATUS.vehicle_derived and nothing else, and writes every field of them."""
    rng = np.random.default_rng(4)
    r = rng.uniform(-1.0, 1.0, STATUS.size)
    before = r.copy()
    messages.derive(r, messages.DERIVE_AT)
    derived = np.zeros(STATUS.size, bool)
    derived[STATUS.step_derived] = derived[STATUS.vehicle_derived] = True
    np.testing.assert_array_equal(r[~derived], before[~derived])
    assert np.all(r[derived] != before[derived])


def test_only_messages_of_the_vehicles_status_wait_for_it():
    assert not any(map(messages.reads_vehicle, ("ATTITUDE", "LOCAL_POSITION_NED",
                                                 "OBSTACLE_DISTANCE", "ODOMETRY")))
    assert all(map(messages.reads_vehicle, ("HEARTBEAT", "GLOBAL_POSITION_INT",
                                             "SYSTEM_TIME", "MISSION_CURRENT")))


def test_convert_each_is_convert_of_every_value():
    params, integer = messages.conversion("OBSTACLE_DISTANCE", "distances")
    values = np.array([[0.0, 1.234, 4.999, 5.0], [math.nan, -0.5, 2.505, 7.0]])
    out = np.empty_like(values)
    messages.convert_each(values, params, integer, out)
    assert out.tolist() == [[messages.convert(v, *params.tolist(), integer) for v in row]
                            for row in values.tolist()]
    assert out.tolist() == [[0, 123, 500, 501], [501, 0, 250, 501]]
