"""The actor-critic network (flax) and a factory that exposes it over flat parameters.

The optimizer sees the parameters as one flat float32 vector (`jax.flatten_util`), which makes
gradient clipping and Adam one fused pass over one array instead of one per layer; the
network unravels that vector into flax's tree inside `apply`, which XLA compiles to slices.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from jaxppo.ppo.distributions import ActionDistribution, DistParams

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
    """The article's actor-critic: an MLP torso, a policy head and a value head.

    The policy head has `head_size` outputs (a Gaussian's mean, or a categorical's logits),
    plus `log_std_size` state-independent log-std parameters (0 for a categorical).
    Initialisation follows the article (and CleanRL): hidden layers orthogonal with gain √2,
    the policy head with gain 0.01, the value head with gain 1, zero biases, log-std 0.
    """

    head_size: int
    log_std_size: int
    hidden_sizes: Sequence[int] = (64, 64)
    activation: str = "tanh"
    shared_backbone: bool = True

    @nn.compact
    def __call__(self, obs: jax.Array) -> tuple[jax.Array, jax.Array | None, jax.Array]:
        """Args: obs `[..., obs_dim]`. Returns `(head [..., H], log_std [A] or None, value
        [...])`."""
        actor_features = _Torso(self.hidden_sizes, self.activation, name="torso")(obs)
        if self.shared_backbone:
            critic_features = actor_features
        else:
            critic_features = _Torso(self.hidden_sizes, self.activation, name="critic_torso")(obs)
        # The Gaussian keeps the names (and so the flat layout) of jaxppo's first network.
        head_name = "policy_mean" if self.log_std_size else "policy_logits"
        head = _dense(self.head_size, 0.01, head_name)(actor_features)
        log_std = None
        if self.log_std_size:
            log_std = self.param("log_std", nn.initializers.zeros, (self.log_std_size,))
        value = _dense(1, 1.0, "value")(critic_features)[..., 0]
        return head, log_std, value


class NetworkOutput(NamedTuple):
    dist: DistParams  # the policy's distribution parameters for `[...]` observations
    value: jax.Array  # [...]


@dataclasses.dataclass(frozen=True)
class Network:
    """`init(key) -> flat params [P]` and `apply(flat params, obs [..., O]) -> NetworkOutput`;
    `distribution` is the action distribution its policy head parameterises."""

    module: ActorCritic
    obs_dim: int
    distribution: ActionDistribution
    unravel: Callable[[jax.Array], dict]

    def init(self, key: jax.Array) -> jax.Array:
        variables = self.module.init(key, jnp.zeros((1, self.obs_dim), jnp.float32))
        flat, _ = ravel_pytree(variables["params"])
        return flat

    def apply(
        self, flat_params: jax.Array, obs: jax.Array, mask: jax.Array | None = None
    ) -> NetworkOutput:
        """Args: obs `[..., O]`; mask `[..., M]` bool, the legal actions (None: all). The
        distribution's parameters come back masked (`ActionDistribution.masked`)."""
        params = self.unravel(flat_params)
        head, log_std, value = self.module.apply({"params": params}, obs)
        dist = DistParams(head, log_std)
        if mask is not None:
            dist = self.distribution.masked(dist, mask)
        return NetworkOutput(dist, value)


def make_network(
    obs_dim: int,
    distribution: ActionDistribution,
    hidden_sizes: Sequence[int] = (64, 64),
    activation: str = "tanh",
    shared_backbone: bool = True,
) -> Network:
    """Builds the actor-critic for `distribution` and the flat-parameter view of it."""
    module = ActorCritic(
        distribution.head_size,
        distribution.log_std_size,
        tuple(hidden_sizes),
        activation,
        shared_backbone,
    )
    shapes = jax.eval_shape(
        lambda: module.init(jax.random.key(0), jnp.zeros((1, obs_dim), jnp.float32))
    )
    return Network(
        module=module, obs_dim=obs_dim, distribution=distribution, unravel=_unravel_of(shapes)
    )


def _unravel_of(shapes) -> Callable[[jax.Array], Any]:
    """`ravel_pytree`'s unravel for parameters of these shapes, found by tracing it abstractly:
    the function depends on the shapes alone, and raveling concrete zeros would compile a
    small program for every leaf before the run's."""
    found = []

    def ravel(params):
        flat, unravel = ravel_pytree(params)
        found.append(unravel)
        return flat

    jax.eval_shape(ravel, shapes["params"])
    return found[0]
