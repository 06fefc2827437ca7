"""StatelessCartPole-v1's gymnasium twin: CartPole-v1 behind an observation wrapper.

gymnasium has no StatelessCartPole; importing this module registers one under jaxppo's id,
gymnasium's own `CartPoleEnv` (its dynamics, `TimeLimit` of 500 and threshold 475) whose
observations are cut to `[x, θ]` by an `ObservationWrapper`, so that every comparison with
gymnasium (`--backend gymnasium`, `jaxppo check --env StatelessCartPole-v1`) runs gymnasium's
CartPole itself. The state, the cases and the tolerances are CartPole's.
"""

from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium.envs.classic_control.cartpole import CartPoleEnv

from jaxppo.envs.stateless_cartpole import OBSERVED
from jaxppo.reference.twins.cartpole import CartPoleTwin

ENV_ID = "StatelessCartPole-v1"


class StatelessObservation(gymnasium.ObservationWrapper):
    """CartPole's observation `[x, ẋ, θ, θ̇]` cut to `[x, θ]` (float32, as CartPole's)."""

    def __init__(self, env: gymnasium.Env):
        super().__init__(env)
        full = env.observation_space
        index = list(OBSERVED)
        self.observation_space = gymnasium.spaces.Box(
            full.low[index], full.high[index], dtype=np.float32
        )

    def observation(self, observation):
        return np.asarray(observation, np.float32)[list(OBSERVED)]


def make_stateless_cartpole(**kwargs) -> gymnasium.Env:
    """gymnasium's CartPole-v1 (`kwargs`: its constructor's) seen through `[x, θ]`."""
    return StatelessObservation(CartPoleEnv(**kwargs))


if ENV_ID not in gymnasium.registry:
    gymnasium.register(
        ENV_ID,
        entry_point=f"{__name__}:make_stateless_cartpole",
        max_episode_steps=500,
        reward_threshold=475.0,
    )


class StatelessCartPoleTwin(CartPoleTwin):
    env_id = ENV_ID
    # A policy with memory infers the velocities from successive float32 positions and
    # angles, where gymnasium's state is float64: in closed loop the two trajectories part
    # where CartPole's own policy (whose observations hold the velocities) keeps them
    # together. Under x64 every episode agrees, bit for bit; the float32 share measured for
    # the preset's policy is in the README (and the own-reset distributions agree).
    float32_same_returns = 0.5

    def wrapped_observation(self, obs: np.ndarray) -> np.ndarray:
        return np.asarray(obs, np.float32)[list(OBSERVED)]

    def observe(self, env) -> np.ndarray:
        return self.wrapped_observation(env.unwrapped.state)
