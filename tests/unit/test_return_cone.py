"""RTL's return altitude, PX4's multicopter return cone (RTL::calculate_return_alt_from_cone_
half_angle; navigator.return_altitude), and RTL requested on the ground (issue M)."""

from __future__ import annotations

import math

import numpy as np

from flightstack.autopilot.events import Events
from flightstack.autopilot.navigator import LAND, Navigator, Return
from flightstack.autopilot.paramtable import ParameterTable, param_specs
from flightstack.core import modes

ORIGIN = (47.397742, 8.545594, 488.0)


def navigator(**params: float) -> Navigator:
    table = ParameterTable(param_specs(1, 0))
    for name, value in params.items():
        table.set(name, value)
    return Navigator(table, ORIGIN, 1000.0, Events())


def test_the_cone_lowers_the_return_near_home_and_never_descends():
    nav = navigator()  # PX4's defaults: RTL_RETURN_ALT 60, RTL_CONE_ANG 45, RTL_MIN_DIST 10,
    p = nav.params     # NAV_ACC_RAD 10
    assert (p["RTL_RETURN_ALT"], p["RTL_CONE_ANG"], p["RTL_MIN_DIST"], p["NAV_ACC_RAD"]) == (
        60.0, 45, 10.0, 10.0)
    assert nav.return_altitude(0.0, 2.5) == 2.5  # over home at 2.5 m: no climb
    assert nav.return_altitude(4.0, 2.5) == 8.0  # within NAV_ACC_RAD: twice the distance
    assert nav.return_altitude(50.0, 5.0) == 60.0  # beyond RTL_MIN_DIST: RTL_RETURN_ALT
    assert nav.return_altitude(50.0, 80.0) == 80.0  # above it already: no descent
    wide = navigator(RTL_MIN_DIST=100.0, NAV_ACC_RAD=2.0, RTL_CONE_ANG=30)
    assert math.isclose(wide.return_altitude(20.0, 1.0), 20.0 / math.tan(math.radians(30.0)))
    assert wide.return_altitude(1.5, 1.0) == 3.0
    steep = navigator(RTL_MIN_DIST=100.0, NAV_ACC_RAD=2.0, RTL_CONE_ANG=80)
    assert steep.return_altitude(3.0, 1.0) == 4.0  # at least twice NAV_ACC_RAD outside it
    flat = navigator(RTL_CONE_ANG=0)
    assert flat.return_altitude(0.0, 2.5) == 60.0  # no cone: RTL_RETURN_ALT everywhere


def test_the_return_altitude_asked_caps_the_cone_and_the_acceptance_floor():
    """RTL_RETURN_ALT caps what the cone and NAV_ACC_RAD ask for (PX4's
    RTL::computeReturnAltitude): a return asked 2.5 m above home, from 2.5 m and 3.6 m away,
    stays at 2.5 m where twice the distance would climb to 7.2 m."""
    low = navigator(RTL_RETURN_ALT=2.5)
    assert low.return_altitude(3.6, 2.5) == 2.5
    assert low.return_altitude(50.0, 2.5) == 2.5  # not twice NAV_ACC_RAD, 20 m
    assert low.return_altitude(3.6, 10.0) == 10.0  # above what the cone asks: no descent
    assert low.return_altitude(3.6, 4.0) == 2.5  # below it: PX4's constrain gives the cap
    assert navigator().return_altitude(3.6, 2.5) == 7.2  # RTL_RETURN_ALT 60: the cone's


def test_a_return_on_the_ground_stays_landed_where_it_is():
    nav = navigator()
    x = np.zeros(13)
    x[0:3] = (3.0, 4.0, 0.0)
    x[6] = 1.0
    nav.start_return(x, landed=True)
    assert isinstance(nav.flight, Return) and nav.flight.phase == LAND
    assert np.allclose(nav.flight.home_ned_m, (3.0, 4.0, 0.0))
    assert nav.landing(modes.RTL, True)
