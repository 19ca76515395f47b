"""What the vehicle runs onboard, as PX4's modules: the commander (arming, modes, failsafes), the
navigator and its plans and geofence, the stick and offboard setpoints, the cascaded controller,
the flight control that turns a mode into rotor targets, and the parameter table. Its modules
meet through small records; it imports only ``flightstack.core``."""
