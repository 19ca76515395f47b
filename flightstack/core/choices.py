"""What the commands and configs choose from, and the defaults their ``--help`` shows.

Pure (it imports nothing), so that every command's parser names its choices and shows its
defaults at once, without loading numba, pymavlink or torch (docs/design.md §6). The modules
that give each name its meaning import it from here.
"""

MODEL_ERRORS = ("none", "mass", "rotor-bias", "perturbed")
"""The paper's four model-error scenarios (Table 1 columns; flightstack/core/params.py)."""
WORLD_NAMES = ("cylinder", "hallway", "forest", "winding-hallway", "empty")
"""Built-in generators accepted by ``flightstack.core.worlds.make_world``."""
CONDITION_WORLDS = ("cylinder", "hallway")
"""Worlds with training conditions (groundstation/conditions.py)."""
TEST_WORLDS = {"cylinder": "forest", "hallway": "winding-hallway"}
"""Where a policy trained in each training world is tested (paper §V-D)."""
VARIANTS = ("offline", "mpc-true-cost", "mpc-surrogate")
"""The paper's Table 1 variants (docs/decisions.md §13)."""
BACKENDS = ("local", "ray")
"""Where the table's cells run (training/table/backends.py)."""
DEFAULT_HORIZON = 20
"""Steps of the MPC window (1 s; docs/decisions.md §2)."""
DEFAULT_ITERATIONS = 2
"""iLQG iterations per MPC control step."""
LOCKSTEP_SILENCE_S = 5.0
"""Default wall time without the controller's answer before the vehicle leaves lockstep."""
