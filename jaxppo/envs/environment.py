"""The interface of every jaxppo environment: a static object with pure functions (as gymnax)."""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping
from typing import Any, Generic, TypeVar

import jax
import jax.numpy as jnp

from jaxppo.envs.spaces import Box, Space

TState = TypeVar("TState")
TParams = TypeVar("TParams")


class Environment(Generic[TState, TParams]):
    """A static, hashable environment whose dynamics are pure, jittable functions.

    Subclasses are frozen dataclasses, so an instance can be a static argument to `jit` and
    closed over by factories. Everything that varies (physics constants, reset bounds) lives in
    `params`, a pytree, so that it can be traced and vmapped.
    """

    id: str
    # gymnasium's registry value (`gymnasium.spec(id).reward_threshold`): the mean return that
    # counts as solving the task; None where gymnasium sets none.
    reward_threshold: float | None = None
    # True when `step` ignores its key (the dynamics draw no randomness): wrappers may then
    # spend that key elsewhere (the auto-reset uses it for the next episode's start).
    deterministic_step = False
    # True when `action_mask` says which actions are legal in a state (training and evaluation
    # then never take an illegal one, unless the config's `action_mask` is "off").
    has_action_mask = False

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
    def action_space(self) -> Space:
        raise NotImplementedError

    @property
    def observation_grid(self) -> tuple[int, ...] | None:
        """`(H, W, C)` when the flat observation `[H * W * C]` is an image or a grid (row-major,
        channels last), so a CNN torso can read it unflattened; None for a plain vector."""
        return None

    @property
    def solved_return(self) -> tuple[float, str] | None:
        """`(return, label)` of the line a learning curve draws as "solved", or None.

        gymnasium's `reward_threshold` where it has one; an env without one may set its own
        line (and its label must say whose it is).
        """
        if self.reward_threshold is None:
            return None
        threshold = float(self.reward_threshold)
        return threshold, f"gymnasium's reward threshold ({threshold:g})"

    def reset(self, key: jax.Array, params: TParams) -> tuple[jax.Array, TState]:
        """Samples a start state. Returns `(obs, state)`."""
        raise NotImplementedError

    def observe(self, state: TState, params: TParams) -> jax.Array:
        """The observation of `state` (as gymnax's `get_obs`), so a caller can inject any state
        (a state pytree, e.g. `state.replace(...)`) and see what the policy would."""
        raise NotImplementedError

    def state_from(self, values: Mapping[str, Any], params: TParams) -> TState:
        """A batch of states with the given fields (arrays `[N]`) and every other field as a
        reset sets it (a step counter of 0): how evaluators and parity checks inject a state.

        Raises:
          ValueError: for a name that is not a field of the env's state.
        """
        values = {k: jnp.asarray(v) for k, v in values.items()}
        n = int(next(iter(values.values())).shape[0])
        keys = jax.random.split(jax.random.key(0), n)
        _, template = _batch_reset(self)(keys, params)
        unknown = sorted(set(values) - {f.name for f in dataclasses.fields(template)})
        if unknown:
            raise ValueError(f"{self.id}: the state has no field {unknown[0]!r}")
        return template.replace(
            **{k: v.astype(getattr(template, k).dtype) for k, v in values.items()}
        )

    def action_mask(self, state: TState, params: TParams) -> jax.Array:
        """The actions legal in `state`, bool `[M]` in the layout of the action space's
        distribution (`[n]` for a `Discrete(n)`, `[Σ nvec]` for a `MultiDiscrete`), for an env
        whose `has_action_mask` is True."""
        raise NotImplementedError(f"{self.id} gives no action mask")

    def step(
        self, key: jax.Array, state: TState, action: jax.Array, params: TParams
    ) -> tuple[jax.Array, TState, jax.Array, jax.Array, jax.Array, Any]:
        """Advances one step; never resets.

        Returns:
          `(obs, state, reward, terminated, truncated, info)`, as gymnasium's `step` does.
        """
        raise NotImplementedError


@functools.lru_cache(maxsize=32)
def _batch_reset(env: Environment):
    """`env.reset` vmapped over keys and jitted, once per env: `state_from`'s template, one
    compiled program per batch size (run eagerly, every one of a reset's operations would be
    traced and compiled on its own for each new batch size)."""
    return jax.jit(jax.vmap(env.reset, in_axes=(0, None)))
