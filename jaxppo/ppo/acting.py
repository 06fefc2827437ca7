"""Acting with the policy: the one place an action is drawn from the network's distribution.

`sample_action` is what training does (a sample from pre-drawn noise, its log-probability and
V(obs)); `make_act` is what evaluation and a loaded policy do (the mode or a sample, converted
to what the env takes). The jax rollout, the gymnasium rollout, the evaluators and `Policy`
all act through these two; the distribution itself (`ppo.distributions`) is chosen by the
env's action space.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxppo.ppo.networks import Network
from jaxppo.ppo.normalization import RunningStats, normalize

# `act(params, stats, obs [..., O], key, mask [..., M] or None) -> env action [..., *action_shape]`.
ActFn = Callable[..., jax.Array]


class ActionSample(NamedTuple):
    """One draw from the policy for a batch of observations `[..., O]`."""

    action: jax.Array  # [..., *action_shape]: a Box's unclipped sample, a Discrete's index
    log_prob: jax.Array  # [...] log π(action | obs)
    value: jax.Array  # [...] V(obs)
    memory: jax.Array | None = None  # [..., S]: a recurrent policy's state after the step


def policy_inputs(stats: RunningStats | None, obs: jax.Array) -> jax.Array:
    """The network's view of raw observations (normalised when `stats` is given)."""
    return obs if stats is None else normalize(stats, obs)


def sample_action(
    network: Network,
    params: jax.Array,
    stats: RunningStats | None,
    obs: jax.Array,
    noise: jax.Array,
    mask: jax.Array | None = None,
    memory: jax.Array | None = None,
) -> ActionSample:
    """A sample for raw observations `obs [..., O]` from pre-drawn `noise` (the
    distribution's `noise_shape`: normals `[..., A]` or Gumbels `[..., n]`), with its
    log-probability and the critic's value; `mask [..., M]`: the legal actions (None: all),
    the only ones it can draw; `memory [..., S]`: a recurrent network's state (None without
    memory), its next state coming back in the sample."""
    out, memory = network.step(params, memory, policy_inputs(stats, obs), mask)
    dist = network.distribution
    action = dist.sample(out.dist, noise)
    return ActionSample(action, dist.log_prob(out.dist, action), out.value, memory)


def _env_action(network: Network, stochastic: bool, params, stats, obs, key, mask, memory):
    """`(action as the env takes it, new memory or None)`: the mode, or a sample drawn from
    `key`, one independent draw per observation."""
    obs = obs.astype(jnp.float32)
    dist = network.distribution
    if stochastic:
        noise = dist.draw_noise(key, obs.shape[:-1])
        sample = sample_action(network, params, stats, obs, noise, mask, memory)
        return dist.to_env(sample.action), sample.memory
    out, memory = network.step(params, memory, policy_inputs(stats, obs), mask)
    return dist.to_env(dist.mode(out.dist)), memory


def make_act(network: Network, stochastic: bool = False) -> ActFn:
    """Returns `act(params, stats, obs [..., O], key, mask=None) -> action`, as the env takes
    it (`mask [..., M]`: the legal actions, the only ones it takes).

    Deterministic acting takes the distribution's mode (and ignores `key`); stochastic acting
    samples with noise drawn from `key`, one independent draw per observation. The action is
    the distribution's `to_env` conversion: clipped and in the space's dtype for a Box, the
    integer action for a Discrete.
    """

    def act(params, stats, obs, key, mask=None):
        return _env_action(network, stochastic, params, stats, obs, key, mask, None)[0]

    return act


def make_recurrent_act(network: Network, stochastic: bool = False):
    """`make_act` for a network with memory: `act(params, stats, obs [..., O], key, mask,
    memory [..., S]) -> (action, new memory)`; the caller carries `memory` from step to step,
    starting each episode from `network.initial_state` (mask None: every action legal)."""

    def act(params, stats, obs, key, mask, memory):
        return _env_action(network, stochastic, params, stats, obs, key, mask, memory)

    return act


def policy_act(network: Network, stochastic: bool = False):
    """The act function a trained policy is evaluated with: `make_recurrent_act` for a
    network with memory, `make_act` otherwise."""
    return (make_recurrent_act if network.recurrent else make_act)(network, stochastic)
