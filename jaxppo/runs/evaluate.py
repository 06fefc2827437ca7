"""Evaluating a policy on jaxppo's env (one vmapped scan) or on gymnasium's own env."""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np

from jaxppo import envs
from jaxppo.ppo.networks import Network
from jaxppo.ppo.normalization import RunningStats
from jaxppo.ppo.rollout import policy_inputs

BACKENDS = ("jax", "gymnasium")


class EvalResult(NamedTuple):
    returns: np.ndarray  # [episodes] undiscounted episode returns
    backend: str

    @property
    def mean(self) -> float:
        return float(np.mean(self.returns))

    @property
    def std(self) -> float:
        return float(np.std(self.returns))

    def to_json(self) -> dict:
        return {
            "mean_return": self.mean,
            "std_return": self.std,
            "episodes": int(self.returns.size),
            "backend": self.backend,
            "returns": [float(r) for r in self.returns],
        }


def make_act(
    network: Network, action_space: envs.Box, stochastic: bool = False
) -> Callable[[jax.Array, RunningStats | None, jax.Array, jax.Array], jax.Array]:
    """Returns `act(params, stats, obs [..., O], key) -> action [..., A]`, clipped to the space.

    Deterministic acting takes the Gaussian mean; stochastic acting samples from the policy.
    """
    low, high = jnp.asarray(action_space.low), jnp.asarray(action_space.high)

    def act(params, stats, obs, key):
        out = network.apply(params, policy_inputs(stats, obs.astype(jnp.float32)))
        action = out.mean
        if stochastic:
            action = action + jnp.exp(out.log_std) * jax.random.normal(key, out.mean.shape)
        return jnp.clip(action, low, high)

    return act


def evaluate_jax(
    act: Callable, params, stats, env: envs.Environment, episodes: int, seed: int
) -> EvalResult:
    """Runs `episodes` whole episodes in jaxppo's env, all at once (vmap) in one scan."""
    env_params = env.default_params
    horizon = int(env_params.max_episode_steps)

    def episode(key):
        reset_key, act_key = jax.random.split(key)
        obs, state = env.reset(reset_key, env_params)

        def body(carry, key_t):
            obs, state, total, alive = carry
            action = act(params, stats, obs, key_t)
            obs, state, reward, terminated, truncated, _ = env.step(
                key_t, state, action, env_params
            )
            total = total + jnp.where(alive, reward, 0.0)
            alive = alive & ~(terminated | truncated)
            return (obs, state, total, alive), None

        init = (obs, state, jnp.zeros((), jnp.float32), jnp.ones((), bool))
        (_, _, total, _), _ = jax.lax.scan(body, init, jax.random.split(act_key, horizon))
        return total

    keys = jax.random.split(jax.random.key(seed), episodes)
    returns = jax.jit(jax.vmap(episode))(keys)
    return EvalResult(np.asarray(returns, np.float64), "jax")


def evaluate_gymnasium(
    act: Callable, params, stats, env_id: str, episodes: int, seed: int
) -> EvalResult:
    """Runs `episodes` episodes of `gymnasium.make(env_id)` (reset with seeds seed, seed+1, ...)."""
    env = gymnasium.make(env_id)
    act_jit = jax.jit(act)
    key = jax.random.key(seed)
    returns = []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        total, done = 0.0, False
        while not done:
            key, sub = jax.random.split(key)
            action = np.asarray(act_jit(params, stats, jnp.asarray(obs), sub), np.float32)
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    env.close()
    return EvalResult(np.asarray(returns), "gymnasium")
