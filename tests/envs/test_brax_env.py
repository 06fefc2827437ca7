"""brax's envs behind jaxppo's interface (`envs.make("brax:<name>")`), and the way back.

Most tests need the `brax` extra and skip without it; the refusals (a missing extra, no
gymnasium twin) run everywhere.
"""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxppo import envs
from jaxppo.config import Config, HyperParams
from jaxppo.envs import brax_env
from jaxppo.errors import ConfigError
from jaxppo.presets import PRESETS
from jaxppo.reference import gym_env
from tests.helpers import hide_package

NEEDS_BRAX = "needs the brax extra: pip install -e '.[brax]'"


@pytest.fixture(scope="module")
def brax_envs():
    pytest.importorskip("brax", reason=NEEDS_BRAX)
    return brax_env.import_brax_envs()


def _scan_steps(vec, params, state, actions):
    """`vec.step` over `actions [T, B, A]` under jit; returns each step's outputs `[T, ...]`."""

    def body(carry, xs):
        state, t = carry
        obs, state, reward, terminated, truncated, info = vec.step(
            jax.random.key(t), state, xs, params
        )
        return (state, t + 1), (obs, state, reward, terminated, truncated, info)

    return jax.jit(lambda s, a: jax.lax.scan(body, (s, 0), a)[1])(state, actions)


# --- without brax -----------------------------------------------------------------------------


def test_without_brax_a_brax_id_is_one_line(monkeypatch):
    hide_package(monkeypatch, "brax")
    expected = "brax:inverted_pendulum needs the brax extra: pip install -e '.[brax]'"
    with pytest.raises(ValueError) as info:
        envs.make("brax:inverted_pendulum")
    assert str(info.value) == expected
    with pytest.raises(ConfigError) as info:
        Config(env="brax:inverted_pendulum").validate()
    assert str(info.value) == expected


def test_gymnasium_has_no_twin_of_a_brax_env():
    with pytest.raises(ConfigError) as info:
        gym_env.gymnasium_kwargs("brax:inverted_pendulum")
    assert str(info.value) == (
        "gymnasium has no twin of brax:inverted_pendulum; evaluate on jaxppo's env (--backend jax)"
    )


def test_other_ids_are_still_refused_by_config():
    with pytest.raises(ConfigError, match="env must be one of .*Pendulum-v1, .*brax:<name>"):
        Config(env="CartPole-v9").validate()
    Config(env="CartPole-v1").validate()  # a native env since the classic-control family


# --- brax's trivial `fast` env ----------------------------------------------------------------


def test_fast_spaces_params_and_hashing(brax_envs):
    env = envs.make("brax:fast", episode_length=5)
    assert env.id == "brax:fast" and env.deterministic_step
    assert env.observation_space.shape == (2,) and env.observation_space.dtype == np.float32
    assert env.action_space.shape == (1,)
    np.testing.assert_array_equal(env.action_space.low, [-1.0])
    np.testing.assert_array_equal(env.action_space.high, [1.0])
    assert env.default_params.max_episode_steps == 5
    assert envs.make("brax:fast").default_params.max_episode_steps == 1000  # the default
    # A value: equal kwargs give an equal, equally hashed env (a valid static jit argument).
    assert env == envs.make("brax:fast", episode_length=5)
    assert hash(env) == hash(envs.make("brax:fast", episode_length=5))
    assert env != envs.make("brax:fast", episode_length=6)
    fast = envs.make("brax:fast")
    assert (fast.observation_space.shape, fast.action_space.shape) == ((2,), (1,))


def test_fast_truncates_at_the_episode_limit_and_vec_env_resets(brax_envs):
    env = envs.make("brax:fast", episode_length=5)
    params = env.default_params
    vec = envs.VecEnv(env, num_envs=3)
    obs, state = jax.jit(vec.reset)(jax.random.key(0), params)
    assert obs.shape == (3, 2) and obs.dtype == jnp.float32
    np.testing.assert_array_equal(state.time, [0, 0, 0])
    actions = jnp.ones((7, 3, 1)) * 5.0  # clipped to 1: fast only looks at the sign
    obs, states, reward, terminated, truncated, info = _scan_steps(vec, params, state, actions)

    assert reward.dtype == jnp.float32 and terminated.dtype == truncated.dtype == jnp.bool_
    assert not terminated.any()
    np.testing.assert_array_equal(truncated[:, 0], [0, 0, 0, 0, 1, 0, 0])
    # fast: vel += dt * (action > 0), pos += vel * dt, obs = (pos, vel), reward = pos.
    dt = 0.02
    vel = dt * np.arange(1, 8)
    pos = dt * np.cumsum(vel)
    np.testing.assert_allclose(info.final_obs[:5, 0], np.stack([pos, vel], 1)[:5], rtol=1e-5)
    np.testing.assert_allclose(reward[:5, 0], pos[:5], rtol=1e-5)
    # The 5th step ends the episode: final_obs is where it got, obs a fresh start...
    np.testing.assert_array_equal(obs[4], np.zeros((3, 2)))
    np.testing.assert_array_equal(states.time[:, 0], [1, 2, 3, 4, 0, 1, 2])
    np.testing.assert_array_equal(info.final_obs[:4], obs[:4])
    # ...from which the next episode runs as the first did.
    np.testing.assert_allclose(obs[5:, 0], np.stack([pos, vel], 1)[:2], rtol=1e-5)


def test_fast_under_an_outer_vmap(brax_envs):
    env = envs.make("brax:fast", episode_length=3)
    vec = envs.VecEnv(env, num_envs=2)
    params = env.default_params
    keys = jax.random.split(jax.random.key(1), 4)
    _, state = jax.vmap(vec.reset, in_axes=(0, None))(keys, params)
    actions = jnp.broadcast_to(jnp.asarray([1.0, -1.0])[None, :, None], (4, 2, 1))
    out = jax.jit(jax.vmap(vec.step, in_axes=(0, 0, 0, None)))(keys, state, actions, params)
    obs, next_state = out[0], out[1]
    assert obs.shape == (4, 2, 2) and next_state.time.shape == (4, 2)
    np.testing.assert_allclose(obs[:, 0], [[0.0004, 0.02]] * 4, rtol=1e-5)
    np.testing.assert_array_equal(obs[:, 1], np.zeros((4, 2)))  # a negative action: no push


def test_bad_brax_ids_and_kwargs_are_one_line(brax_envs):
    for env_id, kwargs, match in [
        ("brax:nope", {}, "unknown brax env 'nope'; brax's envs: ant, fast"),
        ("brax:", {}, "brax ids name a brax env"),
        ("brax:fast", {"episode_length": 0}, "episode_length must be a positive integer"),
        ("brax:fast", {"backend": "warp"}, "backend must be one of generalized"),
        ("brax:fast", {"obs_mode": "dict_state"}, "one flat observation vector"),
        ("brax:inverted_pendulum", {"bogus": 1}, "unexpected keyword argument 'bogus'"),
    ]:
        with pytest.raises(ValueError, match=match) as info:
            envs.make(env_id, **kwargs)
        assert "\n" not in str(info.value)
    with pytest.raises(ConfigError, match="bogus"):
        Config(env="brax:inverted_pendulum", env_kwargs="bogus=1").validate()


def test_round_trip_through_to_brax_steps_as_brax_does(brax_envs):
    ours = envs.to_brax(envs.make("brax:fast"))
    theirs = brax_envs.get_environment("fast")
    actions = jnp.asarray(np.random.default_rng(0).uniform(-1, 1, (20, 1)), jnp.float32)

    def episode(env):
        def body(state, action):
            state = env.step(state, action)
            return state, (state.obs, state.reward, state.done)

        return jax.jit(lambda k: jax.lax.scan(body, env.reset(k), actions)[1])(
            jax.random.PRNGKey(0)
        )

    for a, b in zip(episode(ours), episode(theirs), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_config_accepts_brax_ids_and_trains_and_evaluates(brax_envs, tmp_path):
    from jaxppo.analysis.evaluate import evaluate_run
    from jaxppo.analysis.policy import load_run
    from jaxppo.training.trainer import train

    config = Config(
        env="brax:fast",
        env_kwargs="episode_length=20",
        total_steps=2 * 4 * 32,
        num_envs=4,
        num_steps=32,
        minibatch_size=32,
        num_epochs=1,
        hidden_sizes=(8,),
    ).validate()
    assert config.env_kwargs == (("episode_length", 20),)
    result = train(config, HyperParams(), out_dir=tmp_path / "run", progress=False)
    assert result.metrics["episodes"].sum() > 0  # 64-step rollouts end 20-step episodes
    report = evaluate_run(load_run(tmp_path / "run"), episodes=3, seed=0)
    assert report.results[0].returns.shape == (3,) and np.isfinite(report.results[0].mean)
    with pytest.raises(ConfigError, match="no twin of brax:fast"):
        evaluate_run(load_run(tmp_path / "run"), episodes=3, seed=0, backend="gymnasium")


# --- a real env -------------------------------------------------------------------------------


def test_inverted_pendulum_terminates_when_the_pole_falls(brax_envs):
    env = envs.make("brax:inverted_pendulum", backend="generalized", episode_length=500)
    assert env.observation_space.shape == (4,) and env.action_space.shape == (1,)
    params = env.default_params
    assert params.max_episode_steps == 500
    obs, state = jax.jit(env.reset)(jax.random.key(0), params)
    assert obs.shape == (4,) and np.all(np.abs(obs) <= 0.01)

    def body(state, _):
        obs, state, reward, terminated, truncated, _ = env.step(
            jax.random.key(0), state, jnp.ones((1,)), params
        )
        return state, (obs, reward, terminated, truncated)

    _, (obs, reward, terminated, truncated) = jax.jit(
        lambda s: jax.lax.scan(body, s, None, length=50)
    )(state)
    assert reward.dtype == jnp.float32 and np.all(np.asarray(reward) == 1.0)
    first = int(np.argmax(np.asarray(terminated)))
    assert terminated[first] and first > 0  # pushed hard one way, the pole falls...
    assert abs(float(obs[first, 1])) > 0.2 and abs(float(obs[first - 1, 1])) <= 0.2
    assert not truncated.any()  # ...long before the 500-step limit


def test_a_name_alone_is_brax_own_pipeline_and_runs_record_it(brax_envs, tmp_path):
    # What `brax.envs.get_environment(name)` builds is what a brax user means by the name.
    env = envs.make("brax:inverted_pendulum")
    ours = brax_envs.get_environment("inverted_pendulum").backend
    assert dict(env.kwargs)["backend"] == ours == env.brax_env.backend == "generalized"
    config = Config(env="brax:inverted_pendulum")  # a value: nothing is built or named yet
    assert config.env_kwargs == ()
    # A run resolves it, once: recorded in its config, so in config.json.
    assert dict(config.resolved().env_kwargs) == {"backend": "generalized"}
    assert "backend" not in dict(envs.make("brax:fast").kwargs)  # brax's test env has none
    config = Config(env="brax:inverted_pendulum", env_kwargs="backend=spring")
    assert dict(config.validate().env_kwargs) == {"backend": "spring"}
    # The presets name the pipeline they were tuned on.
    for name in ("brax-inverted-pendulum", "brax-inverted-double-pendulum"):
        assert dict(PRESETS[name].config.env_kwargs) == {"backend": "spring"}
        assert "spring pipeline" in PRESETS[name].summary


def test_a_run_folder_loads_its_recorded_pipeline(brax_envs):
    from jaxppo.store.spec import RunSpec

    spec = RunSpec(Config(env="brax:inverted_pendulum").resolved(), HyperParams()).validate()
    data = json.loads(json.dumps(spec.to_json()))
    assert data["format"] == 3 and data["env_kwargs"] == {"backend": "generalized"}
    assert dict(RunSpec.from_json(data, "config.json").config.env_kwargs)["backend"] == (
        "generalized"
    )
    # Before format 3 the pipeline was not recorded and these envs trained on spring.
    old = {**data, "format": 2, "env_kwargs": {}}
    assert dict(RunSpec.from_json(old, "config.json").config.env_kwargs) == {"backend": "spring"}


@pytest.mark.slow
def test_short_training_balances_the_pendulum_longer(brax_envs):
    from jaxppo.analysis.evaluate import evaluate_jax
    from jaxppo.ppo.acting import make_act
    from jaxppo.ppo.update import acting_stats, make_components, make_train
    from jaxppo.presets import PRESETS

    preset = PRESETS["brax-inverted-pendulum"]
    config = dataclasses.replace(preset.config, total_steps=300_000)
    state, _ = jax.jit(make_train(config))(jax.random.key(0), preset.hparams)
    parts = make_components(config)
    act = make_act(parts.network)
    trained = evaluate_jax(act, state.params, acting_stats(config, state), parts.env, 32, 0)

    def still(params, stats, obs, key):
        return jnp.zeros(obs.shape[:-1] + (1,))

    untrained = evaluate_jax(still, None, None, parts.env, 32, 0)
    print(f"trained {trained.mean:.1f} vs doing nothing {untrained.mean:.1f}")
    assert trained.mean > untrained.mean + 100
