"""The simulated vehicle in its world: the IRIS+ airframe's physics and contacts, its sensors and
battery, stepped by ``Simulation``; no links, no autopilot. Imports only ``flightstack.core``."""
