"""The actor-critic network (flax) and a factory that exposes it over flat parameters.

The optimizer sees the parameters as one flat float32 vector (`jax.flatten_util`), which makes
gradient clipping and Adam one fused pass over one array instead of one per layer; the
network unravels that vector into flax's tree inside `apply`, which XLA compiles to slices.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

_ACTIVATIONS: dict[str, Callable[[jax.Array], jax.Array]] = {
    "tanh": jnp.tanh,
    "relu": nn.relu,
    "gelu": nn.gelu,
    "elu": nn.elu,
    "silu": nn.silu,
}


def _dense(features: int, gain: float, name: str) -> nn.Dense:
    return nn.Dense(
        features,
        kernel_init=nn.initializers.orthogonal(gain),
        bias_init=nn.initializers.zeros,
        name=name,
    )


class _Torso(nn.Module):
    hidden_sizes: Sequence[int]
    activation: str

    @nn.compact
    def __call__(self, x):
        act = _ACTIVATIONS[self.activation]
        for i, width in enumerate(self.hidden_sizes):
            x = act(_dense(width, np.sqrt(2), f"hidden_{i}")(x))
        return x


class ActorCritic(nn.Module):
    """The article's actor-critic: an MLP torso, a Gaussian policy head and a value head.

    Initialisation follows the article (and CleanRL): hidden layers orthogonal with gain √2,
    the policy mean with gain 0.01, the value head with gain 1, zero biases, log-std 0.
    """

    action_dim: int
    hidden_sizes: Sequence[int] = (64, 64)
    activation: str = "tanh"
    shared_backbone: bool = True

    @nn.compact
    def __call__(self, obs: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        """Args: obs `[..., obs_dim]`. Returns `(mean [..., A], log_std [A], value [...])`."""
        actor_features = _Torso(self.hidden_sizes, self.activation, name="torso")(obs)
        if self.shared_backbone:
            critic_features = actor_features
        else:
            critic_features = _Torso(self.hidden_sizes, self.activation, name="critic_torso")(obs)
        mean = _dense(self.action_dim, 0.01, "policy_mean")(actor_features)
        log_std = self.param("log_std", nn.initializers.zeros, (self.action_dim,))
        value = _dense(1, 1.0, "value")(critic_features)[..., 0]
        return mean, log_std, value


class NetworkOutput(NamedTuple):
    mean: jax.Array  # [..., A]
    log_std: jax.Array  # [A]
    value: jax.Array  # [...]


@dataclasses.dataclass(frozen=True)
class Network:
    """`init(key) -> flat params [P]` and `apply(flat params, obs [..., O]) -> NetworkOutput`."""

    module: ActorCritic
    obs_dim: int
    unravel: Callable[[jax.Array], dict]

    def init(self, key: jax.Array) -> jax.Array:
        variables = self.module.init(key, jnp.zeros((1, self.obs_dim), jnp.float32))
        flat, _ = ravel_pytree(variables["params"])
        return flat

    def apply(self, flat_params: jax.Array, obs: jax.Array) -> NetworkOutput:
        params = self.unravel(flat_params)
        return NetworkOutput(*self.module.apply({"params": params}, obs))


def make_network(
    obs_dim: int,
    action_dim: int,
    hidden_sizes: Sequence[int] = (64, 64),
    activation: str = "tanh",
    shared_backbone: bool = True,
) -> Network:
    """Builds the actor-critic and the flat-parameter view of it."""
    module = ActorCritic(action_dim, tuple(hidden_sizes), activation, shared_backbone)
    shapes = jax.eval_shape(
        lambda: module.init(jax.random.key(0), jnp.zeros((1, obs_dim), jnp.float32))
    )
    template = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), shapes["params"])
    _, unravel = ravel_pytree(template)
    return Network(module=module, obs_dim=obs_dim, unravel=unravel)
