"""CartPole-v1 seen through position and angle only: a task that needs memory.

popgym's StatelessCartPole: CartPole-v1's dynamics, rewards, thresholds and 500-step time
limit, unchanged (`envs.cartpole`), with the observation cut to `[x, θ]`. The velocities must
be inferred from successive observations, so a policy without memory sees too little to
balance the pole for long; a recurrent one can. Its gymnasium twin is CartPole-v1 behind the
same cut (`reference.twins.stateless_cartpole`).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from jaxppo.envs.cartpole import CartPole, CartPoleParams, CartPoleState
from jaxppo.envs.spaces import Box

OBSERVED = (0, 2)  # of CartPole's `[x, ẋ, θ, θ̇]`: position and angle


@dataclasses.dataclass(frozen=True)
class StatelessCartPole(CartPole):
    """CartPole-v1 (parameters, make kwargs and threshold as its own) observing `[x, θ]`."""

    id: str = "StatelessCartPole-v1"

    @property
    def observation_space(self) -> Box:
        full = super().observation_space
        return Box(low=full.low[list(OBSERVED)], high=full.high[list(OBSERVED)])

    def observe(self, state: CartPoleState, params: CartPoleParams | None = None) -> jax.Array:
        """`[x, θ]` as float32, CartPole's observation without its velocities."""
        return jnp.stack([state.x, state.theta]).astype(jnp.float32)
