"""VecEnv's auto-reset contract: a fresh reset on the ending step, the true final obs in info."""

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxppo import envs
from jaxppo.envs import PendulumState, VecEnv
from jaxppo.reference import bridge, twins


def _run(wrapper, state, actions, params, key):
    def body(carry, action):
        state, key = carry
        key, sub = jax.random.split(key)
        obs, state, reward, terminated, truncated, info = wrapper.step(sub, state, action, params)
        return (state, key), (obs, state, info)

    return jax.jit(lambda s, a, k: jax.lax.scan(body, (s, k), a))(state, actions, key)


def _check_final_obs_and_fresh_reset(gymnasium_atol):
    env = envs.make("Pendulum-v1")
    params = env.default_params
    theta0, theta_dot0 = 0.3, -0.7
    actions = np.random.default_rng(0).uniform(-2, 2, (200, 1)).astype(np.float32)
    start = PendulumState(  # one environment: leaves [1]
        theta=jnp.full((1,), theta0, jnp.result_type(float)),
        theta_dot=jnp.full((1,), theta_dot0, jnp.result_type(float)),
        time=jnp.zeros((1,), jnp.int32),
    )
    _, (obs, states, info) = _run(
        VecEnv(env, num_envs=1), start, jnp.asarray(actions[:, None]), params, jax.random.key(1)
    )
    # Drop the env axis: [200, 1, ...] -> [200, ...].
    obs, states, info = jax.tree_util.tree_map(lambda x: x[:, 0], (obs, states, info))
    twin = twins.get("Pendulum-v1")
    start_values = {"theta": theta0, "theta_dot": theta_dot0}
    ref = bridge.gymnasium_episode(twin, gymnasium.make("Pendulum-v1"), start_values, actions)
    assert ref.truncated[-1] and len(ref.reward) == 200

    assert bool(info["truncated"][-1]) and not bool(np.any(info["truncated"][:-1]))
    assert not bool(np.any(info["terminated"]))
    # info carries the observation the 200th step reached...
    plain = bridge.jaxppo_episode(env, params, twin.fields, start_values, actions)
    np.testing.assert_array_equal(info["final_obs"][-1], plain.obs[-1])
    np.testing.assert_allclose(info["final_obs"][-1], ref.obs[-1], rtol=0, atol=gymnasium_atol)
    np.testing.assert_array_equal(info["final_obs"][:-1], obs[:-1])
    # ...while the returned obs/state are a new episode's start, sampled from the reset law.
    assert int(states.time[-1]) == 0
    assert abs(float(states.theta[-1])) <= np.pi and abs(float(states.theta_dot[-1])) <= 1.0
    assert not np.allclose(obs[-1], info["final_obs"][-1])
    np.testing.assert_array_equal(
        obs[-1], env.observe(jax.tree_util.tree_map(lambda x: x[-1], states), params)
    )


def test_final_obs_is_gymnasiums_200th_and_next_state_is_new():
    # float32 drifts from gymnasium's float64 by ~5e-4 over 200 chaotic steps.
    _check_final_obs_and_fresh_reset(gymnasium_atol=0 if jax.config.jax_enable_x64 else 1e-2)


@pytest.mark.x64
def test_x64_final_obs_is_exactly_gymnasiums_200th():
    _check_final_obs_and_fresh_reset(gymnasium_atol=0)


def test_resets_are_fresh_samples_not_cached():
    env = envs.make("Pendulum-v1")
    params = env.default_params
    vec = VecEnv(env, num_envs=4)
    _, state = vec.reset(jax.random.key(0), params)
    actions = jnp.zeros((600, 4, 1))

    def body(carry, action):
        state, key = carry
        key, sub = jax.random.split(key)
        _, state, _, _, truncated, _ = vec.step(sub, state, action, params)
        return (state, key), (state.theta, truncated)

    _, (theta, truncated) = jax.jit(lambda s, a: jax.lax.scan(body, (s, jax.random.key(2)), a))(
        state, actions
    )
    truncated = np.asarray(truncated)
    assert truncated.sum() == 3 * 4  # every env truncates at steps 200, 400, 600
    starts = np.asarray(theta)[truncated]
    assert len(np.unique(starts)) == len(starts)  # twelve different fresh starts


def test_vec_env_shapes():
    env = envs.make("Pendulum-v1")
    vec = VecEnv(env, num_envs=8)
    obs, state = vec.reset(jax.random.key(0), env.default_params)
    assert obs.shape == (8, 3) and obs.dtype == jnp.float32
    obs, state, reward, terminated, truncated, info = vec.step(
        jax.random.key(1), state, jnp.zeros((8, 1)), env.default_params
    )
    assert obs.shape == (8, 3) and reward.shape == (8,) and truncated.shape == (8,)
    assert info.final_obs.shape == (8, 3)
