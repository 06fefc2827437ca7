"""Acting: the one action draw (training) and `make_act` (evaluation), jitted or not."""

import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats as scipy_stats

from jaxppo import envs
from jaxppo.ppo.acting import make_act, policy_inputs, sample_action
from jaxppo.ppo.normalization import init_stats, normalize, update_stats
from jaxppo.ppo.rollout import EnvCarry, empty_transition, rollout
from jaxppo.ppo.update import make_components
from tests.helpers import TINY

ENV = envs.make("Pendulum-v1")


@pytest.fixture(scope="module")
def network():
    return make_components(TINY).network


OBS = jax.random.normal(jax.random.key(3), (50, 3), jnp.float32)


@pytest.fixture(scope="module")
def params(network):
    """Random weights (log_std away from 0) whose means spread well beyond the ±2 torque
    bound around a median of 0, so that some actions are clipped and others not."""
    init = network.init(jax.random.key(1))
    flat = 2.0 * jax.random.normal(jax.random.key(0), init.shape, init.dtype)
    tree = network.unravel(flat)
    median = jnp.median(network.apply(flat, OBS).dist.head)
    tree["policy_mean"]["bias"] = tree["policy_mean"]["bias"] - median
    return jax.flatten_util.ravel_pytree(tree)[0]


@pytest.fixture(scope="module")
def obs_stats():
    batch = 0.2 + 1.2 * jax.random.normal(jax.random.key(2), (64, 3))
    return update_stats(init_stats(3), batch)


@pytest.mark.parametrize("jit", [False, True])
@pytest.mark.parametrize("normalized", [False, True])
def test_deterministic_act_is_the_clipped_mean(network, params, obs_stats, jit, normalized):
    stats = obs_stats if normalized else None
    act = make_act(network)
    act = jax.jit(act) if jit else act
    action = np.asarray(act(params, stats, OBS, jax.random.key(4)))
    inputs = normalize(obs_stats, OBS) if normalized else OBS
    mean = np.asarray(network.apply(params, inputs).dist.head)
    assert action.shape == (50, 1) and action.dtype == np.float32
    assert (np.abs(mean) > 2).any() and (np.abs(mean) < 2).any()  # both cases are exercised
    np.testing.assert_allclose(action, np.clip(mean, -2.0, 2.0), rtol=1e-6, atol=1e-6)
    # The key is ignored, and one observation works without a batch axis.
    np.testing.assert_array_equal(action, act(params, stats, OBS, jax.random.key(5)))
    np.testing.assert_allclose(act(params, stats, OBS[0], None), action[0], rtol=1e-6)


@pytest.mark.parametrize("jit", [False, True])
def test_stochastic_act_is_the_clipped_sample(network, params, obs_stats, jit):
    act = make_act(network, stochastic=True)
    act = jax.jit(act) if jit else act
    key = jax.random.key(6)
    action = np.asarray(act(params, obs_stats, OBS, key))
    noise = jax.random.normal(key, (50, 1))
    sample = sample_action(network, params, obs_stats, OBS, noise)
    np.testing.assert_allclose(action, np.clip(sample.action, -2.0, 2.0), rtol=1e-6, atol=1e-6)
    assert not np.array_equal(action, act(params, obs_stats, OBS, jax.random.key(7)))


@pytest.mark.parametrize("jit", [False, True])
def test_sample_matches_its_log_prob_and_value(network, params, obs_stats, jit):
    draw = jax.jit(sample_action, static_argnums=0) if jit else sample_action
    noise = jax.random.normal(jax.random.key(8), (50, 1))
    action, log_prob, value, memory = draw(network, params, obs_stats, OBS, noise)
    assert memory is None  # a network without memory has no state to pass on
    out = network.apply(params, policy_inputs(obs_stats, OBS))
    std = np.exp(np.asarray(out.dist.log_std, np.float64))
    mean = np.asarray(out.dist.head, np.float64)
    np.testing.assert_allclose(action, mean + std * np.asarray(noise), rtol=1e-5, atol=1e-6)
    expected = scipy_stats.norm.logpdf(np.asarray(action, np.float64), mean, std).sum(-1)
    np.testing.assert_allclose(log_prob, expected, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(value, out.value, rtol=1e-6)
    assert action.shape == (50, 1) and log_prob.shape == (50,) and value.shape == (50,)


def test_rollout_records_what_sample_action_draws(network, params):
    parts = make_components(TINY)
    obs, env_state = parts.vec_env.reset(jax.random.key(9), parts.env_params)
    carry = EnvCarry(env_state, obs, jnp.zeros((TINY.num_envs,)))
    run = jax.jit(
        lambda key, carry: rollout(
            key,
            carry,
            params,
            None,
            vec_env=parts.vec_env,
            env_params=parts.env_params,
            network=network,
            num_steps=8,
        )
    )
    _, traj = run(jax.random.key(10), carry)
    out = network.apply(params, traj.obs)
    noise = (traj.action - out.dist.head) / jnp.exp(out.dist.log_std)
    again = sample_action(network, params, None, traj.obs, noise)
    np.testing.assert_allclose(again.log_prob, traj.log_prob, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(again.value, traj.value, rtol=1e-5, atol=1e-5)


def test_empty_transition_is_shaped_like_a_rollout():
    parts = make_components(TINY)
    state = parts.vec_env.reset(jax.random.key(0), parts.env_params)
    carry = EnvCarry(state[1], state[0], jnp.zeros((TINY.num_envs,)))
    params = parts.network.init(jax.random.key(1))
    _, shapes = jax.eval_shape(
        lambda: rollout(
            jax.random.key(2),
            carry,
            params,
            None,
            vec_env=parts.vec_env,
            env_params=parts.env_params,
            network=parts.network,
            num_steps=TINY.num_steps,
        )
    )
    empty = empty_transition(
        TINY.num_steps, TINY.num_envs, ENV.observation_space.shape, parts.network.distribution
    )
    for name in shapes._fields:
        ours, theirs = getattr(empty, name), getattr(shapes, name)
        if theirs is None:  # an unmasked rollout stores no action mask
            assert ours is None, name
            continue
        assert ours.shape == theirs.shape, name
        # Under x64 the network (hence action, log_prob, value) is float64; the gymnasium
        # backend, which this template compiles `learn` for, hands over float32 throughout.
        assert ours.dtype == theirs.dtype or jax.config.jax_enable_x64, name
        assert not np.asarray(ours).any(), name
