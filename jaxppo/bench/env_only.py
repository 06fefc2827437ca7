"""Environment-only throughput: random actions, auto-reset, no learning.

jaxppo's and gymnax's Pendulum-v1 run the same compiled loop (a `lax.scan` over a vmapped
step with uniform random actions drawn inside the loop); gymnasium's runs its own vector env.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import jax
import numpy as np


def _time_best(fn: Callable[[], object], repeats: int) -> float:
    """Best wall time of `repeats` calls (after one warm-up call that compiles)."""
    jax.block_until_ready(fn())
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - start)
    return best


def _scan_loop(step_batch, reset_batch, num_envs: int, num_steps: int):
    """A jitted `run(key)` of `num_steps` random-action steps of `num_envs` envs."""

    def body(carry, key):
        state, total = carry
        act_key, step_key = jax.random.split(key)
        action = jax.random.uniform(act_key, (num_envs, 1), minval=-2.0, maxval=2.0)
        state, reward = step_batch(step_key, state, action)
        return (state, total + reward.sum()), None

    def run(key):
        reset_key, loop_key = jax.random.split(key)
        state = reset_batch(reset_key)
        (_, total), _ = jax.lax.scan(body, (state, 0.0), jax.random.split(loop_key, num_steps))
        return total

    return jax.jit(run)


def jaxppo_steps_per_second(num_envs: int, num_steps: int, repeats: int = 3) -> float:
    from jaxppo import envs

    env = envs.make("Pendulum-v1")
    params = env.default_params
    vec = envs.VecEnv(env, num_envs)

    def step_batch(key, state, action):
        _, state, reward, *_ = vec.step(key, state, action, params)
        return state, reward

    run = _scan_loop(step_batch, lambda key: vec.reset(key, params)[1], num_envs, num_steps)
    return num_envs * num_steps / _time_best(lambda: run(jax.random.key(0)), repeats)


def gymnax_steps_per_second(num_envs: int, num_steps: int, repeats: int = 3) -> float | None:
    """gymnax's Pendulum-v1 in the same loop; None when gymnax is not installed."""
    try:
        import gymnax
    except ImportError:
        return None
    env, params = gymnax.make("Pendulum-v1")

    def step_batch(key, state, action):
        keys = jax.random.split(key, num_envs)
        out = jax.vmap(env.step, in_axes=(0, 0, 0, None))(keys, state, action[:, 0], params)
        return out[1], out[2]

    def reset_batch(key):
        keys = jax.random.split(key, num_envs)
        return jax.vmap(env.reset, in_axes=(0, None))(keys, params)[1]

    # gymnax's keys are raw uint32 pairs.
    run = _scan_loop(step_batch, reset_batch, num_envs, num_steps)
    key = jax.random.PRNGKey(0)
    return num_envs * num_steps / _time_best(lambda: run(key), repeats)


def gymnasium_steps_per_second(num_envs: int, num_steps: int) -> float:
    import gymnasium

    env = gymnasium.make_vec("Pendulum-v1", num_envs=num_envs, vectorization_mode="sync")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-2, 2, (num_steps, num_envs, 1)).astype(np.float32)
    env.step(actions[0])
    start = time.perf_counter()
    for action in actions:
        env.step(action)
    elapsed = time.perf_counter() - start
    env.close()
    return num_envs * num_steps / elapsed


def env_only_rows(num_envs_list, jax_steps: int, gym_steps: int) -> list[dict]:
    rows = []
    for n in num_envs_list:
        # Fewer loop iterations for wide batches keep each measurement near the same duration.
        steps = max(16, jax_steps // max(1, n // 16))
        ours = jaxppo_steps_per_second(n, steps)
        theirs = gymnax_steps_per_second(n, steps)
        gym = gymnasium_steps_per_second(n, max(2, gym_steps // max(1, n // 4)))
        rows.append(
            {
                "num_envs": n,
                "jaxppo_sps": ours,
                "gymnax_sps": theirs,
                "gymnasium_sps": gym,
                "vs_gymnax": ours / theirs if theirs else None,
                "vs_gymnasium": ours / gym,
            }
        )
    return rows
