"""Acting with the policy: the one place an action is drawn from the network's Gaussian.

`sample_action` is what training does (an unclipped sample, its log-probability and V(obs));
`make_act` is what evaluation and a loaded policy do (the mean or a sample, clipped to the
action space). The jax rollout, the gymnasium rollout, the evaluators and `Policy` all act
through these two.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxppo.envs.spaces import Box
from jaxppo.ppo.distributions import gaussian_log_prob
from jaxppo.ppo.networks import Network
from jaxppo.ppo.normalization import RunningStats, normalize

# `act(params, stats, obs [..., O], key) -> action [..., A]`, clipped to the action space.
ActFn = Callable[[jax.Array, RunningStats | None, jax.Array, jax.Array], jax.Array]


class ActionSample(NamedTuple):
    """One draw from the policy for a batch of observations `[..., O]`."""

    action: jax.Array  # [..., A] unclipped Gaussian sample (the env clips it)
    log_prob: jax.Array  # [...] log π(action | obs)
    value: jax.Array  # [...] V(obs)


def policy_inputs(stats: RunningStats | None, obs: jax.Array) -> jax.Array:
    """The network's view of raw observations (normalised when `stats` is given)."""
    return obs if stats is None else normalize(stats, obs)


def sample_action(
    network: Network,
    params: jax.Array,
    stats: RunningStats | None,
    obs: jax.Array,
    noise: jax.Array,
) -> ActionSample:
    """`mean + std * noise` for raw observations `obs [..., O]` and standard normal `noise
    [..., A]`, with its log-probability and the critic's value."""
    out = network.apply(params, policy_inputs(stats, obs))
    action = out.mean + jnp.exp(out.log_std) * noise
    return ActionSample(action, gaussian_log_prob(action, out.mean, out.log_std), out.value)


def make_act(network: Network, action_space: Box, stochastic: bool = False) -> ActFn:
    """Returns `act(params, stats, obs [..., O], key) -> action [..., A]`, clipped to the space.

    Deterministic acting takes the Gaussian mean (and ignores `key`); stochastic acting
    samples with `noise = normal(key, [..., A])`, one independent draw per observation. The
    action has the space's dtype.
    """
    low, high = jnp.asarray(action_space.low), jnp.asarray(action_space.high)

    def act(params, stats, obs, key):
        obs = obs.astype(jnp.float32)
        if stochastic:
            noise = jax.random.normal(key, obs.shape[:-1] + action_space.shape)
            action = sample_action(network, params, stats, obs, noise).action
        else:
            action = network.apply(params, policy_inputs(stats, obs)).mean
        # In the space's dtype (float32) even when x64 makes the noise float64, as gymnasium's
        # float32 action space would hand it to the env.
        return jnp.clip(action, low, high).astype(action_space.dtype)

    return act
