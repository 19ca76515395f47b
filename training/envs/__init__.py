"""The tasks as Gymnasium environments, one per registered world (docs/design.md §9).

Importing this package registers ``mpcgps/<World>-v0`` for every world of the registry
(flightstack/core/registry.py): ``mpcgps/Cylinder-v0``, ``Hallway-v0``, ``Forest-v0``,
``WindingHallway-v0``, ``Empty-v0``, and any world registered since when
``register_environments`` runs again. Gymnasium (1.x) has no plugin entry points, so
``gymnasium.make("training.envs:mpcgps/Forest-v0")`` imports the package itself. Needs the
``rl`` extra (``pip install -e '.[rl]'``).
"""

from __future__ import annotations

try:
    import gymnasium
except ImportError as exc:  # pragma: no cover - depends on the installed extras
    raise ImportError("the environments need gymnasium: pip install -e '.[rl]'") from exc

from flightstack.core.registry import WORLDS

NAMESPACE = "mpcgps"
"""The environments' Gymnasium namespace."""
VERSION = 0
"""Every environment's version."""


def env_id(world_name: str) -> str:
    """``mpcgps/<World>-v0`` of a registered world's name (``winding-hallway`` ->
    ``WindingHallway``)."""
    camel = "".join(part.capitalize() for part in world_name.replace("_", "-").split("-"))
    return f"{NAMESPACE}/{camel}-v{VERSION}"


def register_environments() -> tuple[str, ...]:
    """Register an environment for every registered world not yet known to Gymnasium; the
    ids of all the registry's worlds."""
    ids = []
    for spec in WORLDS:
        name = env_id(spec.name)
        if name not in gymnasium.registry:
            gymnasium.register(id=name, entry_point="training.envs.quadrotor:QuadrotorEnv",
                               vector_entry_point="training.envs.vector:QuadrotorVectorEnv",
                               kwargs={"world": spec.name})
        ids.append(name)
    return tuple(ids)


ENVIRONMENTS = register_environments()
"""The ids registered at import."""
