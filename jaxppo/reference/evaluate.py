"""Evaluating a policy on gymnasium's own env, and what both evaluators share.

jaxppo has two evaluators, one per side: `jaxppo.runs.evaluate.evaluate_jax` (jaxppo's env)
and `evaluate_gymnasium` here. Both take the policy as `act(params, stats, obs [N, O], key)
-> action [N, A]` (`jaxppo.ppo.acting.make_act`), run the episodes in batches of at most
`batch_size`, accept injected start states, and call the policy with the same key at the same
step of the same batch (`batch_keys`, `act_key`), so that identical observations get identical
actions, stochastic or not. Each episode lasts until the env ends it: gymnasium's `TimeLimit`
here, `params.max_episode_steps` on jaxppo's side.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxppo.ppo.seeding import key_from_seed
from jaxppo.reference.gym_env import make_gymnasium

EVAL_BATCH = 10_000  # episodes simulated at once, so that 10^7 episodes stay a few MB at a time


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


def batches(episodes: int, batch_size: int = EVAL_BATCH) -> Iterator[tuple[int, int]]:
    """`(first episode, episodes in the batch)` of consecutive batches of at most `batch_size`."""
    if episodes < 1 or batch_size < 1:
        raise ValueError(f"episodes and batch_size must be positive, got {episodes}, {batch_size}")
    for start in range(0, episodes, batch_size):
        yield start, min(batch_size, episodes - start)


class BatchKeys(NamedTuple):
    """The keys of the batch of episodes that starts at one episode index."""

    act: jax.Array  # the policy's, folded with the step index (`act_key`)
    reset: jax.Array  # jaxppo's resets (gymnasium seeds its own: seed + episode index)
    env: jax.Array  # jaxppo's env steps, folded with the step index


def batch_keys(seed: int, start: int) -> BatchKeys:
    """The keys of the batch whose first episode is `start`, in an evaluation seeded `seed`."""
    act, reset, env = jax.random.split(jax.random.fold_in(key_from_seed(seed), start), 3)
    return BatchKeys(act, reset, env)


def act_key(keys: BatchKeys, t: jax.Array | int) -> jax.Array:
    """The one key the policy acts with at step `t` of a batch (for all its episodes)."""
    return jax.random.fold_in(keys.act, t)


def check_starts(
    episodes: int, theta0: np.ndarray | None, theta_dot0: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray] | None:
    """Injected start states as float64 arrays `[episodes]` each, or None when not injected."""
    if theta0 is None and theta_dot0 is None:
        return None
    if theta0 is None or theta_dot0 is None:
        raise ValueError("inject both theta0 and theta_dot0, or neither")
    theta0, theta_dot0 = np.asarray(theta0, np.float64), np.asarray(theta_dot0, np.float64)
    if theta0.shape != (episodes,) or theta_dot0.shape != (episodes,):
        raise ValueError(
            f"theta0 and theta_dot0 must have shape ({episodes},), "
            f"got {theta0.shape} and {theta_dot0.shape}"
        )
    return theta0, theta_dot0


def evaluate_gymnasium(
    act: Callable,
    params,
    stats,
    env_id: str,
    episodes: int,
    seed: int,
    env_kwargs=(),
    *,
    theta0: np.ndarray | None = None,
    theta_dot0: np.ndarray | None = None,
    batch_size: int = EVAL_BATCH,
) -> EvalResult:
    """Runs `episodes` episodes of gymnasium's `env_id`, `batch_size` at a time in a sync
    vector env; episode `i` is reset with seed `seed + i`.

    Args:
      act: `act(params, stats, obs [N, O], key) -> action [N, A]`, jittable.
      env_kwargs: the env's parameters (a mapping or (name, value) pairs, as
        `Config.env_kwargs`); gymnasium's twin gets them, or `ConfigError` says it cannot.
      theta0, theta_dot0: `[episodes]` start states to inject after the resets (Pendulum).
      batch_size: episodes simulated at once.
    """
    starts = check_starts(episodes, theta0, theta_dot0)
    act = jax.jit(act)
    returns = []
    for start, n in batches(episodes, batch_size):
        keys = batch_keys(seed, start)
        env = make_gymnasium(env_id, env_kwargs, num_envs=n)
        try:
            obs, _ = env.reset(seed=seed + start)
            if starts is not None:
                for i, sub in enumerate(env.envs):
                    sub.unwrapped.state = np.array(
                        [starts[0][start + i], starts[1][start + i]], np.float64
                    )
                obs = np.stack([sub.unwrapped._get_obs() for sub in env.envs])
            total, alive, t = np.zeros(n), np.ones(n, bool), 0
            while alive.any():  # until gymnasium's TimeLimit (or a termination) ends each one
                action = act(params, stats, jnp.asarray(obs), act_key(keys, t))
                obs, reward, terminated, truncated, _ = env.step(np.asarray(action, np.float32))
                total += np.where(alive, reward, 0.0)
                alive &= ~(terminated | truncated)
                t += 1
        finally:
            env.close()
        returns.append(total)
    return EvalResult(np.concatenate(returns), "gymnasium")
