"""Evaluating a policy on gymnasium's own env, and what both evaluators share.

jaxppo has two evaluators, one per side: `jaxppo.analysis.evaluate.evaluate_jax` (jaxppo's env)
and `evaluate_gymnasium` here. Both take the policy as `act(params, stats, obs [N, O], key)
-> action [N, A]` (`jaxppo.ppo.acting.make_act`), run the episodes in batches of at most
`batch_size`, accept injected start states, and call the policy with the same key at the same
step of the same batch (`batch_keys`, `act_key`), so that identical observations get identical
actions, stochastic or not. Each episode lasts until the env ends it: gymnasium's `TimeLimit`
here, `params.max_episode_steps` on jaxppo's side. Injected start states are jaxppo's state
pytree for the env, handed to gymnasium through the env's twin.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxppo import envs
from jaxppo.errors import env_call
from jaxppo.ppo.seeding import key_from_seed
from jaxppo.reference.gym_env import check_twin, make_gymnasium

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


def check_starts(episodes: int, start_states: Any) -> Any:
    """Injected start states (an env state pytree, leaves `[episodes]`), or None.

    Raises:
      ValueError: when a leaf does not have `episodes` rows.
    """
    if start_states is None:
        return None
    for leaf in jax.tree_util.tree_leaves(start_states):
        if np.shape(leaf)[:1] != (episodes,):
            raise ValueError(
                f"start_states must have {episodes} rows (one per episode), got a leaf of "
                f"shape {np.shape(leaf)}"
            )
    return start_states


def take(start_states: Any, first: int, n: int) -> Any:
    """Rows `first .. first + n - 1` of a batch of states."""
    return jax.tree_util.tree_map(lambda x: x[first : first + n], start_states)


def evaluate_gymnasium(
    act: Callable,
    params,
    stats,
    env_id: str,
    episodes: int,
    seed: int,
    env_kwargs=(),
    *,
    start_states: Any = None,
    batch_size: int = EVAL_BATCH,
) -> EvalResult:
    """Runs `episodes` episodes of gymnasium's `env_id`, `batch_size` at a time in a sync
    vector env; episode `i` is reset with seed `seed + i`.

    Args:
      act: `act(params, stats, obs [N, O], key) -> env action [N, ...]`, jittable.
      env_kwargs: the env's parameters (a mapping or (name, value) pairs, as
        `Config.env_kwargs`); gymnasium's twin gets them, or `ConfigError` says it cannot.
      start_states: jaxppo's state pytree for the env, leaves `[episodes]` (e.g. from
        `env.state_from`), injected after the resets through the env's twin.
      batch_size: episodes simulated at once.
    """
    starts = check_starts(episodes, start_states)
    # A twin's env, or a `gym:` env itself (which has no twin, and so no injected starts).
    twin = check_twin(env_id) if starts is not None or envs.is_jittable(env_id) else None
    act = jax.jit(act)
    returns = []
    for start, n in batches(episodes, batch_size):
        keys = batch_keys(seed, start)
        env = make_gymnasium(env_id, env_kwargs, num_envs=n)
        try:
            with env_call(env_id, "reset"):
                obs, _ = env.reset(seed=seed + start)
            if starts is not None:
                rows = take(starts, start, n)
                for i, sub in enumerate(env.envs):
                    twin.inject(sub, {f: float(getattr(rows, f)[i]) for f in twin.fields})
                obs = np.stack([twin.observe(sub) for sub in env.envs])
            obs = np.array(obs, env.single_observation_space.dtype)
            total, alive, t = np.zeros(n), np.ones(n, bool), 0
            while alive.any():  # until gymnasium's TimeLimit (or a termination) ends each one
                action = act(params, stats, jnp.asarray(obs), act_key(keys, t))
                # In the dtype gymnasium's own space has (int64 for a Discrete, float32 for a Box).
                action = np.asarray(action, env.single_action_space.dtype)
                with env_call(env_id, "step"):
                    _step_alive(env, action, alive, obs, total)
                t += 1
        finally:
            env.close()
        returns.append(total)
    return EvalResult(np.concatenate(returns), "gymnasium")


def _step_alive(env, action: np.ndarray, alive: np.ndarray, obs: np.ndarray, total: np.ndarray):
    """Steps the vector env's episodes still running, in place: `obs [N, ...]`, `total [N]`
    (float64 returns) and `alive [N]`.

    An ended episode's env is left alone (the vector env's own step would reset and step it
    for nothing); the policy still sees the whole batch, its ended rows frozen, so that each
    running row's action is the one a call on the same batch shape gives.
    """
    for i in np.flatnonzero(alive):
        sub_obs, reward, terminated, truncated, _ = env.envs[i].step(action[i])
        obs[i] = sub_obs
        total[i] += float(reward)
        alive[i] = not (terminated or truncated)
