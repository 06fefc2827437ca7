"""Memory: a recurrent cell after the torso, and the unroll that trains it on whole sequences.

With `Config.memory` "gru" or "lstm" the actor-critic carries a state `[..., S]` from step to
step (a GRU's `h`, S = width; an LSTM's `(c, h)` side by side, S = 2 · width, so that every
state is one array): the rollout keeps it in the env carry, zeroes it where an episode ends
(the next observation starts a new one), and stores the state it started from; the update
replays each environment's whole rollout from that stored state (truncated back-propagation
through the rollout, as PureJaxRL's `ppo_rnn.py` and SB3-contrib's `RecurrentPPO` do), with the
state zeroed again wherever an episode began inside it.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

MEMORIES = ("none", "gru", "lstm")


def state_size(memory: str, width: int) -> int:
    """S: the width of a `memory` cell's state over `width` features (0 for "none")."""
    return {"none": 0, "gru": width, "lstm": 2 * width}[memory]


class MemoryCell(nn.Module):
    """One step of a GRU or an LSTM over features `[..., F]`, its state one array `[..., S]`."""

    kind: str
    features: int

    @nn.compact
    def __call__(self, state: jax.Array, x: jax.Array) -> tuple[jax.Array, jax.Array]:
        """Returns `(output [..., features], new state [..., S])`."""
        if self.kind == "gru":
            new, out = nn.GRUCell(self.features, name="gru")(state, x)
            return out, new
        c, h = jnp.split(state, 2, axis=-1)
        (c, h), out = nn.OptimizedLSTMCell(self.features, name="lstm")((c, h), x)
        return out, jnp.concatenate([c, h], axis=-1)


def reset_where(first: jax.Array, state: jax.Array) -> jax.Array:
    """`state [B, S]` with the rows where `first [B]` (an episode starts) zeroed."""
    return jnp.where(first[:, None], jnp.zeros_like(state), state)


def episode_starts(done: jax.Array) -> jax.Array:
    """`first [T, B]`: whether observation t begins an episode inside the rollout (the step
    before it ended one); row 0 is False, the stored initial state already accounting for it."""
    return jnp.concatenate([jnp.zeros_like(done[:1]), done[:-1]], axis=0)


def unroll(network, params, state0, obs, first, mask=None):
    """The network over whole sequences: `NetworkOutput` with leaves `[T, B, ...]`.

    Args:
      network: a recurrent `ppo.networks.Network`.
      state0: `[B, S]`, the state each sequence started from.
      obs: `[T, B, O]` network inputs; first: `[T, B]` bool (`episode_starts`); mask:
        `[T, B, M]` legal actions or None.
    """

    def body(state, inputs):
        obs_t, first_t, mask_t = inputs
        out, state = network.step(params, reset_where(first_t, state), obs_t, mask_t)
        return state, out

    _, outs = jax.lax.scan(body, state0, (obs, first, mask))
    return outs
