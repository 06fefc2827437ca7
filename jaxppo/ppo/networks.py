"""The actor-critic network (flax) and a factory that exposes it over flat parameters.

The optimizer sees the parameters as one flat float32 vector (`jax.flatten_util`), which makes
gradient clipping and Adam one fused pass over one array instead of one per layer; the
network unravels that vector into flax's tree inside `apply`, which XLA compiles to slices.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from jaxppo.errors import ConfigError
from jaxppo.ppo.distributions import ActionDistribution, DistParams
from jaxppo.ppo.recurrent import MemoryCell, SequenceCell, state_size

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


# The convolution a grid observation passes through first: MinAtar's baseline network (Young
# and Tian 2019), 16 filters of 3 x 3, stride 1, no padding, ReLU, then flattened.
CONV_FEATURES = 16
CONV_KERNEL = 3


def conv_output_size(grid: tuple[int, ...]) -> int:
    """Features per observation after the convolution of an `(H, W, C)` grid."""
    height, width, _ = grid
    return (height - CONV_KERNEL + 1) * (width - CONV_KERNEL + 1) * CONV_FEATURES


def _patches(x: jax.Array, grid: tuple[int, ...]) -> jax.Array:
    """Every `CONV_KERNEL`-square patch of the grids `x [..., H * W * C]`, `[..., H', W', k *
    k * C]` (H' = H - k + 1): a convolution with no padding is then one dense layer over the
    last axis. Written as static slices and one matmul because XLA's CPU convolution (and
    its gradient) over a few channels is many times slower than the same arithmetic as a
    dot."""
    height, width, _ = grid
    x = x.reshape((*x.shape[:-1], *grid))
    k = CONV_KERNEL
    rows, cols = height - k + 1, width - k + 1
    views = [x[..., i : i + rows, j : j + cols, :] for i in range(k) for j in range(k)]
    return jnp.concatenate(views, axis=-1)


class _Torso(nn.Module):
    hidden_sizes: Sequence[int]
    activation: str
    grid: tuple[int, ...] | None = None  # (H, W, C): read the observation as that grid first

    @nn.compact
    def __call__(self, x):
        if self.grid is not None:
            x = nn.relu(_dense(CONV_FEATURES, np.sqrt(2), "conv")(_patches(x, self.grid)))
            x = x.reshape((*x.shape[:-3], -1))  # [..., H', W', F] -> [..., H' * W' * F]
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
    grid: tuple[int, ...] | None = None  # a CNN torso's (H, W, C); None: an MLP alone
    memory: str = "none"  # "gru" or "lstm": a recurrent cell after the (shared) torso

    @nn.compact
    def __call__(
        self, obs: jax.Array, state: jax.Array | None = None, first: jax.Array | None = None
    ):
        """Args: obs `[..., obs_dim]`; state `[..., S]`, a recurrent cell's (None without one);
        first `[T, B]` bool: obs is then `[T, B, obs_dim]`, whole sequences from `state
        [B, S]`, the state zeroed where an episode begins. Returns `(head [..., H], log_std
        [A] or None, value [...], new state or None)`."""
        torso = functools.partial(_Torso, self.hidden_sizes, self.activation, self.grid)
        # Over a sequence the torso and the heads see every step at once; only the cell loops.
        actor_features = torso(name="torso")(obs)
        if self.memory != "none":
            width = self.hidden_sizes[-1]
            if first is None:
                state, actor_features = MemoryCell(self.memory, width, name="memory")(
                    state, actor_features
                )
            else:
                state, actor_features = SequenceCell(self.memory, width, name="memory")(
                    state, actor_features, first
                )
        if self.shared_backbone:
            critic_features = actor_features
        else:
            critic_features = torso(name="critic_torso")(obs)
        # The Gaussian keeps the names (and so the flat layout) of jaxppo's first network.
        head_name = "policy_mean" if self.log_std_size else "policy_logits"
        head = _dense(self.head_size, 0.01, head_name)(actor_features)
        log_std = None
        if self.log_std_size:
            log_std = self.param("log_std", nn.initializers.zeros, (self.log_std_size,))
        value = _dense(1, 1.0, "value")(critic_features)[..., 0]
        return head, log_std, value, state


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

    @property
    def state_size(self) -> int:
        """S, the width of the recurrent state (0 for a network without memory)."""
        return state_size(self.module.memory, self.module.hidden_sizes[-1])

    @property
    def recurrent(self) -> bool:
        return self.state_size > 0

    def initial_state(self, batch: tuple[int, ...]) -> jax.Array | None:
        """The state an episode starts from, zeros `[*batch, S]` (None without memory)."""
        return jnp.zeros((*batch, self.state_size), jnp.float32) if self.recurrent else None

    def init(self, key: jax.Array) -> jax.Array:
        obs = jnp.zeros((1, self.obs_dim), jnp.float32)
        variables = self.module.init(key, obs, self.initial_state((1,)))
        flat, _ = ravel_pytree(variables["params"])
        return flat

    def step(
        self,
        flat_params: jax.Array,
        state: jax.Array | None,
        obs: jax.Array,
        mask: jax.Array | None = None,
    ) -> tuple[NetworkOutput, jax.Array | None]:
        """One step: `(NetworkOutput [...], new state [..., S] or None)` for obs `[..., O]`
        and the recurrent `state [..., S]` (None without memory); mask `[..., M]` bool, the
        legal actions (None: all), comes back applied (`ActionDistribution.masked`)."""
        head, log_std, value, state = self.module.apply(
            {"params": self.unravel(flat_params)}, obs, state
        )
        return self._output(head, log_std, value, mask), state

    def sequence(
        self,
        flat_params: jax.Array,
        state: jax.Array,
        obs: jax.Array,
        first: jax.Array,
        mask: jax.Array | None = None,
    ) -> NetworkOutput:
        """`step` over whole sequences: `NetworkOutput [T, B]` for obs `[T, B, O]` from the
        recurrent `state [B, S]`, zeroed where `first [T, B]`; mask `[T, B, M]` or None."""
        head, log_std, value, _ = self.module.apply(
            {"params": self.unravel(flat_params)}, obs, state, first
        )
        return self._output(head, log_std, value, mask)

    def _output(self, head, log_std, value, mask) -> NetworkOutput:
        dist = DistParams(head, log_std)
        if mask is not None:
            dist = self.distribution.masked(dist, mask)
        return NetworkOutput(dist, value)

    def apply(
        self, flat_params: jax.Array, obs: jax.Array, mask: jax.Array | None = None
    ) -> NetworkOutput:
        """`step` of a network without memory: `NetworkOutput [...]` for obs `[..., O]`."""
        return self.step(flat_params, None, obs, mask)[0]


def make_network(
    obs_dim: int,
    distribution: ActionDistribution,
    hidden_sizes: Sequence[int] = (64, 64),
    activation: str = "tanh",
    shared_backbone: bool = True,
    grid: tuple[int, ...] | None = None,
    memory: str = "none",
) -> Network:
    """Builds the actor-critic for `distribution` and the flat-parameter view of it; `grid`
    `(H, W, C)` puts a convolution over observations `[H * W * C]` before the hidden
    layers; `memory` "gru" or "lstm" a recurrent cell after them (`ppo.recurrent`)."""
    if grid is not None and int(np.prod(grid)) != obs_dim:
        raise ValueError(f"a grid of {grid} is not an observation of {obs_dim}")
    module = ActorCritic(
        distribution.head_size,
        distribution.log_std_size,
        tuple(hidden_sizes),
        activation,
        shared_backbone,
        None if grid is None else tuple(grid),
        memory,
    )
    width = state_size(memory, tuple(hidden_sizes)[-1])
    state = jnp.zeros((1, width), jnp.float32) if width else None
    shapes = jax.eval_shape(
        lambda: module.init(jax.random.key(0), jnp.zeros((1, obs_dim), jnp.float32), state)
    )
    return Network(
        module=module, obs_dim=obs_dim, distribution=distribution, unravel=_unravel_of(shapes)
    )


def torso_grid(torso: str, env) -> tuple[int, ...] | None:
    """The grid a run's CNN torso reads (`Config.torso`): the env's `observation_grid` for
    "cnn", and for "auto" when the env has one; None for "mlp". ConfigError (one line) for
    "cnn" on an env whose observations are a plain vector."""
    grid = env.observation_grid
    if torso == "cnn" and grid is None:
        raise ConfigError(
            f"torso: cnn reads grid observations; {env.id}'s are a plain vector (torso mlp)"
        )
    return None if torso == "mlp" else grid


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
