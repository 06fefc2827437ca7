"""The PPO loss (Schulman et al. 2017): clipped surrogate, value regression, entropy bonus."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxppo.config import HyperParams
from jaxppo.ppo.networks import Network
from jaxppo.ppo.recurrent import unroll


class Minibatch(NamedTuple):
    """One minibatch of rollout samples, `[N, ...]`."""

    obs: jax.Array  # [N, O] network inputs (already normalised, if normalising)
    action: jax.Array  # [N, *action_shape] the sampled actions (a Box's unclipped)
    log_prob: jax.Array  # [N] log π_old(a|s)
    advantage: jax.Array  # [N] GAE advantages (not yet normalised)
    target: jax.Array  # [N] value targets
    action_mask: jax.Array | None = None  # [N, M] bool, the legal actions the rollout saw
    # With memory (`ppo.minibatches`) the fields above are `[T, b, ...]`, whole sequences:
    memory: jax.Array | None = None  # [b, S] each sequence's state at its first step
    first: jax.Array | None = None  # [T, b] bool: an episode starts at step t


class LossTerms(NamedTuple):
    """The loss's parts, averaged over the minibatch."""

    policy_loss: jax.Array
    value_loss: jax.Array
    entropy: jax.Array
    approx_kl: jax.Array
    clip_frac: jax.Array


def clipped_surrogate_loss(ratio: jax.Array, advantage: jax.Array, clip_eps) -> jax.Array:
    """Per-sample `-min(ρ A, clip(ρ, 1 − ε, 1 + ε) A)`, the negated PPO-clip objective.

    Args: ratio `[N]` = π(a|s) / π_old(a|s); advantage `[N]`. Returns `[N]`.
    """
    clipped = jnp.clip(ratio, 1.0 - clip_eps, 1.0 + clip_eps)
    return jnp.maximum(-advantage * ratio, -advantage * clipped)


def normalize_advantages(advantage: jax.Array) -> jax.Array:
    """Zero mean, unit std per minibatch (std with 1e-8 guard, as the article)."""
    return (advantage - advantage.mean()) / (advantage.std() + 1e-8)


def ppo_loss(
    params: jax.Array, network: Network, batch: Minibatch, hparams: HyperParams
) -> tuple[jax.Array, LossTerms]:
    """`L = L_clip + vf_coef · ½ mean((V − target)²) − ent_coef · H`.

    Returns `(loss [], LossTerms)`; differentiate with `has_aux=True`.
    """
    # The rollout's masks: the new policy's log-probs are over the actions it could draw.
    if batch.memory is None:
        out = network.apply(params, batch.obs, batch.action_mask)
    else:  # replayed through each sequence from its stored state; every term is a mean
        out = unroll(network, params, batch.memory, batch.obs, batch.first, batch.action_mask)
    dist = network.distribution
    log_prob = dist.log_prob(out.dist, batch.action)
    log_ratio = log_prob - batch.log_prob
    ratio = jnp.exp(log_ratio)
    advantage = normalize_advantages(batch.advantage)

    policy_loss = clipped_surrogate_loss(ratio, advantage, hparams.clip_eps).mean()
    value_loss = 0.5 * jnp.mean(jnp.square(out.value - batch.target))
    # A Gaussian's std is state-independent (one entropy for all); a categorical's varies.
    entropy = jnp.mean(dist.entropy(out.dist))
    loss = policy_loss + hparams.vf_coef * value_loss - hparams.ent_coef * entropy

    terms = LossTerms(
        policy_loss=policy_loss,
        value_loss=value_loss,
        entropy=entropy,
        # The low-variance estimator E[(ρ − 1) − log ρ] of KL(π_old ‖ π) (Schulman's blog).
        approx_kl=jax.lax.stop_gradient(jnp.mean((ratio - 1.0) - log_ratio)),
        clip_frac=jax.lax.stop_gradient(jnp.mean(jnp.abs(ratio - 1.0) > hparams.clip_eps)),
    )
    return loss, terms
