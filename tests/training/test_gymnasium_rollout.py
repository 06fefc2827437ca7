"""The gymnasium rollout backend: real transitions, truncation bootstrap, same shapes as jax."""

import dataclasses

import jax
import numpy as np
import pytest

from jaxppo.config import HyperParams
from jaxppo.envs import angle_normalize
from jaxppo.errors import ConfigError
from jaxppo.ppo.rollout import rollout
from jaxppo.ppo.update import _bootstrap_values, make_components, make_init, make_train
from jaxppo.training.gymnasium_rollout import GymnasiumRollout
from tests.helpers import PAST_TRUNCATION as CONFIG


@pytest.fixture(scope="module")
def collected():
    parts = make_components(CONFIG)
    state = jax.jit(make_init(CONFIG))(jax.random.key(0), HyperParams())
    gym = GymnasiumRollout("Pendulum-v1", CONFIG.num_envs, parts.network, seed=0)
    carry, traj = gym.collect(
        jax.random.key(1), gym.initial_carry(), state.params, None, CONFIG.num_steps
    )
    gym.close()
    return parts, state, carry, traj


def test_transitions_are_real_physics(collected):
    _, _, _, traj = collected
    obs, action = np.asarray(traj.obs, np.float64), np.asarray(traj.action, np.float64)
    theta = np.arctan2(obs[..., 1], obs[..., 0])
    u = np.clip(action[..., 0], -2.0, 2.0)
    cost = np.asarray(angle_normalize(theta)) ** 2 + 0.1 * obs[..., 2] ** 2 + 0.001 * u**2
    np.testing.assert_allclose(traj.reward, -cost, rtol=1e-4, atol=1e-4)
    # Within an episode the next observation is where the step arrived.
    same = ~np.asarray(traj.truncated[:-1] | traj.terminated[:-1])
    np.testing.assert_array_equal(
        np.asarray(traj.final_obs[:-1])[same], np.asarray(traj.obs[1:])[same]
    )


def test_truncation_is_step_200_and_final_obs_is_pre_reset(collected):
    _, _, _, traj = collected
    truncated = np.asarray(traj.truncated)
    assert truncated[199].all() and truncated.sum() == CONFIG.num_envs
    assert not np.asarray(traj.terminated).any()
    final, reset = np.asarray(traj.final_obs[199]), np.asarray(traj.obs[200])
    assert np.all(np.abs(reset[:, 2]) <= 1.0)  # a fresh reset: |θ̇| ≤ 1
    assert not np.allclose(final, reset)
    # The final observation continues the episode: θ̇ moves by at most 15·dt + 3·2·dt per step.
    assert np.all(np.abs(final[:, 2] - np.asarray(traj.obs[199])[:, 2]) <= 1.05)
    assert np.all(np.asarray(traj.episode_return)[199] < 0)


def test_truncation_bootstraps_from_the_final_observation(collected):
    parts, state, carry, traj = collected
    last_value = parts.network.apply(state.params, carry.obs).value
    next_value = np.asarray(_bootstrap_values(parts, state.params, None, traj, last_value))
    final_value = np.asarray(parts.network.apply(state.params, traj.final_obs[199]).value)
    np.testing.assert_allclose(next_value[199], final_value, rtol=1e-6)
    np.testing.assert_allclose(next_value[:199], np.asarray(traj.value[1:200]), rtol=1e-6)


def test_shapes_and_dtypes_match_the_jax_backend(collected):
    parts, state, _, traj = collected
    _, jax_traj = rollout(
        jax.random.key(1),
        state.env,
        state.params,
        None,
        vec_env=parts.vec_env,
        env_params=parts.env_params,
        network=parts.network,
        num_steps=CONFIG.num_steps,
    )
    assert jax.tree_util.tree_structure(traj) == jax.tree_util.tree_structure(jax_traj)
    for name in traj._fields:
        ours, theirs = getattr(traj, name), getattr(jax_traj, name)
        if theirs is not None:  # an unmasked env's rollouts store no action mask
            assert ours.shape == theirs.shape and ours.dtype == theirs.dtype, name


def test_gymnasium_backend_trains_through_the_driver(tmp_path):
    from jaxppo.analysis.policy import load_policy
    from jaxppo.training.trainer import train

    config = dataclasses.replace(CONFIG, env_backend="gymnasium")
    result = train(config, HyperParams(), seed=0, out_dir=tmp_path / "g", progress=False)
    assert result.metrics["update"].shape == (1, config.num_updates)
    assert np.isfinite(result.metrics["value_loss"]).all()
    assert load_policy(tmp_path / "g")(np.zeros(3, np.float32)).shape == (1,)
    with pytest.raises(ConfigError, match="resume"):
        train(None, out_dir=tmp_path / "g", resume=True)


def test_make_train_refuses_the_gymnasium_backend():
    with pytest.raises(ConfigError, match="env_backend"):
        make_train(dataclasses.replace(CONFIG, env_backend="gymnasium"))
