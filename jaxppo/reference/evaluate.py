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
from jaxppo.envs.gymnasium_env import vector_mask
from jaxppo.errors import env_call
from jaxppo.ppo.seeding import key_from_seed
from jaxppo.reference.gym_env import check_twin, make_gymnasium

EVAL_BATCH = 10_000  # episodes simulated at once, so that 10^7 episodes stay a few MB at a time


class EvalResult(NamedTuple):
    returns: np.ndarray  # [episodes] undiscounted episode returns
    backend: str
    # For an env that gives legal-action masks: `(steps taken, how many of those took an
    # action its mask forbade)`; None for an env without masks.
    legality: tuple[int, int] | None = None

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
            **(
                {}
                if self.legality is None
                else {"steps": self.legality[0], "illegal_actions": self.legality[1]}
            ),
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
    masked: bool = False,
    memory_size: int = 0,
) -> EvalResult:
    """Runs `episodes` episodes of gymnasium's `env_id`, `batch_size` at a time in a sync
    vector env; episode `i` is reset with seed `seed + i`.

    An env whose infos give `info["action_mask"]` has every action checked against the mask
    of the observation it was chosen from (the result's `legality`); `masked` also hands that
    mask to the policy, as training did. `memory_size` S > 0: `act` is recurrent
    (`ppo.acting.make_recurrent_act`), its state carried through each episode from zeros.

    Args:
      act: `act(params, stats, obs [N, O], key, mask [N, M] or None) -> env action [N, ...]`,
        jittable.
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
    returns, steps, illegal = [], 0, 0
    for start, n in batches(episodes, batch_size):
        keys = batch_keys(seed, start)
        env = make_gymnasium(env_id, env_kwargs, num_envs=n)
        try:
            with env_call(env_id, "reset"):
                obs, info = env.reset(seed=seed + start)
            mask = vector_mask(info, n)
            if starts is not None:
                rows = take(starts, start, n)
                for i, sub in enumerate(env.envs):
                    twin.inject(sub, {f: float(getattr(rows, f)[i]) for f in twin.fields})
                obs = np.stack([twin.observe(sub) for sub in env.envs])
            obs = np.array(obs, env.single_observation_space.dtype)
            total, alive, t = np.zeros(n), np.ones(n, bool), 0
            memory = jnp.zeros((n, memory_size), jnp.float32) if memory_size else None
            while alive.any():  # until gymnasium's TimeLimit (or a termination) ends each one
                given = jnp.asarray(mask) if masked and mask is not None else None
                key = act_key(keys, t)
                action, memory = acted(act, params, stats, jnp.asarray(obs), key, given, memory)
                # In the dtype gymnasium's own space has (int64 for a Discrete, float32 for a Box).
                action = np.asarray(action, env.single_action_space.dtype)
                if mask is not None:
                    steps += int(alive.sum())
                    illegal += int((alive & ~_legal(env.single_action_space, mask, action)).sum())
                with env_call(env_id, "step"):
                    _step_alive(env, action, alive, obs, total, mask)
                t += 1
        finally:
            env.close()
        returns.append(total)
    legality = None if mask is None else (steps, illegal)
    return EvalResult(np.concatenate(returns), "gymnasium", legality)


def masks_for(mask) -> tuple:
    """The trailing arguments of an `act` call: `(mask,)`, or none when unmasked (so an `act`
    of four arguments, written before masks, still evaluates)."""
    return () if mask is None else (mask,)


def acted(act, params, stats, obs, key, mask, memory):
    """`(action, memory)` of one `act` call: a recurrent act (`memory`, `[n, S]`, not None)
    returns its new state; any other takes the mask only when there is one (so an `act` of
    four arguments, written before masks, still evaluates)."""
    if memory is not None:
        return act(params, stats, obs, key, mask, memory)
    return act(params, stats, obs, key, *masks_for(mask)), None


def _legal(space, mask: np.ndarray, action: np.ndarray) -> np.ndarray:
    """`[N]` bool: whether each row's action is allowed by its mask `[N, M]` (a Discrete's
    index, or each dimension of a MultiDiscrete/MultiBinary in its own slice)."""
    import gymnasium

    rows = np.arange(mask.shape[0])
    if isinstance(space, gymnasium.spaces.Discrete):
        return mask[rows, np.asarray(action, np.int64) - int(space.start)]
    binary = isinstance(space, gymnasium.spaces.MultiBinary)
    nvec = np.full(space.shape, 2) if binary else space.nvec
    start = getattr(space, "start", np.zeros_like(nvec))
    offsets = np.concatenate([[0], np.cumsum(nvec)[:-1]])
    index = offsets + np.asarray(action, np.int64) - start
    return np.all(mask[rows[:, None], index], axis=-1)


def _step_alive(env, action, alive, obs, total, mask=None):
    """Steps the vector env's episodes still running, in place: `obs [N, ...]`, `total [N]`
    (float64 returns), `alive [N]` and the legal actions `mask [N, M]` (None: none given).

    An ended episode's env is left alone (the vector env's own step would reset and step it
    for nothing); the policy still sees the whole batch, its ended rows frozen, so that each
    running row's action is the one a call on the same batch shape gives.
    """
    for i in np.flatnonzero(alive):
        sub_obs, reward, terminated, truncated, info = env.envs[i].step(action[i])
        obs[i] = sub_obs
        if mask is not None:
            mask[i] = vector_mask(info, 1)[0]
        total[i] += float(reward)
        alive[i] = not (terminated or truncated)
