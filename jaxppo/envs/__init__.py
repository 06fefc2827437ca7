"""Jittable environments. `make(env_id)` returns a static environment object."""

from __future__ import annotations

from jaxppo.envs.autoreset import AutoReset, AutoResetInfo, VecEnv
from jaxppo.envs.environment import Environment
from jaxppo.envs.pendulum import Pendulum, PendulumParams, PendulumState, angle_normalize
from jaxppo.envs.spaces import Box

_REGISTRY: dict[str, type[Environment]] = {"Pendulum-v1": Pendulum}


def registered_ids() -> tuple[str, ...]:
    """The environment ids `make` knows."""
    return tuple(sorted(_REGISTRY))


def make(env_id: str) -> Environment:
    """Returns the environment registered as `env_id` (e.g. `"Pendulum-v1"`).

    Raises:
      ValueError: for an unknown id; the message lists the known ones.
    """
    try:
        env_cls = _REGISTRY[env_id]
    except (KeyError, TypeError):
        known = ", ".join(registered_ids())
        raise ValueError(f"unknown env id {env_id!r}; known ids: {known}") from None
    return env_cls()


def to_brax(env: Environment, params=None):
    """`env` as a brax `Env` (needs the `brax` extra); brax's wrappers add the time limit."""
    from jaxppo.envs.brax_adapter import BraxAdapter

    return BraxAdapter(env, params)


__all__ = [
    "AutoReset",
    "AutoResetInfo",
    "Box",
    "Environment",
    "Pendulum",
    "PendulumParams",
    "PendulumState",
    "VecEnv",
    "angle_normalize",
    "make",
    "registered_ids",
    "to_brax",
]
