"""Learning, asserted in seconds: PPO on the probe environments (`tests/probes.py`) learns
the value or policy each one's answer is known for, within a tolerance."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxppo.config import Config, HyperParams
from jaxppo.ppo.update import make_components, make_train
from tests import probes

# 8 envs x 16 steps = 128-sample updates, 60 of them (each probe settles in about 40).
PROBE = Config(
    total_steps=60 * 128,
    num_envs=8,
    num_steps=16,
    minibatch_size=64,
    num_epochs=4,
    hidden_sizes=(16,),
)
HPARAMS = HyperParams(lr=3e-3, gamma=0.9)


@pytest.fixture(autouse=True)
def _probes_registered(monkeypatch):
    probes.registered(monkeypatch)


def _train(env_id: str, **config) -> tuple:
    """`(value(obs), P(action 1 | obs))` of the trained network, as functions of one float."""
    config = dataclasses.replace(PROBE, env=env_id, **config)
    state, _ = jax.jit(make_train(config))(jax.random.key(0), HPARAMS)
    network = make_components(config).network

    def out(obs: float):
        result = network.apply(state.params, jnp.full((1, 1), obs, jnp.float32))
        p_one = jax.nn.softmax(result.dist.head[0])[1]
        return float(result.value[0]), float(p_one)

    return out


def test_a_constant_reward_is_the_value():
    value, _ = _train(probes.ConstantReward.id)(0.0)
    assert value == pytest.approx(1.0, abs=0.05)


def test_the_value_follows_the_observation():
    out = _train(probes.ObservedReward.id)
    assert out(-1.0)[0] == pytest.approx(-1.0, abs=0.1)
    assert out(1.0)[0] == pytest.approx(1.0, abs=0.1)


def test_the_policy_picks_the_rewarded_action():
    value, p_one = _train(probes.ActionReward.id)(0.0)
    assert p_one > 0.95
    assert value == pytest.approx(1.0, abs=0.15)


def test_credit_reaches_the_step_before_the_reward():
    out = _train(probes.DelayedReward.id)
    value_first, p_one = out(0.0)
    assert p_one > 0.9  # step 0's choice, rewarded only one step later
    assert value_first == pytest.approx(HPARAMS.gamma * 1.0, abs=0.15)
    assert out(1.0)[0] == pytest.approx(1.0, abs=0.15)


def test_a_time_limit_is_bootstrapped_not_terminated():
    infinite = 1.0 / (1.0 - HPARAMS.gamma)  # 10: what the value is when bootstrapped
    bootstrapped, _ = _train(probes.TimeLimit.id)(0.0)
    assert bootstrapped == pytest.approx(infinite, rel=0.1)
    # The control: treating the limit as a termination learns the mean of the partial sums.
    limit = probes.TimeLimit.LIMIT
    partial = np.mean([(1 - HPARAMS.gamma**k) / (1 - HPARAMS.gamma) for k in range(1, limit + 1)])
    terminated, _ = _train(probes.TimeLimit.id, bootstrap_truncation=False)(0.0)
    assert terminated == pytest.approx(partial, rel=0.15)


def _trained(env_id: str, **config):
    """The final state and metrics of a probe run, with its config."""
    config = dataclasses.replace(PROBE, env=env_id, **config)
    state, metrics = jax.jit(make_train(config))(jax.random.key(0), HPARAMS)
    return config, state, metrics


def test_a_masked_action_is_never_sampled_and_the_policy_learns_within_the_mask():
    # Every episode is one step, so a training return above 1 means an illegal action paid.
    config, state, metrics = _trained(probes.MaskedReward.id)
    returns = np.asarray(metrics.episode_return)
    assert returns.max() <= 1.0, returns.max()
    assert returns[-10:].mean() == pytest.approx(0.5, abs=0.06)
    network = make_components(config).network
    legal_at_plus = jnp.asarray([[True, True, True]])
    out = network.apply(state.params, jnp.ones((1, 1), jnp.float32), legal_at_plus)
    assert jax.nn.softmax(out.dist.head[0])[2] > 0.9  # it learned action 2 where it is legal
    # With the mask off, the same probe teaches the illegal action: the mask was what held.
    _, _, unmasked = _trained(probes.MaskedReward.id, action_mask="off")
    assert np.asarray(unmasked.episode_return)[-10:].mean() > 2.0


def test_each_dimension_of_a_factored_action_learns_its_own_choice():
    config, state, metrics = _trained(probes.FactoredReward.id)
    assert np.asarray(metrics.episode_return)[-10:].mean() > 1.9
    network = make_components(config).network
    for sign, wanted in ((-1.0, [2, 0]), (1.0, [2, 1])):
        out = network.apply(state.params, jnp.full((1, 1), sign, jnp.float32))
        assert network.distribution.mode(out.dist)[0].tolist() == wanted


def test_a_cnn_torso_learns_where_the_lit_cell_is():
    config, state, metrics = _trained(probes.GridReward.id, torso="cnn", hidden_sizes=(16,))
    assert np.asarray(metrics.episode_return)[-10:].mean() > 0.95
    assert "conv" in make_components(config).network.unravel(state.params)["torso"]
