"""What the commands and configs choose from, and the defaults their ``--help`` shows.

Pure (it imports nothing), so that every command's parser shows its defaults at once, without
loading numba, pymavlink or torch (docs/design.md §6). The worlds, tasks, model errors and
variants the commands choose from are the registries' (flightstack/core/registry.py).
"""

AIRFRAMES = ("quad", "hex")
"""What ``mpcgps sitl --airframe`` flies: the IRIS+ quad (the paper's, the default) or a
hexarotor X (flightstack/core/params.py AIRFRAME_FILES)."""
BACKENDS = ("local", "ray")
"""Where the table's cells run (training/table/backends.py)."""
DEFAULT_HORIZON = 20
"""Steps of the MPC window (1 s; docs/decisions.md §2)."""
DEFAULT_ITERATIONS = 2
"""iLQG iterations per MPC control step."""
LOCKSTEP_SILENCE_S = 5.0
"""Default wall time without the controller's answer before the vehicle leaves lockstep."""
