"""gymnasium's classic-control family end to end: every native env trains, evaluates in
gymnasium, renders and plots; Discrete policies hand gymnasium integers; both backends draw
the same action noise."""

import dataclasses

import gymnasium
import jax
import numpy as np
import pytest

from jaxppo import envs
from jaxppo.analysis.evaluate import evaluate_gymnasium
from jaxppo.analysis.policy import load_policy
from jaxppo.config import HyperParams
from jaxppo.ppo.acting import sample_action
from jaxppo.ppo.update import make_components, make_init
from jaxppo.training.gymnasium_rollout import GymnasiumRollout
from jaxppo.training.trainer import train
from tests import helpers
from tests.launch import in_process

NEW_ENVS = ("CartPole-v1", "Acrobot-v1", "MountainCar-v0", "MountainCarContinuous-v0")
TINY = dataclasses.replace(helpers.TINY, total_steps=2 * 256, num_steps=64, minibatch_size=64)


def _ids():
    return [e for e in NEW_ENVS if e in envs.registered_ids()]


# CartPole-v1 (Discrete) and MountainCarContinuous-v0 (Box) in the default suite, the others
# in the slow tier.
@pytest.mark.parametrize(
    "env_id", helpers.env_params(_ids(), default=("CartPole-v1", "MountainCarContinuous-v0"))
)
def test_each_env_trains_and_its_policy_acts_in_gymnasium(env_id, tmp_path):
    config = dataclasses.replace(TINY, env=env_id)
    result = train(config, HyperParams(), seed=0, out_dir=tmp_path / "run", progress=False)
    assert (tmp_path / "run" / "curve.png").is_file()
    policy = load_policy(result.run_dir)
    gym = gymnasium.make(env_id)
    obs, _ = gym.reset(seed=0)
    action = policy(obs)
    assert gym.action_space.contains(action), (action, type(action))
    batch = policy(np.stack([obs, obs]))
    assert batch.shape == (2, *gym.action_space.shape)
    if isinstance(gym.action_space, gymnasium.spaces.Discrete):
        assert isinstance(action, np.int64) and batch.dtype == np.int64
    else:
        assert action.dtype == np.float32
    gym.step(action)
    gym.close()
    parts = make_components(config)
    result = evaluate_gymnasium(policy.act_fn, policy.params, policy.obs_stats, env_id, 2, seed=0)
    assert result.returns.shape == (2,) and np.all(np.isfinite(result.returns))
    del parts


def test_gymnasium_rollout_draws_the_jax_backends_gumbel_noise():
    config = dataclasses.replace(TINY, env="CartPole-v1")
    parts = make_components(config)
    state = jax.jit(make_init(config))(jax.random.key(0), HyperParams())
    gym = GymnasiumRollout("CartPole-v1", config.num_envs, parts.network, seed=3)
    key = jax.random.key(7)
    _, traj = gym.collect(key, gym.initial_carry(), state.params, None, config.num_steps)
    gym.close()
    noise_key, _ = jax.random.split(key)
    noise = parts.network.distribution.draw_noise(noise_key, (config.num_steps, config.num_envs))
    again = jax.vmap(lambda o, n: sample_action(parts.network, state.params, None, o, n))(
        traj.obs, noise
    )
    np.testing.assert_array_equal(np.asarray(traj.action), np.asarray(again.action))
    assert traj.action.dtype == np.int32 and set(np.unique(traj.action)) <= {0, 1}
    # CartPole terminates (never truncates this early); the final obs is past the threshold.
    terminated = np.asarray(traj.terminated)
    assert terminated.any() and not np.asarray(traj.truncated).any()
    final = np.asarray(traj.final_obs)[terminated]
    assert np.all((np.abs(final[:, 0]) > 2.4) | (np.abs(final[:, 2]) > 12 * 2 * np.pi / 360))


def test_gymnasium_backend_trains_a_discrete_env(tmp_path):
    config = dataclasses.replace(TINY, env="CartPole-v1", env_backend="gymnasium")
    result = train(config, HyperParams(), seed=0, out_dir=tmp_path / "gym", progress=False)
    assert np.isfinite(result.metrics["policy_loss"]).all()
    assert result.metrics["episodes"].sum() > 0


SMALL_FLAGS = ["--env", "CartPole-v1", *helpers.SMALL_FLAGS]


def test_cartpole_renders_with_gymnasiums_renderer(tmp_path, capsys):
    pytest.importorskip("pygame")
    run = tmp_path / "run"
    assert in_process(capsys, "train", *SMALL_FLAGS, "--out", run).returncode == 0
    gif = tmp_path / "episode.gif"
    done = in_process(capsys, "eval", run, "--render", gif, "--render-size", "120")
    assert done.returncode == 0, done.stderr
    from PIL import Image

    with Image.open(gif) as image:
        assert image.n_frames >= 8 and image.size[0] == 120  # CartPole falls within 8+ steps


def test_jax_backend_is_refused_nowhere_and_unknown_ids_list_the_family():
    with pytest.raises(ValueError, match="CartPole-v1"):
        envs.make("CartPole-v9")
    for env_id in _ids():
        env = envs.make(env_id)
        assert env.solved_return[0] == gymnasium.spec(env_id).reward_threshold
    pendulum = envs.make("Pendulum-v1").solved_return
    assert pendulum[0] == -200 and "jaxppo" in pendulum[1]
