"""Environment-only throughput: random actions, auto-reset, no learning.

For each env id, jaxppo's env and gymnax's same env (`gymnax.make(id)`) run the same compiled
loop: a `lax.scan` over a vmapped step whose actions are drawn inside the loop, uniformly from
jaxppo's action space (the same draws for both; each env auto-resets its own way: jaxppo's
`VecEnv`, gymnax's `step`). gymnasium runs its own vector env: the env's numpy vector env where
it ships one (`vectorization_mode="vector_entry_point"`, e.g. CartPole's `CartPoleVectorEnv`),
else the sync vector env, with random actions from its action space drawn before the clock
starts.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import jax
import numpy as np

# The env ids `jaxppo bench` measures: Pendulum-v1 first (the article's env), then the rest of
# gymnasium's classic control.
DEFAULT_ENV = "Pendulum-v1"


def env_ids() -> tuple[str, ...]:
    """jaxppo's registered envs, Pendulum-v1 first."""
    from jaxppo import envs

    ids = envs.registered_ids()
    return tuple(sorted(ids, key=lambda i: (i != DEFAULT_ENV, i)))


def _time_best(fn: Callable[[], object], repeats: int) -> float:
    """Best wall time of `repeats` calls (after one warm-up call that compiles)."""
    jax.block_until_ready(fn())
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - start)
    return best


def action_sampler(space, num_envs: int) -> Callable[[jax.Array], jax.Array]:
    """`sample(key) -> [num_envs, *space.shape]` uniform random actions of a jaxppo space
    (a `Discrete`: integers in `[start, start + n)`; a bounded `Box`: floats in its bounds)."""
    from jaxppo.envs import Discrete

    if isinstance(space, Discrete):
        low, high = space.start, space.start + space.n
        return lambda key: jax.random.randint(key, (num_envs,), low, high)
    low = np.asarray(space.low, np.float32)
    high = np.asarray(space.high, np.float32)
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
        raise ValueError(f"cannot draw uniform actions from an unbounded space {space}")
    shape = (num_envs, *space.shape)
    return lambda key: jax.random.uniform(key, shape, minval=low, maxval=high)


def _scan_loop(step_batch, reset_batch, sample, num_steps: int):
    """A jitted `run(key) -> (checksum, final state)` of `num_steps` random-action steps of a
    batch of envs.

    `reset_batch(key) -> state`, `step_batch(key, state, action) -> (obs, state, reward)` and
    `sample(key) -> action` are the env's; the loop knows nothing of its shapes. The checksum
    adds up every reward and observation and the final state is returned, so XLA can drop no
    part of a step (a constant reward, as MountainCar's -1, would otherwise let it drop the
    dynamics).
    """

    def body(carry, key):
        state, total = carry
        act_key, step_key = jax.random.split(key)
        obs, state, reward = step_batch(step_key, state, sample(act_key))
        total = total + (reward.sum() + obs.sum()).astype(total.dtype)
        return (state, total), None

    def run(key):
        reset_key, loop_key = jax.random.split(key)
        state = reset_batch(reset_key)
        total = jax.numpy.zeros((), jax.numpy.result_type(float))
        (state, total), _ = jax.lax.scan(
            body, (state, total), jax.random.split(loop_key, num_steps)
        )
        return total, state

    return jax.jit(run)


def jaxppo_env_loop(env, num_envs: int, num_steps: int):
    """The jitted random-action loop (`run(key)`) over `num_envs` of jaxppo's `env`."""
    from jaxppo import envs

    params = env.default_params
    vec = envs.VecEnv(env, num_envs)

    def step_batch(key, state, action):
        obs, state, reward, *_ = vec.step(key, state, action, params)
        return obs, state, reward

    sample = action_sampler(env.action_space, num_envs)
    return _scan_loop(step_batch, lambda key: vec.reset(key, params)[1], sample, num_steps)


def jaxppo_steps_per_second(
    num_envs: int, num_steps: int, repeats: int = 3, env_id: str = DEFAULT_ENV
) -> float:
    from jaxppo import envs

    run = jaxppo_env_loop(envs.make(env_id), num_envs, num_steps)
    return num_envs * num_steps / _time_best(lambda: run(jax.random.key(0)), repeats)


def gymnax_problem(env_id: str | None = None) -> str | None:
    """Why gymnax's column is empty (None when gymnax imports and has `env_id`)."""
    try:
        import gymnax
    except ImportError as e:
        return f"gymnax is not installed (pip install -e '.[bench]'): {e}"
    except Exception as e:  # an import that fails on this jax, say
        return f"gymnax does not import here ({type(e).__name__}: {e})"
    if env_id is not None and env_id not in gymnax.registered_envs:
        return f"gymnax has no {env_id}"
    return None


def gymnax_steps_per_second(
    num_envs: int, num_steps: int, repeats: int = 3, env_id: str = DEFAULT_ENV
) -> float | None:
    """gymnax's `env_id` in the same loop; None when gymnax is not installed or has no
    such env."""
    if gymnax_problem(env_id) is not None:
        return None
    import gymnax

    from jaxppo import envs

    env, params = gymnax.make(env_id)

    def step_batch(key, state, action):
        keys = jax.random.split(key, num_envs)
        out = jax.vmap(env.step, in_axes=(0, 0, 0, None))(keys, state, action, params)
        return out[0], out[1], out[2]

    def reset_batch(key):
        keys = jax.random.split(key, num_envs)
        return jax.vmap(env.reset, in_axes=(0, None))(keys, params)[1]

    sample = action_sampler(envs.make(env_id).action_space, num_envs)
    run = _scan_loop(step_batch, reset_batch, sample, num_steps)
    key = jax.random.PRNGKey(0)  # gymnax's documented keys: raw uint32 pairs
    return num_envs * num_steps / _time_best(lambda: run(key), repeats)


def gymnasium_vector_mode(env_id: str) -> str:
    """`"vector_entry_point"` where gymnasium ships a vector env for `env_id`, else `"sync"`."""
    import gymnasium

    return "vector_entry_point" if gymnasium.spec(env_id).vector_entry_point else "sync"


def gymnasium_steps_per_second(num_envs: int, num_steps: int, env_id: str = DEFAULT_ENV) -> float:
    import gymnasium

    env = gymnasium.make_vec(
        env_id, num_envs=num_envs, vectorization_mode=gymnasium_vector_mode(env_id)
    )
    env.reset(seed=0)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(num_steps + 1)]
    env.step(actions[0])
    start = time.perf_counter()
    for action in actions[1:]:
        env.step(action)
    elapsed = time.perf_counter() - start
    env.close()
    return num_envs * num_steps / elapsed


def env_only_rows(
    num_envs_list, jax_steps: int, gym_steps: int, ids: tuple[str, ...] = (DEFAULT_ENV,)
) -> list[dict]:
    """One row per (env id, num_envs): jaxppo's, gymnax's and gymnasium's steps per second."""
    rows = []
    for env_id in ids:
        problem = gymnax_problem(env_id)
        mode = gymnasium_vector_mode(env_id)
        for n in num_envs_list:
            # Fewer loop iterations for wide batches keep each measurement near the same
            # duration.
            steps = max(16, jax_steps // max(1, n // 16))
            ours = jaxppo_steps_per_second(n, steps, env_id=env_id)
            theirs = gymnax_steps_per_second(n, steps, env_id=env_id)
            gym = gymnasium_steps_per_second(n, max(2, gym_steps // max(1, n // 4)), env_id)
            row = {
                "env": env_id,
                "num_envs": n,
                "jaxppo_sps": ours,
                "gymnax_sps": theirs,
                "gymnasium_sps": gym,
                "gymnasium_mode": mode,
                "vs_gymnax": ours / theirs if theirs else None,
                "vs_gymnasium": ours / gym,
            }
            if theirs is None:
                row["gymnax_note"] = problem
            rows.append(row)
    return rows
