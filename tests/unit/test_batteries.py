"""The batteries other components report (flightstack/autopilot/batteries.py) and their
BATTERY_STATUS both ways (flightstack/core/codec.py), as PX4's receiver and stream keep them."""

import math

from flightstack.autopilot.batteries import MAX_INSTANCES, TIMEOUT_S, ReportedBatteries
from flightstack.core import codec
from flightstack.core.codec import mavlink

SYSTEM = 1
BATTERY = mavlink.MAV_COMP_ID_BATTERY
OK, UNHEALTHY = mavlink.MAV_BATTERY_CHARGE_STATE_OK, mavlink.MAV_BATTERY_CHARGE_STATE_UNHEALTHY


def received(battery_id: int, *, temperature: int = 2600, system: int = SYSTEM,
             component: int = BATTERY, function: int = mavlink.MAV_BATTERY_FUNCTION_ALL,
             voltages=(4000,) * 4, current: int = 150, remaining: int = 80,
             consumed: int = 1200) -> codec.BatteryReport:
    """A BATTERY_STATUS as it arrives from (system, component), decoded."""
    msg = mavlink.MAVLink_battery_status_message(
        battery_id, function, mavlink.MAV_BATTERY_TYPE_LIPO, temperature,
        list(voltages) + [codec.CELL_UNUSED_MV] * (10 - len(voltages)), current, consumed, -1,
        remaining)
    mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
    return codec.decode_battery_status(mav.decode(bytearray(msg.pack(mav))))


def republished(report: codec.BatteryReport, charge_state: int = OK):
    """The autopilot's BATTERY_STATUS of a reported battery, as it goes on the wire."""
    mav = mavlink.MAVLink(None, srcSystem=SYSTEM, srcComponent=1)
    return mav.decode(bytearray(codec.battery_status(report, charge_state).pack(mav)))


def test_a_report_is_decoded_in_si_units_and_sent_back_as_it_came():
    report = received(120, voltages=(4012, 3998, 4001), current=-1, remaining=-1, consumed=-1,
                      temperature=codec.TEMPERATURE_UNKNOWN_CDEG)
    assert (report.system, report.component, report.battery_id) == (SYSTEM, BATTERY, 120)
    assert report.cell_voltages_v == (4.012, 3.998, 4.001)
    assert all(math.isnan(v) for v in (report.current_a, report.remaining, report.consumed_mah,
                                        report.temperature_c))
    back = republished(report)
    assert (back.id, back.temperature, back.current_battery, back.battery_remaining,
            back.current_consumed) == (120, 32767, -1, -1, -1)
    assert back.voltages == [4012, 3998, 4001] + [65535] * 7
    known = received(121, temperature=2599, current=1234, remaining=37, consumed=4321)
    assert (known.temperature_c, known.current_a, known.remaining) == (25.99, 12.34, 0.37)
    back = republished(known)
    assert (back.temperature, back.current_battery, back.battery_remaining,
            back.current_consumed) == (2599, 1234, 37, 4321)
    assert (back.battery_function, back.type) == (mavlink.MAV_BATTERY_FUNCTION_ALL,
                                                  mavlink.MAV_BATTERY_TYPE_LIPO)
    assert republished(received(122, voltages=())).voltages == [0] + [65535] * 9


def test_px4s_receiver_leaves_out_what_is_not_one_of_the_vehicles_batteries():
    batteries = ReportedBatteries(SYSTEM)
    assert not batteries.report(received(120, system=2), 0.0)  # another system's
    assert not batteries.report(received(120, component=1), 0.0)  # the autopilot's own
    assert not batteries.report(received(255), 0.0)  # no id
    assert not batteries.report(received(122, function=mavlink.MAV_BATTERY_FUNCTION_PAYLOAD),
                                0.0)
    assert batteries.due("api", 0.0) == []
    assert batteries.report(received(120), 0.0) and batteries.report(received(121), 0.0)
    assert MAX_INSTANCES == 3  # the vehicle's pack and these two: no instance left
    assert not batteries.report(received(123), 0.0)
    assert not batteries.report(received(120, component=BATTERY + 1), 0.0)
    assert batteries.report(received(121, temperature=3000), 0.5)  # its own instance again
    assert [(b.report.battery_id, b.report.temperature_c) for b in batteries.due("api", 0.5)] \
        == [(120, 26.0), (121, 30.0)]


def test_each_link_sends_a_publication_once_and_a_silent_battery_turns_unhealthy_once():
    batteries = ReportedBatteries(SYSTEM)
    batteries.report(received(120), 0.0)
    assert [b.charge_state for b in batteries.due("gcs", 1.0)] == [OK]
    assert batteries.due("gcs", 2.0) == []  # sent: nothing new until it reports again
    batteries.report(received(121), 2.0)
    assert [b.report.battery_id for b in batteries.due("api", 2.0)] == [120, 121]
    assert [b.report.battery_id for b in batteries.due("gcs", 2.0)] == [121]
    assert batteries.due("gcs", TIMEOUT_S - 0.1) == []
    late = batteries.due("gcs", TIMEOUT_S)  # 120 silent for 5 s; 121 reported at 2 s
    assert [(b.report.battery_id, b.charge_state) for b in late] == [(120, UNHEALTHY)]
    assert batteries.due("gcs", TIMEOUT_S + 1.0) == []
    assert [(b.report.battery_id, b.charge_state) for b in batteries.due("api", 2.0 + TIMEOUT_S)] \
        == [(120, UNHEALTHY), (121, UNHEALTHY)]
    batteries.report(received(120), 8.0)  # reporting again: healthy, in its instance
    assert [(b.report.battery_id, b.charge_state) for b in batteries.due("api", 8.0)] \
        == [(120, OK)]
