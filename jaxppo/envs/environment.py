"""The interface of every jaxppo environment: a static object with pure functions (as gymnax)."""

from __future__ import annotations

from typing import Any, Generic, TypeVar

import jax

from jaxppo.envs.spaces import Box

TState = TypeVar("TState")
TParams = TypeVar("TParams")


class Environment(Generic[TState, TParams]):
    """A static, hashable environment whose dynamics are pure, jittable functions.

    Subclasses are frozen dataclasses, so an instance can be a static argument to `jit` and
    closed over by factories. Everything that varies (physics constants, reset bounds) lives in
    `params`, a pytree, so that it can be traced and vmapped.
    """

    id: str
    # True when `step` ignores its key (the dynamics draw no randomness): wrappers may then
    # spend that key elsewhere (the auto-reset uses it for the next episode's start).
    deterministic_step = False

    @classmethod
    def from_kwargs(cls, **kwargs):
        """The environment with constructor parameters (gymnasium's make kwargs) applied."""
        if kwargs:
            raise ValueError(f"{cls.__name__} takes no parameters; got {', '.join(kwargs)}")
        return cls()

    @property
    def default_params(self) -> TParams:
        raise NotImplementedError

    @property
    def observation_space(self) -> Box:
        raise NotImplementedError

    @property
    def action_space(self) -> Box:
        raise NotImplementedError

    def reset(self, key: jax.Array, params: TParams) -> tuple[jax.Array, TState]:
        """Samples a start state. Returns `(obs, state)`."""
        raise NotImplementedError

    def step(
        self, key: jax.Array, state: TState, action: jax.Array, params: TParams
    ) -> tuple[jax.Array, TState, jax.Array, jax.Array, jax.Array, Any]:
        """Advances one step; never resets.

        Returns:
          `(obs, state, reward, terminated, truncated, info)`, as gymnasium's `step` does.
        """
        raise NotImplementedError
