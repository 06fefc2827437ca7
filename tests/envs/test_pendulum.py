"""Pendulum-v1 API: reset distribution, spaces, jit/vmap consistency, ids."""

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from jaxppo import envs
from jaxppo.envs import Pendulum, PendulumParams, PendulumState
from tests.helpers import batched_reset


@pytest.fixture(scope="module")
def env():
    return envs.make("Pendulum-v1")


def test_make_unknown_id_lists_known_ones():
    with pytest.raises(ValueError, match="Pendulum-v1"):
        envs.make("CartPole-v9")


def test_env_is_static_and_hashable(env):
    assert hash(env) == hash(envs.make("Pendulum-v1"))
    assert env == envs.make("Pendulum-v1")
    jax.jit(env.step, static_argnums=())  # an env can be closed over by jit


def test_default_params_are_gymnasium_constants(env):
    p = env.default_params
    assert (p.max_speed, p.max_torque, p.dt, p.g, p.m, p.l) == (8.0, 2.0, 0.05, 10.0, 1.0, 1.0)
    assert p.max_episode_steps == 200
    assert p.x_init == pytest.approx(np.pi) and p.y_init == 1.0
    assert jax.tree_util.tree_leaves(p)  # a pytree: vmappable


def test_reset_bounds_and_dtypes(env):
    obs, state = batched_reset(env, env.default_params, 10_000)
    assert obs.shape == (10_000, 3) and obs.dtype == jnp.float32
    assert state.theta.dtype == jnp.result_type(float)
    assert np.all(np.abs(state.theta) <= np.pi) and np.all(np.abs(state.theta_dot) <= 1.0)
    assert np.all(state.time == 0)
    assert all(env.observation_space.contains(o) for o in np.asarray(obs[:100]))


def test_reset_is_uniform_ks(env):
    _, state = batched_reset(env, env.default_params, 20_000, seed=1)
    theta = stats.kstest(np.asarray(state.theta), stats.uniform(-np.pi, 2 * np.pi).cdf)
    theta_dot = stats.kstest(np.asarray(state.theta_dot), stats.uniform(-1, 2).cdf)
    assert theta.pvalue > 1e-3, theta
    assert theta_dot.pvalue > 1e-3, theta_dot
    # A test that cannot fail is no test: the wrong bounds are rejected.
    wrong = stats.kstest(np.asarray(state.theta_dot), stats.uniform(-1.1, 2.2).cdf)
    assert wrong.pvalue < 1e-6


def test_reset_keys_differ(env):
    _, a = env.reset(jax.random.key(0), env.default_params)
    _, b = env.reset(jax.random.key(1), env.default_params)
    _, c = env.reset(jax.random.key(0), env.default_params)
    assert float(a.theta) != float(b.theta) and float(a.theta_dot) != float(b.theta_dot)
    assert float(a.theta) == float(c.theta)


def test_reset_custom_bounds(env):
    params = PendulumParams(x_init=0.5, y_init=0.1)
    _, state = batched_reset(env, params, 5_000)
    assert np.all(np.abs(state.theta) <= 0.5) and np.all(np.abs(state.theta_dot) <= 0.1)
    assert np.abs(state.theta).max() > 0.45 and np.abs(state.theta_dot).max() > 0.09


def _random_states(n, seed=0):
    rng = np.random.default_rng(seed)
    dtype = jnp.result_type(float)
    return (
        PendulumState(
            theta=jnp.asarray(rng.uniform(-10, 10, n), dtype),
            theta_dot=jnp.asarray(rng.uniform(-8, 8, n), dtype),
            time=jnp.asarray(rng.integers(0, 200, n), jnp.int32),
        ),
        jnp.asarray(rng.uniform(-3, 3, (n, 1)), jnp.float32),
    )


def test_jit_equals_eager(env):
    states, actions = _random_states(16)
    params = env.default_params
    key = jax.random.key(0)
    for i in range(16):
        state = jax.tree_util.tree_map(lambda x, i=i: x[i], states)
        eager = env.step(key, state, actions[i], params)
        jitted = jax.jit(env.step)(key, state, actions[i], params)
        for a, b in zip(
            jax.tree_util.tree_leaves(eager), jax.tree_util.tree_leaves(jitted), strict=True
        ):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-6, atol=1e-6)


def test_vmap_equals_python_loop(env):
    states, actions = _random_states(32, seed=3)
    params = env.default_params
    key = jax.random.key(0)
    batched = jax.jit(jax.vmap(env.step, in_axes=(None, 0, 0, None)))(key, states, actions, params)
    step = jax.jit(env.step)
    for i in range(32):
        state = jax.tree_util.tree_map(lambda x, i=i: x[i], states)
        single = step(key, state, actions[i], params)
        for a, b in zip(
            jax.tree_util.tree_leaves(single), jax.tree_util.tree_leaves(batched), strict=True
        ):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b)[i])


def test_step_does_not_reset_and_flags(env):
    params = env.default_params
    _, state = env.reset(jax.random.key(0), params)
    step = jax.jit(env.step)
    for t in range(1, 203):
        _, state, _, terminated, truncated, _ = step(None, state, jnp.zeros(1), params)
        assert not bool(terminated)
        assert bool(truncated) == (t >= 200)
    assert int(state.time) == 202  # no reset happened


def test_observation_is_float32_and_theta_unwrapped(env):
    state = PendulumState(
        theta=jnp.asarray(50.0), theta_dot=jnp.asarray(8.0), time=jnp.asarray(0, jnp.int32)
    )
    obs, nxt, *_ = env.step(None, state, jnp.array([2.0], jnp.float32), env.default_params)
    assert obs.dtype == jnp.float32
    assert float(nxt.theta) > 50.0  # never wrapped
    assert float(nxt.theta_dot) == 8.0  # clipped before θ advances
    assert float(nxt.theta) == pytest.approx(50.0 + 8.0 * 0.05)


def test_pendulum_class_is_exported():
    assert isinstance(envs.make("Pendulum-v1"), Pendulum)


# --- parameters as make kwargs (as `gymnasium.make("Pendulum-v1", g=9.81)`) -----------------


def test_make_with_kwargs_sets_default_params():
    env = envs.make("Pendulum-v1", g=9.81, max_torque=1.5, max_episode_steps=300)
    p = env.default_params
    assert (p.g, p.max_torque, p.max_episode_steps) == (9.81, 1.5, 300)
    assert (p.m, p.l, p.dt, p.max_speed) == (1.0, 1.0, 0.05, 8.0)  # the rest stay defaults
    assert isinstance(p.max_episode_steps, int) and isinstance(p.g, float)
    assert envs.make("Pendulum-v1").default_params == PendulumParams()


def test_make_unknown_kwarg_names_the_known_ones():
    with pytest.raises(ValueError, match="unknown parameter 'gravity'") as e:
        envs.make("Pendulum-v1", gravity=9.81)
    message = str(e.value)
    assert "\n" not in message
    for name in ("g", "m", "l", "dt", "max_speed", "max_torque", "max_episode_steps", "x_init"):
        assert name in message


@pytest.mark.parametrize(
    "kwargs, needle",
    [
        ({"g": "9.81"}, "g must be a finite number"),
        ({"g": True}, "g must be a finite number"),
        ({"g": float("nan")}, "g must be a finite number"),
        ({"max_episode_steps": 0}, "max_episode_steps must be a positive integer"),
        ({"max_episode_steps": 200.0}, "max_episode_steps must be a positive integer"),
        ({"m": 0}, "m must be > 0"),
        ({"max_torque": -1.0}, "max_torque must be >= 0"),
    ],
)
def test_make_rejects_bad_values(kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        envs.make("Pendulum-v1", **kwargs)


def test_env_with_kwargs_is_static_and_hashable():
    env = envs.make("Pendulum-v1", max_torque=1.5, g=9.81)
    assert env == envs.make("Pendulum-v1", g=9.81, max_torque=1.5)  # order does not matter
    assert hash(env) == hash(envs.make("Pendulum-v1", g=9.81, max_torque=1.5))
    assert env != envs.make("Pendulum-v1")
    assert env.overrides == (("g", 9.81), ("max_torque", 1.5))
    # Defaults are dropped: the same physics is the same (static) environment.
    assert envs.make("Pendulum-v1", g=10, max_episode_steps=200) == envs.make("Pendulum-v1")
    with pytest.raises(ValueError, match="takes no parameters"):
        envs.Environment.from_kwargs(g=1.0)

    @jax.jit
    def first_obs(key):
        return env.reset(key, env.default_params)[0]

    reset = jax.jit(lambda e, key: e.reset(key, e.default_params)[0], static_argnums=0)
    np.testing.assert_array_equal(reset(env, jax.random.key(1)), first_obs(jax.random.key(1)))


def test_spaces_follow_params():
    env = envs.make("Pendulum-v1", max_torque=1.5, max_speed=6.0)
    np.testing.assert_array_equal(env.action_space.low, np.float32([-1.5]))
    np.testing.assert_array_equal(env.action_space.high, np.float32([1.5]))
    np.testing.assert_array_equal(env.observation_space.high, np.float32([1.0, 1.0, 6.0]))
    np.testing.assert_array_equal(env.observation_space.low, np.float32([-1.0, -1.0, -6.0]))
    assert env.action_space.dtype == env.observation_space.dtype == np.float32
    # As gymnasium's PendulumEnv.__init__ builds them from its max_torque and max_speed.
    high = np.array([1.0, 1.0, 6.0], dtype=np.float32)
    assert env.observation_space.to_gymnasium() == gymnasium.spaces.Box(-high, high)
    assert env.action_space.to_gymnasium() == gymnasium.spaces.Box(-1.5, 1.5, (1,), np.float32)


def test_kwargs_reach_the_dynamics_and_time_limit():
    env = envs.make("Pendulum-v1", g=12.0, max_episode_steps=3)
    state = PendulumState(
        theta=jnp.asarray(1.0, jnp.result_type(float)),
        theta_dot=jnp.asarray(0.0, jnp.result_type(float)),
        time=jnp.zeros((), jnp.int32),
    )
    step = jax.jit(env.step)
    _, fast, *_ = step(None, state, jnp.zeros(1), env.default_params)
    _, slow, *_ = step(None, state, jnp.zeros(1), PendulumParams())
    # θ̇' = 3g/(2l)·sin θ·dt: proportional to g.
    assert float(fast.theta_dot) / float(slow.theta_dot) == pytest.approx(1.2, rel=1e-5)
    truncated = []
    for _ in range(3):
        _, state, _, _, trunc, _ = step(None, state, jnp.zeros(1), env.default_params)
        truncated.append(bool(trunc))
    assert truncated == [False, False, True]
