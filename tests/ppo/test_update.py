"""The update: one trace, jit == eager, vmap over seeds == separate runs, determinism."""

import dataclasses
import functools

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxppo.config import HyperParams, stack_hparams
from jaxppo.ppo.optimizer import grad_steps_per_update, learning_rate
from jaxppo.ppo.update import make_init, make_train, make_update, split_update_key
from tests.helpers import TINY

# The module's one trained program (every test below that trains shares its compile): TINY for
# 8 updates, so each of the 4 envs crosses Pendulum's 200-step limit once, with the learning
# rate annealed, so the recorded rate shows the traced lr under the schedule.
RUN = dataclasses.replace(TINY, total_steps=8 * 128, anneal_lr=True)


def _leaves_equal(a, b):
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b), strict=True):
        if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            x, y = jax.random.key_data(x), jax.random.key_data(y)
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_update_traces_once_for_any_hyperparameters():
    update = chex.assert_max_traces(make_update(TINY), n=1)
    jitted = jax.jit(update)
    init = jax.jit(make_init(TINY))
    for lr, gamma in [(3e-4, 0.99), (1e-3, 0.9), (5e-3, 0.5)]:
        state = init(jax.random.key(0), HyperParams(lr=lr, gamma=gamma))
        state, metrics = jitted(state)
        state, metrics = jitted(state)
        assert int(state.update_step) == 2


def test_jit_and_eager_agree():
    init, update = make_init(TINY), make_update(TINY)
    state = jax.jit(init)(jax.random.key(1), HyperParams())
    jit_state, jit_metrics = jax.jit(update)(state)
    eager_state, eager_metrics = update(state)
    np.testing.assert_allclose(jit_state.params, eager_state.params, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(jit_metrics.value_loss, eager_metrics.value_loss, rtol=1e-4)
    np.testing.assert_array_equal(jit_metrics.episodes, eager_metrics.episodes)


@functools.cache
def _train_jitted():
    """`make_train(RUN)` jitted, shared by the tests of one process."""
    return jax.jit(make_train(RUN))


def _annealed_rates(lr: float) -> list:
    """The learning rate each of RUN's updates records: the schedule at its last grad step."""
    steps = grad_steps_per_update(RUN)
    total = RUN.num_updates * steps
    return [_old_linear_rate(lr, (u + 1) * steps - 1, total) for u in range(RUN.num_updates)]


def test_vmap_over_seeds_and_hyperparameters_equals_separate_runs_in_one_compile():
    # One program vmapped over both the key and the hyperparameters: agents 0 and 1 share
    # hyperparameters and differ in seed, agents 1 and 2 share the seed and differ in them.
    train = chex.assert_max_traces(make_train(RUN), n=1)
    keys = jnp.stack([jax.random.key(7), jax.random.key(8), jax.random.key(8)])
    per_agent = [HyperParams(), HyperParams(), HyperParams(lr=1e-3, gamma=0.9)]
    hps = stack_hparams(per_agent)
    assert hps.lr.shape == (3,) and hps.clip_eps.shape == (3,)
    states, metrics = jax.jit(jax.vmap(train))(keys, hps)
    assert states.params.shape[0] == 3
    single = _train_jitted()
    for i, hp in enumerate(per_agent):
        state_i, metrics_i = single(keys[i], hp)
        np.testing.assert_allclose(states.params[i], state_i.params, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(metrics.value_loss[i], metrics_i.value_loss, rtol=1e-4)
        # The lr is traced, per agent, under the static schedule.
        np.testing.assert_allclose(metrics.learning_rate[i], _annealed_rates(hp.lr), rtol=1e-5)
    assert not np.allclose(states.params[0], states.params[1])  # seeds differ
    assert not np.allclose(states.params[1], states.params[2])  # hyperparameters differ


def test_same_seed_is_bit_identical_and_different_seeds_differ():
    train = _train_jitted()
    a, ma = train(jax.random.key(3), HyperParams())
    b, mb = train(jax.random.key(3), HyperParams())
    c, _ = train(jax.random.key(4), HyperParams())
    _leaves_equal(a, b)
    _leaves_equal(ma, mb)
    assert not np.array_equal(np.asarray(a.params), np.asarray(c.params))


def test_metrics_are_sane():
    _, metrics = _train_jitted()(jax.random.key(0), HyperParams())
    assert metrics.env_steps.tolist() == [128 * (i + 1) for i in range(8)]
    assert int(metrics.episodes.sum()) == 4 * (8 * 32 // 200)  # every env truncates at 200
    finite = np.asarray(metrics.episode_return)[np.isfinite(metrics.episode_return)]
    assert finite.size and np.all(finite < 0) and np.all(finite > -16.3 * 200)
    assert np.all(np.asarray(metrics.params_finite))
    np.testing.assert_allclose(metrics.learning_rate, _annealed_rates(3e-4), rtol=1e-5)


def _old_linear_rate(lr, step, total):
    """The hand-written schedule `learning_rate` had before optax's `linear_schedule`."""
    return lr * jnp.maximum(0.0, 1.0 - jnp.asarray(step, jnp.int32) / total)


def test_annealed_rate_is_the_linear_schedule_to_zero():
    config = dataclasses.replace(TINY, anneal_lr=True)
    total = config.num_updates * grad_steps_per_update(config)  # 3 updates x 2 x 4 = 24
    hp = HyperParams(lr=2e-3)
    for step in [0, 1, 7, total // 2, total - 1, total, total + 5]:
        rate = learning_rate(config, hp, jnp.asarray(step, jnp.int32))
        np.testing.assert_array_equal(rate, _old_linear_rate(2e-3, step, total))
    assert float(learning_rate(config, hp, jnp.asarray(0))) == pytest.approx(2e-3)
    assert float(learning_rate(config, hp, jnp.asarray(total))) == 0.0
    assert float(learning_rate(TINY, hp, jnp.asarray(total))) == pytest.approx(2e-3)


def test_update_splits_its_key_once_into_three():
    key = jax.random.key(11)
    keys = split_update_key(key)
    expected = jax.random.split(key, 3)
    for got, want in zip(keys, expected, strict=True):
        np.testing.assert_array_equal(jax.random.key_data(got), jax.random.key_data(want))
    state = jax.jit(make_init(TINY))(jax.random.key(12), HyperParams())
    new_state, _ = jax.jit(make_update(TINY))(state)
    np.testing.assert_array_equal(
        jax.random.key_data(new_state.key), jax.random.key_data(split_update_key(state.key).next)
    )
