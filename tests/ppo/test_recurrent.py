"""Memory: the recurrent state carried by the rollout, reset where episodes start, replayed by
the update from the stored state; what a recurrent config refuses."""

import dataclasses
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxppo.config import Config, HyperParams
from jaxppo.errors import ConfigError
from jaxppo.ppo.acting import policy_inputs
from jaxppo.ppo.minibatches import epoch_minibatches, rollout_samples
from jaxppo.ppo.recurrent import episode_starts, unroll
from jaxppo.ppo.rollout import rollout
from jaxppo.ppo.update import make_components, make_init, make_train
from tests import probes

# CartPole's episodes end every few dozen steps under an untrained policy: 64 steps of 4 envs
# cross several episode starts.
GRU = Config(env="CartPole-v1", total_steps=2 * 256, num_envs=4, num_steps=64,
             minibatch_size=128, num_epochs=2, hidden_sizes=(8,), memory="gru")  # fmt: skip


@pytest.fixture(scope="module", params=["gru", "lstm"])
def collected(request):
    config = dataclasses.replace(GRU, memory=request.param)
    parts = make_components(config)
    state = make_init(config)(jax.random.key(0), HyperParams())
    carry, traj = jax.jit(
        lambda s: rollout(
            jax.random.key(1),
            s.env,
            s.params,
            None,
            vec_env=parts.vec_env,
            env_params=parts.env_params,
            network=parts.network,
            num_steps=config.num_steps,
        )  # fmt: skip
    )(state)
    return config, parts, state, carry, traj


def test_the_state_is_reset_where_an_episode_starts_as_a_hand_rolled_loop_does(collected):
    config, parts, state, carry, traj = collected
    done = np.asarray(traj.terminated | traj.truncated)
    assert done.sum() >= 4  # episodes did start inside the rollout
    network, memory = parts.network, state.env.memory
    assert memory.shape == (config.num_envs, network.state_size) and not memory.any()
    for t in range(config.num_steps):  # one step at a time, resets by hand
        out, memory = network.step(state.params, memory, traj.obs[t])
        np.testing.assert_allclose(out.value, traj.value[t], rtol=1e-5, atol=1e-6)
        logp = network.distribution.log_prob(out.dist, traj.action[t])
        np.testing.assert_allclose(logp, traj.log_prob[t], rtol=1e-5, atol=1e-6)
        final = network.step(state.params, memory, traj.final_obs[t])[0].value
        np.testing.assert_allclose(final, traj.final_value[t], rtol=1e-5, atol=1e-6)
        memory = jnp.where(done[t][:, None], 0.0, memory)
    np.testing.assert_allclose(carry.memory, memory, rtol=1e-5, atol=1e-6)


def test_the_update_replays_each_sequence_from_its_stored_state(collected):
    config, parts, state, _, traj = collected
    done = traj.terminated | traj.truncated
    out = unroll(parts.network, state.params, state.env.memory, traj.obs, episode_starts(done))
    np.testing.assert_allclose(out.value, traj.value, rtol=1e-5, atol=1e-6)
    # Minibatches are whole sequences: each holds minibatch_size / T envs' rollouts, and the
    # stored state of those envs.
    adv = type("Adv", (), {"advantages": traj.value, "targets": traj.value})
    samples = rollout_samples(config, policy_inputs(None, traj.obs), traj, adv, state.env.memory)
    batches = epoch_minibatches(jax.random.key(3), samples, config)
    per = config.minibatch_size // config.num_steps
    steps = config.num_epochs * config.num_minibatches
    assert batches.obs.shape == (steps, config.num_steps, per, 4)
    assert batches.memory.shape == (steps, per, parts.network.state_size)
    for b in range(steps):  # each minibatch's columns are whole envs' sequences
        for j in range(per):
            env = int(np.flatnonzero((traj.obs[0] == batches.obs[b, 0, j]).all(-1))[0])
            np.testing.assert_array_equal(batches.obs[b, :, j], traj.obs[:, env])
            np.testing.assert_array_equal(batches.first[b, :, j], episode_starts(done)[:, env])


def test_memory_is_what_solves_a_task_that_needs_it(monkeypatch):
    probes.registered(monkeypatch)
    config = Config(env=probes.RecallReward.id, total_steps=80 * 128, num_envs=8, num_steps=16,
                    minibatch_size=64, num_epochs=4, hidden_sizes=(16,))  # fmt: skip
    hp = HyperParams(lr=3e-3, gamma=0.9)
    returns = {}
    for memory in ("none", "gru"):
        run = jax.jit(make_train(dataclasses.replace(config, memory=memory)))
        _, metrics = run(jax.random.key(0), hp)
        returns[memory] = float(np.asarray(metrics.episode_return)[-10:].mean())
    assert returns["gru"] > 0.95 and returns["none"] < 0.65, returns


@pytest.mark.parametrize(
    "change, says",
    [
        ({"minibatch_size": 32}, "minibatch_size a multiple of num_steps (64)"),
        ({"shared_backbone": False}, "shared_backbone true"),
        ({"env": "gym:CartPole-v1"}, "env_backend jax"),
    ],
)
def test_what_a_recurrent_config_refuses_is_one_line(change, says):
    with pytest.raises(ConfigError, match="^" + re.escape(f"memory='gru' needs {says}")):
        dataclasses.replace(GRU, **change).validate()
