"""The battery: one current a step, integrated into the charge used and reported as it is."""

import numpy as np
import pytest

from flightstack.core import codec, messages, modes
from flightstack.core.codec import mavlink
from flightstack.core.layout import STATUS
from flightstack.mavlink.inbox import MotorCommand
from flightstack.sim.battery import CAPACITY_MAH, Battery


def test_the_current_of_a_step_is_what_its_charge_integrates():
    battery = Battery()
    assert battery.current_a == pytest.approx(0.4) and battery.remaining == 1.0
    for _ in range(20):  # one second at a mean output of 0.7: 12 A
        battery.draw([0.6, 0.8, 0.7, 0.7], True, 0.05)
    assert battery.current_a == pytest.approx(12.0)
    assert battery.consumed_mah == pytest.approx(12.0 / 3.6)  # 12 A for 1 s
    assert battery.remaining == pytest.approx(1.0 - 12.0 / 3.6 / CAPACITY_MAH)
    assert battery.voltage_v == pytest.approx(11.1 + 1.5 * battery.remaining)
    battery.draw([0.7] * 4, False, 3600.0)  # disarmed: the electronics' 0.4 A
    assert battery.current_a == pytest.approx(0.4)
    battery.consumed_mah = 2 * CAPACITY_MAH
    assert (battery.remaining, battery.voltage_v) == (0.0, pytest.approx(11.1))


def test_sys_status_reports_the_current_the_vehicle_integrates():
    from flightstack.core.params import iris_plus
    from flightstack.server import SitlConfig, SitlServer

    hover = tuple(codec.command_from_rotor_speed(np.full(4, iris_plus().hover_speed_rad_s))
                  .tolist())
    config = SitlConfig(lockstep=True, log_dir=None, gcs_local_port=0, gcs_remote_port=0,
                        api_local_port=0, api_remote_port=0)  # ports the OS picks; nothing sent
    with SitlServer(config) as server:
        assert server.reset_episode([0.0, 0.0, -1.5], 0.0) == ""
        server.inbox.put(MotorCommand(hover, codec.time_usec(server.t_s), "api"))
        server.drain()
        assert server.command(mavlink.MAV_CMD_DO_SET_MODE, modes.MODE_FLAG_CUSTOM,
                              modes.MAIN_OFFBOARD).reason == ""
        assert server.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).reason == ""
        consumed = 0.0
        for _ in range(40):
            server.inbox.put(MotorCommand(hover, codec.time_usec(server.t_s), "api"))
            server.tick()
            record = server.status_record()
            current = float(record[STATUS.battery_current_a])
            consumed += current * 0.05 / 3.6
            sent = messages.LAYOUTS["SYS_STATUS"].values(record)
            assert sent["current_battery"] == round(current * 100)
        assert 5.0 < current < 15.0
        assert server.battery.consumed_mah == pytest.approx(consumed, rel=1e-12)
        assert messages.LAYOUTS["BATTERY_STATUS"].values(record)["current_consumed"] == round(
            consumed)
