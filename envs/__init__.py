"""Gymnasium tasks for Autolycus (installed as ``autolycus_mj.envs``).

Importing this package registers ``Autolycus-Depth-v1`` / ``Autolycus-Heading-v1`` (per-thruster forward and
reverse thrust limits as the thesis measured them, ``actuation="measured"``) and ``Autolycus-Depth-v0`` /
``Autolycus-Heading-v0`` (every thruster +-1.75 N, ``actuation="symmetric"``, unchanged: the shipped policies
are v0 policies), single env entry points and batched ``vector_entry_point``;
and ``Autolycus-Waypoint-v1`` (3-D waypoint following, measured limits);
``gymnasium.make("autolycus_mj:Autolycus-Depth-v1")`` works once ``autolycus_mj`` imports this package.
Registration is idempotent.
"""

from __future__ import annotations

ENV_IDS: tuple[str, ...] = (
    "Autolycus-Depth-v0", "Autolycus-Heading-v0", "Autolycus-Depth-v1", "Autolycus-Heading-v1",
    "Autolycus-Waypoint-v1",
)

_SPECS: dict[str, dict[str, object]] = {
    "Autolycus-Depth-v0": {
        "entry_point": "autolycus_mj.envs.depth:DepthEnv",
        "vector_entry_point": "autolycus_mj.envs.vector:DepthVectorEnv",
        "max_episode_steps": 600,
    },
    "Autolycus-Heading-v0": {
        "entry_point": "autolycus_mj.envs.heading:HeadingEnv",
        "vector_entry_point": "autolycus_mj.envs.vector:HeadingVectorEnv",
        "max_episode_steps": 600,
    },
    "Autolycus-Depth-v1": {
        "entry_point": "autolycus_mj.envs.depth:DepthEnv",
        "vector_entry_point": "autolycus_mj.envs.vector:DepthVectorEnv",
        "max_episode_steps": 600,
        "kwargs": {"actuation": "measured"},
    },
    "Autolycus-Heading-v1": {
        "entry_point": "autolycus_mj.envs.heading:HeadingEnv",
        "vector_entry_point": "autolycus_mj.envs.vector:HeadingVectorEnv",
        "max_episode_steps": 600,
        "kwargs": {"actuation": "measured"},
    },
    "Autolycus-Waypoint-v1": {
        "entry_point": "autolycus_mj.envs.waypoint:WaypointEnv",
        "vector_entry_point": "autolycus_mj.envs.waypoint:WaypointVectorEnv",
        "max_episode_steps": 1800,
        "kwargs": {"actuation": "measured"},
    },
}


def register_envs() -> None:
    """Register the Autolycus tasks with Gymnasium (a no-op for ids already registered)."""
    from gymnasium.envs.registration import register, registry

    for env_id, spec in _SPECS.items():
        if env_id in registry:
            continue
        register(id=env_id, **spec)  # type: ignore[arg-type]


register_envs()

_EXPORTS = {"DepthEnv": "depth", "HeadingEnv": "heading"}


def __getattr__(name: str) -> object:
    """``from autolycus_mj.envs import DepthEnv, HeadingEnv`` (imported on first use)."""
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
