"""GAE against hand computations and a plain NumPy loop."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxppo.ppo.gae import gae


def _gold_mine(gae_lambda):
    # The article's example: rewards 0, 0, 100; values 10, 10, 10; terminates after step 3.
    reward = jnp.array([[0.0], [0.0], [100.0]])
    value = jnp.full((3, 1), 10.0)
    next_value = jnp.array([[10.0], [10.0], [10.0]])  # ignored at the terminal step
    terminated = jnp.array([[False], [False], [True]])
    return gae(reward, value, next_value, terminated, terminated, 0.9, gae_lambda)


@pytest.mark.parametrize("gae_lambda, target", [(0.0, 9.0), (1.0, 81.0), (0.5, 26.775)])
@pytest.mark.parametrize("jit", [False, True])
def test_gold_mine_targets(gae_lambda, target, jit):
    fn = jax.jit(_gold_mine) if jit else _gold_mine
    out = fn(gae_lambda)
    assert float(out.targets[0, 0]) == pytest.approx(target, abs=1e-4)


def _numpy_gae(reward, value, next_value, terminated, done, gamma, lam):
    T, B = reward.shape
    adv = np.zeros((T, B))
    last = np.zeros(B)
    for t in reversed(range(T)):
        delta = reward[t] + gamma * (1 - terminated[t]) * next_value[t] - value[t]
        last = delta + gamma * lam * (1 - done[t]) * last
        adv[t] = last
    return adv


def _random_inputs(seed, T=50, B=4):
    rng = np.random.default_rng(seed)
    reward = rng.normal(size=(T, B))
    value = rng.normal(size=(T, B))
    next_value = rng.normal(size=(T, B))
    terminated = rng.random((T, B)) < 0.05
    truncated = (rng.random((T, B)) < 0.05) & ~terminated
    return reward, value, next_value, terminated, truncated


@pytest.mark.parametrize("seed", range(3))
def test_scan_matches_numpy_loop(seed):
    reward, value, next_value, terminated, truncated = _random_inputs(seed)
    done = terminated | truncated
    ours = gae(
        *(jnp.asarray(x, jnp.float32) for x in (reward, value, next_value)),
        jnp.asarray(terminated),
        jnp.asarray(done),
        0.99,
        0.95,
    )
    ref = _numpy_gae(reward, value, next_value, terminated, done, 0.99, 0.95)
    np.testing.assert_allclose(ours.advantages, ref, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(ours.targets, ref + value, rtol=1e-4, atol=1e-4)


def test_truncation_bootstraps_but_termination_does_not():
    # One step that ends the episode, with V(final obs) = 5.
    reward, value, next_value = (jnp.array([[1.0]]), jnp.array([[0.0]]), jnp.array([[5.0]]))
    yes, no = jnp.array([[True]]), jnp.array([[False]])
    truncated = gae(reward, value, next_value, no, yes, 0.9, 0.95)
    terminated = gae(reward, value, next_value, yes, yes, 0.9, 0.95)
    assert float(truncated.advantages[0, 0]) == pytest.approx(1.0 + 0.9 * 5.0)
    assert float(terminated.advantages[0, 0]) == pytest.approx(1.0)


def test_done_stops_the_recursion():
    reward = jnp.array([[0.0], [10.0]])
    value = jnp.zeros((2, 1))
    next_value = jnp.zeros((2, 1))
    done = jnp.array([[True], [False]])
    out = gae(reward, value, next_value, jnp.zeros((2, 1), bool), done, 0.9, 1.0)
    assert float(out.advantages[0, 0]) == 0.0  # the 10 after the boundary does not leak back


def test_rejects_batch_major_input():
    with pytest.raises(ValueError, match=r"\[T, B\]"):
        gae(jnp.zeros(5), jnp.zeros(5), jnp.zeros(5), jnp.zeros(5), jnp.zeros(5), 0.9, 0.9)
