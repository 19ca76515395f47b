"""The SITL vehicle process, in rooms by role as PX4 keeps its modules (docs/design.md §7).

``core/`` is the pure layer every part shares; ``sim/`` is the simulated vehicle in its world
(airframe, sensors, battery); ``autopilot/`` is what PX4 runs onboard (commander, navigator,
plans, fence, the stick, offboard and cascaded control, the parameter table); ``mavlink/`` is the
vehicle's MAVLink side (links, handlers, MAV_CMDs, streams and their compiled kernel, the inbox).
On top: the server loop (``server.py``), the launcher, the compiled kernels' warm-up, the plots and
the command line.
"""
