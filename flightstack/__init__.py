"""The SITL vehicle: IRIS+ physics, worlds, sensors, autopilot and MAVLink 2 links."""
