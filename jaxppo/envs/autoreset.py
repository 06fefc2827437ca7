"""The vectorised, auto-resetting wrapper training steps its environments with (`VecEnv`).

On the step that ends an episode (terminated or truncated) the wrapper returns the observation
and state of a *freshly sampled* reset, and reports the observation the step really reached in
`info.final_obs`, so that a learner can bootstrap from V(final_obs) at a truncation.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from jaxppo.envs.environment import Environment


@struct.dataclass
class AutoResetInfo:
    """What the auto-reset step knows about the episode that may just have ended.

    Indexable by name too (`info["final_obs"]`), like gymnasium's info dicts.
    """

    final_obs: jax.Array  # [B, *obs_shape] float32: the observation the step reached (pre-reset)
    terminated: jax.Array  # [B] bool
    truncated: jax.Array  # [B] bool

    def __getitem__(self, name: str) -> jax.Array:
        return getattr(self, name)


@dataclasses.dataclass(frozen=True)
class VecEnv:
    """`num_envs` copies of an environment, batched with `vmap`, auto-resetting.

    All copies share one `params` (not batched); each gets its own key. Observations are
    `[num_envs, *obs_shape]`, rewards and flags `[num_envs]`, `info` an `AutoResetInfo`.

    The reset is computed only on steps where some environment ended (a `cond` on the whole
    batch): Pendulum's environments end together every 200 steps, so the other 199 steps pay
    nothing for it. (Under an outer `vmap` the `cond` becomes a select, which is still right.)
    """

    env: Environment
    num_envs: int

    def __post_init__(self):
        if self.num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {self.num_envs}")

    def reset(self, key: jax.Array, params: Any) -> tuple[jax.Array, Any]:
        keys = jax.random.split(key, self.num_envs)
        return jax.vmap(self.env.reset, in_axes=(0, None))(keys, params)

    def action_mask(self, state: Any, params: Any) -> jax.Array:
        """`env.action_mask` of every copy: bool `[num_envs, M]`."""
        return jax.vmap(self.env.action_mask, in_axes=(0, None))(state, params)

    def step(self, key: jax.Array, state: Any, action: jax.Array, params: Any):
        """`action` is `[num_envs, *action_shape]`; returns batched auto-reset step outputs.

        `key` is one key (split here into one per env) or already `[num_envs]` keys.
        """
        keys = key if key.shape == (self.num_envs,) else jax.random.split(key, self.num_envs)
        if self.env.deterministic_step:
            step_keys = reset_keys = keys  # the step draws nothing: the key is the reset's
        else:
            split = jax.vmap(jax.random.split)(keys)
            step_keys, reset_keys = split[:, 0], split[:, 1]
        obs, state, reward, terminated, truncated, _ = jax.vmap(
            self.env.step, in_axes=(0, 0, 0, None)
        )(step_keys, state, action, params)
        done = jnp.logical_or(terminated, truncated)

        def reset_ended():
            new_obs, new_state = jax.vmap(self.env.reset, in_axes=(0, None))(reset_keys, params)
            pick = lambda new, old: jnp.where(  # noqa: E731
                done.reshape(done.shape + (1,) * (new.ndim - 1)), new, old
            )
            return pick(new_obs, obs), jax.tree_util.tree_map(pick, new_state, state)

        next_obs, next_state = jax.lax.cond(jnp.any(done), reset_ended, lambda: (obs, state))
        info = AutoResetInfo(final_obs=obs, terminated=terminated, truncated=truncated)
        return next_obs, next_state, reward, terminated, truncated, info
