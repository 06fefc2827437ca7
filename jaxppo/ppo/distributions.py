"""Action distributions, chosen by the action space: what the trainer needs of a policy head.

`distribution_for(space)` returns a `Gaussian` for a `Box`, a `Categorical` for a `Discrete`
and a `MultiCategorical` (one categorical per dimension) for a `MultiDiscrete` (the roles of
brax's `ParametricDistribution` and Stable-Baselines3's `make_proba_distribution`). Each
says how big the network's head is, what noise a rollout draws *before* its scan (so jaxppo's
and gymnasium's backends consume the same random numbers and stay bit-aligned), how a sample
is made from that noise, and its log-probability, entropy, mode and conversion to what the
env takes.

The network's policy output is `DistParams(head [..., H], log_std [A] or None)`: a Gaussian's
mean with its state-independent log-std, or a categorical's logits.

An env may say which actions are legal (`Environment.action_mask`, gymnasium's
`info["action_mask"]`): a categorical's `masked(dist, mask [..., M])` returns the same
parameters with every illegal logit pushed to `MASKED_LOGIT`, so its sample, mode, log-prob
and entropy are all over the legal actions alone (an illegal action's probability is exactly
0 in float32). A Gaussian takes no mask (`mask_size` 0).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxppo.envs.spaces import Box, Discrete, MultiDiscrete, Space

_LOG_2PI = float(np.log(2 * np.pi))
# An illegal action's logit: finite, so `p log p` is 0 rather than NaN, and far enough below
# any logit plus any float32 Gumbel (at most about 17) that it is never the argmax.
MASKED_LOGIT = -1e9


class DistParams(NamedTuple):
    """The policy head's output for a batch of observations `[...]`."""

    head: jax.Array  # [..., H]: the Gaussian's mean (H = A) or the categorical's logits (H = n)
    log_std: jax.Array | None  # [A]: the Gaussian's state-independent log-std; None otherwise


def gaussian_log_prob(x: jax.Array, mean: jax.Array, log_std: jax.Array) -> jax.Array:
    """log N(x; mean, exp(log_std)²), summed over the last (action) axis.

    Args: x, mean `[..., A]`; log_std `[A]` or `[..., A]`. Returns `[...]`.
    """
    z = (x - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * z * z - log_std - 0.5 * _LOG_2PI, axis=-1)


def gaussian_entropy(log_std: jax.Array) -> jax.Array:
    """Entropy of the diagonal Gaussian, `sum(log_std + ½ log(2πe))` over the last axis."""
    return jnp.sum(log_std + 0.5 * (_LOG_2PI + 1.0), axis=-1)


@dataclasses.dataclass(frozen=True)
class Gaussian:
    """A diagonal Gaussian over a `Box` of shape `[A]`, with a state-independent log-std.

    Training keeps the *unclipped* sample (its log-probability is exact); `to_env` clips it to
    the box and casts it to the space's dtype, as gymnasium's float32 `Box` hands actions over.
    """

    space: Box

    @property
    def action_dim(self) -> int:
        return int(self.space.shape[0])

    @property
    def head_size(self) -> int:
        return self.action_dim

    @property
    def log_std_size(self) -> int:
        return self.action_dim

    @property
    def mask_size(self) -> int:
        return 0

    @property
    def action_shape(self) -> tuple[int, ...]:
        return (self.action_dim,)

    @property
    def action_dtype(self) -> jnp.dtype:
        """The dtype of stored (unclipped) samples."""
        return jnp.dtype(jnp.float32)

    def noise_shape(self, batch: tuple[int, ...]) -> tuple[int, ...]:
        return (*batch, self.action_dim)

    def draw_noise(self, key: jax.Array, batch: tuple[int, ...]) -> jax.Array:
        """Standard normals `[*batch, A]`."""
        return jax.random.normal(key, self.noise_shape(batch))

    def sample(self, dist: DistParams, noise: jax.Array) -> jax.Array:
        """`mean + std · ε`, `[..., A]` (unclipped)."""
        return dist.head + jnp.exp(dist.log_std) * noise

    def log_prob(self, dist: DistParams, action: jax.Array) -> jax.Array:
        return gaussian_log_prob(action, dist.head, dist.log_std)

    def entropy(self, dist: DistParams) -> jax.Array:
        """`[]`: the std is state-independent, so every sample has the same entropy."""
        return gaussian_entropy(dist.log_std)

    def mode(self, dist: DistParams) -> jax.Array:
        return dist.head

    def to_env(self, action: jax.Array) -> jax.Array:
        """Clipped to the box, in the space's dtype (float32 even when x64 makes noise float64)."""
        low, high = jnp.asarray(self.space.low), jnp.asarray(self.space.high)
        return jnp.clip(action, low, high).astype(self.space.dtype)


@dataclasses.dataclass(frozen=True)
class Categorical:
    """A categorical over a `Discrete(n, start)` space, parameterised by logits `[..., n]`.

    Sampling is the Gumbel-max trick, `argmax(logits + g)` with standard Gumbel noise `g
    [..., n]` drawn before the rollout's scan: an exact draw from softmax(logits) that, like
    the Gaussian's `mean + std·ε`, is a pure function of pre-drawn noise. Samples are indices
    in `[0, n)` (int32); `to_env` adds the space's `start`.
    """

    space: Discrete

    @property
    def head_size(self) -> int:
        return self.space.n

    @property
    def log_std_size(self) -> int:
        return 0

    @property
    def mask_size(self) -> int:
        return self.space.n

    @property
    def action_shape(self) -> tuple[int, ...]:
        return ()

    @property
    def action_dtype(self) -> jnp.dtype:
        return jnp.dtype(jnp.int32)

    def noise_shape(self, batch: tuple[int, ...]) -> tuple[int, ...]:
        return (*batch, self.space.n)

    def draw_noise(self, key: jax.Array, batch: tuple[int, ...]) -> jax.Array:
        """Standard Gumbels `[*batch, n]`."""
        return jax.random.gumbel(key, self.noise_shape(batch))

    def sample(self, dist: DistParams, noise: jax.Array) -> jax.Array:
        """`argmax(logits + g)`, `[...]` int32 indices."""
        return jnp.argmax(dist.head + noise, axis=-1).astype(jnp.int32)

    def log_prob(self, dist: DistParams, action: jax.Array) -> jax.Array:
        """`log softmax(logits)[action]`, `[...]`."""
        log_p = jax.nn.log_softmax(dist.head, axis=-1)
        return jnp.take_along_axis(log_p, action[..., None].astype(jnp.int32), axis=-1)[..., 0]

    def entropy(self, dist: DistParams) -> jax.Array:
        """`-Σ p log p` per observation, `[...]`."""
        log_p = jax.nn.log_softmax(dist.head, axis=-1)
        return -jnp.sum(jnp.exp(log_p) * log_p, axis=-1)

    def mode(self, dist: DistParams) -> jax.Array:
        return jnp.argmax(dist.head, axis=-1).astype(jnp.int32)

    def masked(self, dist: DistParams, mask: jax.Array) -> DistParams:
        """The logits with every action where `mask [..., n]` is False made impossible; a row
        with no legal action at all is left unmasked (there is nothing else to choose)."""
        return DistParams(masked_logits(dist.head, mask), None)

    def to_env(self, action: jax.Array) -> jax.Array:
        """The env's integer action: index + `start` (int32 inside jit; the gymnasium side
        hands it over as `np.int64`, as gymnasium's own `Discrete.sample` does)."""
        return action.astype(jnp.int32) + self.space.start


def masked_logits(logits: jax.Array, mask: jax.Array) -> jax.Array:
    """`logits [..., n]` with `MASKED_LOGIT` where `mask [..., n]` is False, unless no entry
    of the row is True."""
    mask = jnp.asarray(mask, bool)
    mask = mask | ~jnp.any(mask, axis=-1, keepdims=True)
    return jnp.where(mask, logits, jnp.asarray(MASKED_LOGIT, logits.dtype))


@dataclasses.dataclass(frozen=True)
class MultiCategorical:
    """Independent categoricals over a `MultiDiscrete(nvec)`: logits `[..., Σ nvec]`, dimension
    `i` owning the `nvec[i]` entries after those of the dimensions before it.

    Each dimension samples by Gumbel-max from its own slice of the pre-drawn Gumbels `[...,
    Σ nvec]`; the log-probability and the entropy are sums over the dimensions (the factored
    policy of Stable-Baselines3's `MultiCategoricalDistribution`). A mask is `[..., Σ nvec]`
    in the same layout, as gymnasium's `MultiDiscrete.sample(mask=...)` takes one per
    dimension. Samples are indices `[..., D]` int32; `to_env` adds the space's `start`.
    """

    space: MultiDiscrete

    @property
    def head_size(self) -> int:
        return sum(self.space.nvec)

    @property
    def log_std_size(self) -> int:
        return 0

    @property
    def mask_size(self) -> int:
        return self.head_size

    @property
    def action_shape(self) -> tuple[int, ...]:
        return (len(self.space.nvec),)

    @property
    def action_dtype(self) -> jnp.dtype:
        return jnp.dtype(jnp.int32)

    def _slices(self, x: jax.Array) -> list[jax.Array]:
        """`x [..., Σ nvec]` cut into one `[..., nvec[i]]` per dimension (static slices)."""
        ends = np.cumsum(self.space.nvec)
        return [x[..., end - n : end] for n, end in zip(self.space.nvec, ends, strict=True)]

    def noise_shape(self, batch: tuple[int, ...]) -> tuple[int, ...]:
        return (*batch, self.head_size)

    def draw_noise(self, key: jax.Array, batch: tuple[int, ...]) -> jax.Array:
        """Standard Gumbels `[*batch, Σ nvec]`."""
        return jax.random.gumbel(key, self.noise_shape(batch))

    def sample(self, dist: DistParams, noise: jax.Array) -> jax.Array:
        """Each dimension's `argmax(logits_i + g_i)`, `[..., D]` int32."""
        return self.mode(DistParams(dist.head + noise, None))

    def log_prob(self, dist: DistParams, action: jax.Array) -> jax.Array:
        """`Σ_i log softmax(logits_i)[action_i]`, `[...]`."""
        total = 0.0
        for i, logits in enumerate(self._slices(dist.head)):
            log_p = jax.nn.log_softmax(logits, axis=-1)
            index = action[..., i, None].astype(jnp.int32)
            total = total + jnp.take_along_axis(log_p, index, axis=-1)[..., 0]
        return total

    def entropy(self, dist: DistParams) -> jax.Array:
        """`Σ_i -Σ p_i log p_i`, `[...]`."""
        total = 0.0
        for logits in self._slices(dist.head):
            log_p = jax.nn.log_softmax(logits, axis=-1)
            total = total - jnp.sum(jnp.exp(log_p) * log_p, axis=-1)
        return total

    def mode(self, dist: DistParams) -> jax.Array:
        modes = [jnp.argmax(logits, axis=-1) for logits in self._slices(dist.head)]
        return jnp.stack(modes, axis=-1).astype(jnp.int32)

    def masked(self, dist: DistParams, mask: jax.Array) -> DistParams:
        """Each dimension masked on its own slice of `mask [..., Σ nvec]` (see
        `Categorical.masked`)."""
        parts = zip(self._slices(dist.head), self._slices(mask), strict=True)
        return DistParams(jnp.concatenate([masked_logits(h, m) for h, m in parts], -1), None)

    def to_env(self, action: jax.Array) -> jax.Array:
        """The env's integers `[..., D]`: indices + `start` (int32 inside jit; the gymnasium
        side hands them over in the space's dtype, int64 or MultiBinary's int8)."""
        return action.astype(jnp.int32) + jnp.asarray(self.space.start, jnp.int32)


ActionDistribution = Gaussian | Categorical | MultiCategorical


def distribution_for(space: Space) -> ActionDistribution:
    """The action distribution for an env's action space.

    Raises:
      ValueError: for a space jaxppo has no distribution for.
    """
    if isinstance(space, Box):
        if len(space.shape) != 1:
            raise ValueError(f"a Box action space must be one-dimensional, got shape {space.shape}")
        return Gaussian(space)
    if isinstance(space, Discrete):
        return Categorical(space)
    if isinstance(space, MultiDiscrete):
        return MultiCategorical(space)
    raise ValueError(f"no action distribution for {space!r}")
