"""The SITL vehicle: IRIS+ physics, worlds, sensors, commander, navigator, flight control and
MAVLink 2 links."""
