"""Generalised advantage estimation (Schulman et al. 2016) as a reverse `lax.scan`.

Termination and truncation are kept apart: a terminal state is worth 0, while a state cut off
by a time limit is worth V(final obs), which the caller passes as `next_value_t`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class GAEOutput(NamedTuple):
    advantages: jax.Array  # [T, B]
    targets: jax.Array  # [T, B] value targets: advantages + values


def _gae_step(carry, inputs, gamma, gae_lambda):
    advantage_tp1 = carry
    delta_t, done_t = inputs
    advantage_t = delta_t + gamma * gae_lambda * (1.0 - done_t) * advantage_tp1
    return advantage_t, advantage_t


def gae(
    reward_t: jax.Array,
    value_t: jax.Array,
    next_value_t: jax.Array,
    terminated_t: jax.Array,
    done_t: jax.Array,
    gamma: jax.Array | float,
    gae_lambda: jax.Array | float,
    unroll: int = 1,
) -> GAEOutput:
    """GAE: `A_t = δ_t + γλ(1 − done_t) A_{t+1}`, `δ_t = r_t + γ(1 − term_t) V'_{t+1} − V_t`.

    Args:
      reward_t: `[T, B]` rewards.
      value_t: `[T, B]` V(s_t) under the behaviour-time critic.
      next_value_t: `[T, B]` the value of the state the step reached: V(s_{t+1}) within an
        episode, V(final obs) on a step that truncated.
      terminated_t: `[T, B]` true where s_{t+1} is terminal (no bootstrap).
      done_t: `[T, B]` true where the episode ended (terminated or truncated): the advantage
        recursion does not cross it.
      gamma, gae_lambda: scalars (may be traced).
      unroll: loop iterations XLA unrolls (a speed knob; the result is the same).

    Returns:
      `GAEOutput(advantages [T, B], targets [T, B])`.
    """
    if reward_t.ndim != 2 or value_t.shape != reward_t.shape:
        raise ValueError(
            f"expected time-major [T, B] inputs, got {reward_t.shape}, {value_t.shape}"
        )
    dtype = value_t.dtype
    terminated_t = terminated_t.astype(dtype)
    done_t = done_t.astype(dtype)
    delta_t = reward_t + gamma * (1.0 - terminated_t) * next_value_t - value_t
    step = lambda c, x: _gae_step(c, x, gamma, gae_lambda)  # noqa: E731
    _, advantages = jax.lax.scan(
        step, jnp.zeros_like(value_t[0]), (delta_t, done_t), reverse=True, unroll=unroll
    )
    return GAEOutput(advantages=advantages, targets=advantages + value_t)
