"""Running mean and variance of observations (Chan et al.'s parallel update)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class RunningStats:
    mean: jax.Array  # [O]
    var: jax.Array  # [O]
    count: jax.Array  # [] float32, samples seen (starts at a tiny epsilon, as gymnasium's)


def init_stats(dim: int) -> RunningStats:
    return RunningStats(
        mean=jnp.zeros((dim,), jnp.float32),
        var=jnp.ones((dim,), jnp.float32),
        count=jnp.asarray(1e-4, jnp.float32),
    )


def update_stats(stats: RunningStats, batch: jax.Array) -> RunningStats:
    """Merges a batch `[..., O]` into the running moments."""
    batch = batch.reshape(-1, stats.mean.shape[0])
    batch_mean = batch.mean(axis=0)
    batch_var = batch.var(axis=0)
    batch_count = jnp.asarray(batch.shape[0], jnp.float32)
    total = stats.count + batch_count
    delta = batch_mean - stats.mean
    mean = stats.mean + delta * batch_count / total
    m2 = (
        stats.var * stats.count
        + batch_var * batch_count
        + delta**2 * stats.count * batch_count / total
    )
    return RunningStats(mean=mean, var=m2 / total, count=total)


def normalize(stats: RunningStats, obs: jax.Array, clip: float = 10.0) -> jax.Array:
    """`clip((obs − mean) / sqrt(var + 1e-8), ±clip)`, for `obs [..., O]`."""
    return jnp.clip((obs - stats.mean) * jax.lax.rsqrt(stats.var + 1e-8), -clip, clip)
