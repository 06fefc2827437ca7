"""The optimizer of every update: global-norm clipping, then Adam, with the run's
learning-rate schedule (constant, or annealed linearly to 0 over the run's gradient steps)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax

from jaxppo.config import Config, HyperParams

ADAM_EPS = 1e-5


def grad_steps_per_update(config: Config) -> int:
    return config.num_epochs * config.num_minibatches


def learning_rate(config: Config, hparams: HyperParams, grad_step: jax.Array) -> jax.Array:
    """The learning rate at a gradient step: constant, or linear from `lr` to 0 over the run's
    `num_updates * num_epochs * num_minibatches` gradient steps (`optax.linear_schedule`, built
    from the possibly traced `hparams.lr`)."""
    if not config.anneal_lr:
        return jnp.asarray(hparams.lr, jnp.float32)
    total = config.num_updates * grad_steps_per_update(config)
    return optax.linear_schedule(init_value=hparams.lr, end_value=0.0, transition_steps=total)(
        grad_step
    )


def make_optimizer(config: Config, hparams: HyperParams) -> optax.GradientTransformation:
    """Global-norm clipping, then Adam (eps 1e-5) with the run's learning-rate schedule.

    Built from (possibly traced) hyperparameters each time it is needed; its state layout
    does not depend on their values.
    """
    return optax.chain(
        optax.clip_by_global_norm(hparams.max_grad_norm),
        optax.scale_by_adam(eps=ADAM_EPS),
        optax.scale_by_learning_rate(lambda step: learning_rate(config, hparams, step)),
    )
