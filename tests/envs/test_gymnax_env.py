"""gymnax's envs behind jaxppo's interface (`envs.make("gymnax:<name>")`)."""

import json
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxppo import envs
from jaxppo.config import Config, HyperParams
from jaxppo.envs.spaces import Box, Discrete
from jaxppo.errors import ConfigError
from tests.helpers import hide_package
from tests.launch import in_process


@pytest.fixture(scope="module")
def gymnax():
    return pytest.importorskip("gymnax", reason="needs the gymnax extra")


def _rollout(env, actions, params=None):
    """`(obs, reward, terminated, truncated)` of stepping `actions` from a reset (no auto-reset)."""
    params = env.default_params if params is None else params
    _, state = env.reset(jax.random.key(0), params)

    def body(state, inputs):
        key, action = inputs
        obs, state, reward, terminated, truncated, _ = env.step(key, state, action, params)
        return state, (obs, reward, terminated, truncated)

    keys = jax.random.split(jax.random.key(1), len(actions))
    return jax.jit(lambda s: jax.lax.scan(body, s, (keys, actions))[1])(state)


def test_without_gymnax_a_gymnax_id_is_one_line(monkeypatch):
    hide_package(monkeypatch, "gymnax")
    expected = "gymnax:Catch-bsuite needs the gymnax extra: pip install -e '.[gymnax]'"
    with pytest.raises(ValueError) as info:
        envs.make("gymnax:Catch-bsuite")
    assert str(info.value) == expected
    with pytest.raises(ConfigError) as info:
        Config(env="gymnax:Catch-bsuite").validate()
    assert str(info.value) == expected


def test_spaces_are_jaxppo_s_and_observations_flat(gymnax):
    catch = envs.make("gymnax:Catch-bsuite")
    assert catch.id == "gymnax:Catch-bsuite" and isinstance(catch.action_space, Discrete)
    assert catch.action_space.n == 3
    breakout = envs.make("gymnax:Breakout-MinAtar")  # a 10x10x4 grid of booleans
    assert breakout.observation_space.shape == (400,)
    obs, state = breakout.reset(jax.random.key(0), breakout.default_params)
    assert obs.shape == (400,) and obs.dtype == jnp.float32
    assert np.array_equal(breakout.observe(state, breakout.default_params), obs)
    pendulum = envs.make("gymnax:Pendulum-v1")
    assert isinstance(pendulum.action_space, Box) and pendulum.action_space.shape == (1,)
    assert envs.make("gymnax:Catch-bsuite") == catch and hash(catch) == hash(
        envs.make("gymnax:Catch-bsuite")
    )


def test_params_are_gymnax_s_and_kwargs_override_them(gymnax):
    env = envs.make("gymnax:Pendulum-v1", max_steps_in_episode=20, max_speed=4.0)
    assert env.default_params.max_episode_steps == 20
    assert env.default_params.inner.max_speed == 4.0
    alias = envs.make("gymnax:Pendulum-v1", max_episode_steps=20)  # jaxppo's usual name
    assert alias.default_params.max_episode_steps == 20
    with pytest.raises(
        ValueError, match=r"unknown parameter 'bogus'; known parameters: .*max_speed"
    ):
        envs.make("gymnax:Pendulum-v1", bogus=1)
    with pytest.raises(ValueError, match="max_speed must be a finite number"):
        envs.make("gymnax:Pendulum-v1", max_speed="fast")
    with pytest.raises(
        ValueError, match="unknown gymnax env 'Nope'; gymnax's envs: .*Catch-bsuite"
    ):
        envs.make("gymnax:Nope")
    with pytest.raises(ConfigError, match="^gymnax:Pendulum-v1: unknown parameter 'bogus'"):
        Config(env="gymnax:Pendulum-v1", env_kwargs="bogus=1").validate()


@pytest.mark.parametrize(
    "kwargs, said",
    [
        ({"fail_prob": 2.0}, "fail_prob is a probability: it must be in [0, 1], got 2.0"),
        ({"fail_prob": -5}, "fail_prob is a probability: it must be in [0, 1], got -5"),
        ({"fail_prob": 1e39}, "fail_prob must be finite in float32"),  # inf in the env
        ({"max_steps_in_episode": 2**40}, "must be a positive integer below 2^31"),
    ],
)
def test_out_of_range_gymnax_params_are_refused(gymnax, kwargs, said):
    with pytest.raises(ValueError, match=re.escape(said)):
        envs.make("gymnax:FourRooms-misc", **kwargs)
    assert envs.make("gymnax:FourRooms-misc", fail_prob=0.5).default_params.inner.fail_prob == 0.5


def test_the_time_limit_is_a_truncation_and_a_natural_end_a_termination(gymnax):
    # gymnax's Pendulum never ends by itself: at its limit it truncates, never terminates.
    env = envs.make("gymnax:Pendulum-v1", max_steps_in_episode=20)
    _, _, terminated, truncated = _rollout(env, jnp.zeros((25, 1)))
    assert not terminated.any()
    assert np.flatnonzero(np.asarray(truncated)).tolist() == list(range(19, 25))
    # Catch ends when the ball reaches the bottom row (9 steps), long before its limit.
    catch = envs.make("gymnax:Catch-bsuite")
    _, reward, terminated, truncated = _rollout(catch, jnp.ones((9,), jnp.int32))
    assert terminated[-1] and not terminated[:-1].any() and not truncated.any()
    assert float(reward[-1]) in (-1.0, 1.0)
    # Where both hold on one step, the end is a termination (no bootstrap).
    catch9 = envs.make("gymnax:Catch-bsuite", max_steps_in_episode=9)
    _, _, terminated, truncated = _rollout(catch9, jnp.ones((9,), jnp.int32))
    assert terminated[-1] and not truncated.any()


def test_gymnasium_has_no_twin_of_a_gymnax_env(gymnax):
    from jaxppo.reference import gym_env

    with pytest.raises(ConfigError, match="no twin of gymnax:CartPole-v1"):  # its port neither
        gym_env.check_twin("gymnax:CartPole-v1")


def test_train_eval_and_plot_a_gymnax_env_from_the_command_line(gymnax, tmp_path, capsys):
    def jaxppo(*args):  # the command in this process: its process is smoke-tested elsewhere
        return in_process(capsys, *args)

    run = tmp_path / "catch"
    flags = ["--env", "gymnax:Catch-bsuite", "--total-steps", "8192", "--num-envs", "16"]
    flags += ["--num-steps", "64", "--minibatch-size", "256", "--hidden-sizes", "32,32"]
    proc = jaxppo("train", "--preset", "cartpole", *flags, "--no-progress", "--out", run)
    assert proc.returncode == 0, proc.stderr
    config = json.loads((run / "config.json").read_text())
    assert config["env"] == "gymnax:Catch-bsuite"
    proc = jaxppo("eval", run, "--episodes", "5", "--json")
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert report["backend"] == "jax" and len(report["per_seed"][0]["returns"]) == 5
    proc = jaxppo("eval", run, "--backend", "gymnasium")
    assert proc.returncode != 0 and "no twin of gymnax:Catch-bsuite" in proc.stderr
    assert "Traceback" not in proc.stderr
    proc = jaxppo("train", *flags, "--env-backend", "gymnasium", "--out", tmp_path / "gym")
    assert proc.returncode == 2 and "no twin of gymnax:Catch-bsuite" in proc.stderr
    assert "Traceback" not in proc.stderr and not (tmp_path / "gym").exists()
    proc = jaxppo("plot", run, "--out", tmp_path / "catch.png")
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "catch.png").read_bytes()[:4] == b"\x89PNG"


def test_a_short_training_learns_catch(gymnax, tmp_path):
    from jaxppo.training.trainer import train

    config = Config(
        env="gymnax:Catch-bsuite",
        total_steps=40_960,
        num_envs=32,
        num_steps=32,
        minibatch_size=256,
        num_epochs=4,
        hidden_sizes=(64, 64),
    ).validate()
    result = train(
        config, HyperParams(lr=1e-3, ent_coef=0.01), out_dir=tmp_path / "r", progress=False
    )
    returns = np.asarray(result.metrics["episode_return"])[0]
    early, late = np.nanmean(returns[:5]), np.nanmean(returns[-5:])
    assert late > early + 0.5, (early, late)  # Catch's return is in [-1, 1]
