"""The vehicle's MAVLink side, as PX4's mavlink module: the UDP links, the handlers that decode
what arrives into the inbox's records, the MAV_CMDs, the streams and the compiled kernel that
encodes them. It speaks in the autopilot's records and imports only ``flightstack.core`` and
``flightstack.autopilot``."""
