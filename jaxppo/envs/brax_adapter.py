"""jaxppo environments as brax `Env`s, so brax's own trainers can run on them.

Needs the `brax` extra. The adapter does not apply the time limit itself: brax's training
wrappers (`EpisodeWrapper(episode_length=...)`) do that and report it as `info["truncation"]`,
so `done` here is jaxppo's `terminated` alone (always false for Pendulum).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from brax.envs.base import Env as BraxEnv
from brax.envs.base import State

from jaxppo.envs.environment import Environment


class BraxAdapter(BraxEnv):
    """Wraps a jaxppo `Environment` (and fixed params) in brax's `Env` interface."""

    def __init__(self, env: Environment, params: Any = None):
        self._env = env
        self._params = env.default_params if params is None else params

    def reset(self, rng: jax.Array) -> State:
        rng, reset_key = jax.random.split(rng)
        obs, env_state = self._env.reset(reset_key, self._params)
        zero = jnp.zeros((), jnp.float32)
        return State(
            pipeline_state=env_state, obs=obs, reward=zero, done=zero, metrics={}, info={"rng": rng}
        )

    def step(self, state: State, action: jax.Array) -> State:
        rng, step_key = jax.random.split(state.info["rng"])
        obs, env_state, reward, terminated, _, _ = self._env.step(
            step_key, state.pipeline_state, action, self._params
        )
        return state.replace(
            pipeline_state=env_state,
            obs=obs,
            reward=reward.astype(jnp.float32),
            done=terminated.astype(jnp.float32),
            info={**state.info, "rng": rng},
        )

    @property
    def observation_size(self) -> int:
        return int(self._env.observation_space.shape[0])

    @property
    def action_size(self) -> int:
        return int(self._env.action_space.shape[0])

    @property
    def backend(self) -> str:
        return "jaxppo"
