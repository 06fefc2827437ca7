"""Collecting a `[T, B]` batch of transitions with `lax.scan` over a vmapped env step."""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from jaxppo.envs import VecEnv
from jaxppo.ppo.acting import policy_inputs, sample_action
from jaxppo.ppo.distributions import ActionDistribution
from jaxppo.ppo.networks import Network
from jaxppo.ppo.normalization import RunningStats
from jaxppo.ppo.recurrent import reset_where


class Transition(NamedTuple):
    """What one step of `B` environments records; the rollout stacks it to `[T, B, ...]`."""

    obs: jax.Array  # [B, O] raw observation the action was chosen from
    action: jax.Array  # [B, *action_shape] the sample (a Box's unclipped, a Discrete's index)
    log_prob: jax.Array  # [B] log π_old(action | obs)
    value: jax.Array  # [B] V(obs)
    reward: jax.Array  # [B]
    terminated: jax.Array  # [B] bool
    truncated: jax.Array  # [B] bool
    final_obs: jax.Array  # [B, O] raw observation the step reached (before any auto-reset)
    episode_return: jax.Array  # [B] undiscounted return of the episode that ended here, else 0
    action_mask: jax.Array | None = None  # [B, M] bool legal actions at obs (None: unmasked)
    # With memory: V(final_obs) from the state the step left (before an ended episode's reset).
    final_value: jax.Array | None = None  # [B]


class EnvCarry(NamedTuple):
    """The environments between steps (and between updates)."""

    env_state: Any  # batched env state, leaves [B]
    obs: jax.Array  # [B, O] current raw observations
    episode_return: jax.Array  # [B] return accumulated in the running episodes
    memory: jax.Array | None = None  # [B, S] the policy's recurrent state (None: no memory)


def empty_transition(
    num_steps: int,
    num_envs: int,
    obs_shape: tuple[int, ...],
    distribution: ActionDistribution,
    zeros=jnp.zeros,
    masked: bool = False,
) -> Transition:
    """Zeros shaped and typed like one rollout, leaves `[T, B, ...]` (e.g. to compile `learn`
    ahead of time without collecting a rollout); `zeros=np.zeros` gives host buffers to fill
    in place, one array per leaf; `masked`: with an action mask `[T, B, M]` (a rollout with
    memory, which only the jax backend collects, also has `final_value`)."""
    batch = (num_steps, num_envs)
    obs = batch + tuple(obs_shape)
    return Transition(
        obs=zeros(obs, jnp.float32),
        action=zeros(batch + distribution.action_shape, distribution.action_dtype),
        log_prob=zeros(batch, jnp.float32),
        value=zeros(batch, jnp.float32),
        reward=zeros(batch, jnp.float32),
        terminated=zeros(batch, bool),
        truncated=zeros(batch, bool),
        final_obs=zeros(obs, jnp.float32),
        episode_return=zeros(batch, jnp.float32),
        action_mask=zeros(batch + (distribution.mask_size,), bool) if masked else None,
    )


def _rollout_step(carry: EnvCarry, inputs, *, vec_env, env_params, network, params, stats, masked):
    noise, key = inputs
    mask = vec_env.action_mask(carry.env_state, env_params) if masked else None
    action, log_prob, value, memory = sample_action(
        network, params, stats, carry.obs, noise, mask, carry.memory
    )
    next_obs, env_state, reward, terminated, truncated, info = vec_env.step(
        key, carry.env_state, network.distribution.to_env(action), env_params
    )
    reward = reward.astype(jnp.float32)
    running = carry.episode_return + reward
    done = jnp.logical_or(terminated, truncated)
    transition = Transition(
        obs=carry.obs,
        action=action,
        log_prob=log_prob,
        value=value,
        reward=reward,
        terminated=terminated,
        truncated=truncated,
        final_obs=info.final_obs,
        episode_return=jnp.where(done, running, 0.0),
        action_mask=mask,
    )
    if memory is not None:  # the value a truncation bootstraps from, then a fresh state
        final = policy_inputs(stats, info.final_obs)
        transition = transition._replace(final_value=network.step(params, memory, final)[0].value)
        memory = reset_where(done, memory)
    next_carry = EnvCarry(env_state, next_obs, jnp.where(done, 0.0, running), memory)
    return next_carry, transition


def rollout(
    key: jax.Array,
    carry: EnvCarry,
    params: jax.Array,
    stats: RunningStats | None,
    *,
    vec_env: VecEnv,
    env_params: Any,
    network: Network,
    num_steps: int,
    unroll: int = 1,
    masked: bool = False,
) -> tuple[EnvCarry, Transition]:
    """Runs the current policy for `num_steps` steps in every environment (`masked`: only
    the actions `vec_env.action_mask` allows, each step's mask stored in the transition).

    The action noise for the whole rollout (`[T, B, ...]`, the distribution's) is drawn in
    one call before the scan.

    Returns:
      `(carry after the rollout, Transition with leaves [T, B, ...])`.
    """
    noise_key, env_key = jax.random.split(key)
    noise = network.distribution.draw_noise(noise_key, (num_steps, vec_env.num_envs))
    # One call draws every env's key for every step: [T, B] keys, no split inside the loop.
    env_keys = jax.random.split(env_key, (num_steps, vec_env.num_envs))
    step = functools.partial(
        _rollout_step,
        vec_env=vec_env,
        env_params=env_params,
        network=network,
        params=params,
        stats=stats,
        masked=masked,
    )
    return jax.lax.scan(step, carry, (noise, env_keys), unroll=unroll)
