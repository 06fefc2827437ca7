"""Jittable environments. `make(env_id)` returns a static environment object."""

from __future__ import annotations

from typing import Any

from jaxppo.envs.acrobot import Acrobot
from jaxppo.envs.autoreset import AutoResetInfo, VecEnv
from jaxppo.envs.brax_env import PREFIX as BRAX_PREFIX
from jaxppo.envs.brax_env import is_brax_id
from jaxppo.envs.cartpole import CartPole
from jaxppo.envs.environment import Environment
from jaxppo.envs.gymnasium_env import PREFIX as GYM_PREFIX
from jaxppo.envs.gymnasium_env import is_gym_id
from jaxppo.envs.gymnax_env import PREFIX as GYMNAX_PREFIX
from jaxppo.envs.gymnax_env import is_gymnax_id
from jaxppo.envs.mountain_car import MountainCar, MountainCarContinuous
from jaxppo.envs.native import NATIVE_ENVS, NativeEnv
from jaxppo.envs.pendulum import Pendulum, PendulumParams, PendulumState, angle_normalize
from jaxppo.envs.spaces import Box, Discrete, MultiDiscrete, Space

_REGISTRY: dict[str, type[Environment]] = {entry.id: entry.env for entry in NATIVE_ENVS}


def registered_ids() -> tuple[str, ...]:
    """The environment ids `make` knows (besides `brax:<name>`, `gymnax:<name>` and
    `gym:<id>`, any env of those packages' registries)."""
    return tuple(sorted(_REGISTRY))


def is_env_id(env_id) -> bool:
    """Whether `env_id` names a registered env or has the `brax:`, `gymnax:` or `gym:` prefix
    (the name after it is checked by `make`)."""
    return env_id in _REGISTRY or is_brax_id(env_id) or is_gymnax_id(env_id) or is_gym_id(env_id)


def is_jittable(env_id) -> bool:
    """Whether `env_id`'s dynamics run inside jit (every env but a `gym:` one, which
    gymnasium steps in Python)."""
    return not is_gym_id(env_id)


def make(env_id: str, **kwargs) -> Environment:
    """Returns the environment registered as `env_id` (e.g. `"Pendulum-v1"`).

    `kwargs` are its parameters, as `gymnasium.make` takes them (`make("Pendulum-v1", g=9.81,
    max_episode_steps=500)`); they become the environment's `default_params`.

    `"brax:<name>"` adapts brax's env `name` (needs the `brax` extra; see `envs.brax_env`):
    `episode_length` (default 1000) and `backend` (brax's physics pipeline) are read here,
    every other kwarg goes to `brax.envs.get_environment`. `"gymnax:<name>"` adapts gymnax's
    env `name` (needs the `gymnax` extra; see `envs.gymnax_env`): kwargs override its params.
    `"gym:<id>"` is any env of gymnasium's registry, stepped by gymnasium in Python (see
    `envs.gymnasium_env`): kwargs go to `gymnasium.make`.

    Raises:
      ValueError: for an unknown id, an unknown parameter (the message lists the known ones)
        or a bad value; for a brax id without brax installed.
    """
    if is_brax_id(env_id):
        from jaxppo.envs.brax_env import make_brax

        return make_brax(env_id, **kwargs)
    if is_gymnax_id(env_id):
        from jaxppo.envs.gymnax_env import make_gymnax

        return make_gymnax(env_id, **kwargs)
    if is_gym_id(env_id):
        from jaxppo.envs.gymnasium_env import make_gym

        return make_gym(env_id, **kwargs)
    try:
        env_cls = _REGISTRY[env_id]
    except (KeyError, TypeError):
        known = ", ".join(registered_ids())
        raise ValueError(f"unknown env id {env_id!r}; known ids: {known}") from None
    return env_cls.from_kwargs(**kwargs)


def recorded_kwargs(env_id: str, kwargs: tuple[tuple[str, Any], ...]):
    """The kwargs a run records for `env_id`: `kwargs` (sorted pairs) with any default that
    an env's maker resolves outside jaxppo named (brax's pipeline); unchanged otherwise."""
    if is_brax_id(env_id):
        from jaxppo.envs.brax_env import recorded_kwargs as brax_recorded

        return brax_recorded(env_id, kwargs)
    return kwargs


def to_brax(env: Environment, params=None):
    """`env` as a brax `Env` (needs the `brax` extra); brax's wrappers add the time limit."""
    from jaxppo.envs.brax_adapter import BraxAdapter

    return BraxAdapter(env, params)


__all__ = [
    "Acrobot",
    "BRAX_PREFIX",
    "AutoResetInfo",
    "Box",
    "CartPole",
    "Discrete",
    "MultiDiscrete",
    "Environment",
    "GYMNAX_PREFIX",
    "GYM_PREFIX",
    "MountainCar",
    "MountainCarContinuous",
    "NATIVE_ENVS",
    "NativeEnv",
    "Pendulum",
    "PendulumParams",
    "PendulumState",
    "Space",
    "VecEnv",
    "angle_normalize",
    "is_brax_id",
    "is_env_id",
    "gym_hint",
    "is_gym_id",
    "is_gymnax_id",
    "is_jittable",
    "recorded_kwargs",
    "make",
    "registered_ids",
    "to_brax",
]


def gym_hint(env_id: Any) -> str:
    """ "; did you mean gym:ID?" when gymnasium's registry has `env_id` (given without the
    prefix), else ""."""
    if not isinstance(env_id, str):
        return ""
    import gymnasium

    return f"; did you mean {GYM_PREFIX}{env_id}?" if env_id in gymnasium.registry else ""
