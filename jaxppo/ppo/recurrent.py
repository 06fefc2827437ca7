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
    def __call__(
        self, state: jax.Array, x: jax.Array, first: jax.Array | None = None
    ) -> tuple[jax.Array, jax.Array]:
        """Returns `(new state [..., S], output [..., features])`, a scan's carry then output;
        `first [...]` (an episode starts here) zeroes the state before the step."""
        if first is not None:
            state = reset_where(first, state)
        if self.kind == "gru":
            return nn.GRUCell(self.features, name="gru")(state, x)
        c, h = jnp.split(state, 2, axis=-1)
        (c, h), out = nn.OptimizedLSTMCell(self.features, name="lstm")((c, h), x)
        return jnp.concatenate([c, h], axis=-1), out


# The cell over a leading time axis, its parameters shared by every step (the same tree as
# one cell's): how a sequence is replayed with only the cell inside the loop.
SequenceCell = nn.scan(MemoryCell, variable_broadcast="params", split_rngs={"params": False})


def reset_where(first: jax.Array, state: jax.Array) -> jax.Array:
    """`state [..., S]` with the rows where `first [...]` (an episode starts) zeroed."""
    return jnp.where(first[..., None], jnp.zeros_like(state), state)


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
    return network.sequence(params, state0, obs, first, mask)
