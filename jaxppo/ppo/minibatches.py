"""An update's samples and their minibatches: shuffled transitions, or whole env sequences.

Without memory a sample is one transition: the rollout's `[T, B]` is flattened to `[T · B]`
and every epoch shuffles it. With memory (`ppo.recurrent`) a sample is one environment's whole
rollout `[T]` with the state it started from, so the network can be replayed through it: every
epoch shuffles the `B` environments, and a minibatch is `minibatch_size / T` of them.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxppo.config import Config
from jaxppo.ppo.losses import Minibatch
from jaxppo.ppo.placement import split
from jaxppo.ppo.recurrent import episode_starts
from jaxppo.ppo.rollout import Transition


def rollout_samples(
    config: Config, obs: jax.Array, traj: Transition, adv, memory: jax.Array | None
) -> Minibatch:
    """The update's samples: `obs [T, B, O]` (the network's inputs), the rollout's actions,
    log-probs and masks, GAE's advantages and targets; flattened to `[T · B, ...]` without
    memory, kept `[T, B, ...]` with it, beside `memory [B, S]` (each env's state at the
    rollout's start) and `first [T, B]`."""
    if memory is None:
        flat = lambda x: x.reshape((config.batch_size,) + x.shape[2:])  # noqa: E731
    else:
        flat = lambda x: x  # noqa: E731
    done = jnp.logical_or(traj.terminated, traj.truncated)
    return Minibatch(
        obs=flat(obs),
        action=flat(traj.action),
        log_prob=flat(traj.log_prob),
        advantage=flat(adv.advantages),
        target=flat(adv.targets),
        action_mask=None if traj.action_mask is None else flat(traj.action_mask),
        memory=memory,
        first=None if memory is None else episode_starts(done),
    )


def epoch_minibatches(key: jax.Array, samples: Minibatch, config: Config) -> Minibatch:
    """Every epoch's minibatches, `[num_epochs * num_minibatches, ...]` (each `[minibatch_size,
    ...]`, or `[T, minibatch_size / T, ...]` of whole sequences with memory).

    One permutation per epoch, all drawn in one batched call, and one gather for the lot: on
    a CPU the per-epoch sort and gather were a tenth of the update when done epoch by epoch.
    """
    sequences = samples.memory is not None
    count = config.num_envs if sequences else config.batch_size
    keys = jax.random.split(key, config.num_epochs)
    perms = jax.vmap(lambda k: jax.random.permutation(k, count))(keys)
    order = perms.reshape(-1)  # epoch-major: epoch e's minibatches are contiguous
    steps = config.num_epochs * config.num_minibatches
    if not sequences:  # data parallel: each device takes its share of every minibatch
        batches = jax.tree_util.tree_map(
            lambda x: jnp.take(x, order, axis=0).reshape((steps, -1) + x.shape[1:]), samples
        )
        return split(config, batches, axis=1)

    def in_time(x):  # [T, B, ...] -> [steps, T, B / minibatches, ...]
        x = jnp.take(x, order, axis=1).reshape((x.shape[0], steps, -1) + x.shape[2:])
        return jnp.moveaxis(x, 1, 0)

    memory = jnp.take(samples.memory, order, axis=0).reshape((steps, -1) + samples.memory.shape[1:])
    batches = split(config, jax.tree_util.tree_map(in_time, samples._replace(memory=None)), axis=2)
    return batches._replace(memory=split(config, memory, axis=1))
