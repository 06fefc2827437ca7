"""gymnasium's twin of a jaxppo env with make kwargs, and evaluation parity at a changed g."""

import numpy as np
import pytest

from jaxppo import envs
from jaxppo.analysis.evaluate import evaluate_jax
from jaxppo.check import parity
from jaxppo.config import Config
from jaxppo.errors import ConfigError
from jaxppo.ppo.update import make_components
from jaxppo.reference import gym_env
from jaxppo.reference.evaluate import evaluate_gymnasium
from jaxppo.training.gymnasium_rollout import GymnasiumRollout


def test_default_env_needs_no_kwargs():
    assert gym_env.gymnasium_kwargs("Pendulum-v1") == {}
    assert gym_env.gymnasium_kwargs("Pendulum-v1", {"g": 10.0, "max_torque": 2.0}) == {}


def test_g_and_time_limit_become_gymnasium_make_kwargs():
    kwargs = {"g": 12.0, "max_episode_steps": 7}
    assert gym_env.gymnasium_kwargs("Pendulum-v1", kwargs) == kwargs
    env = gym_env.make_gymnasium("Pendulum-v1", (("g", 12.0), ("max_episode_steps", 7)))
    assert env.unwrapped.g == 12.0 and env.spec.max_episode_steps == 7
    env.reset(seed=0)
    flags = [env.step(np.zeros(1, np.float32))[3] for _ in range(7)]
    assert flags == [False] * 6 + [True]
    env.close()
    vec = gym_env.make_gymnasium("Pendulum-v1", kwargs, num_envs=3)
    assert [sub.unwrapped.g for sub in vec.envs] == [12.0] * 3
    assert vec.envs[0].spec.max_episode_steps == 7
    vec.close()


@pytest.mark.parametrize(
    "name, value",
    [
        ("m", 2.0),
        ("l", 0.5),
        ("dt", 0.02),
        ("max_speed", 6.0),
        ("max_torque", 1.5),
        ("x_init", 1.0),
        ("y_init", 0.5),
    ],
)
def test_inexpressible_fields_are_refused_in_one_line(name, value):
    with pytest.raises(ConfigError) as e:
        gym_env.make_gymnasium("Pendulum-v1", {"g": 9.81, name: value})
    assert str(e.value) == (
        f"gymnasium's Pendulum-v1 cannot express {name}={value}; compare on jaxppo's env only"
    )
    assert gym_env.inexpressible("Pendulum-v1", {name: value}) == ((name, value),)


def test_unknown_kwarg_is_a_config_error():
    with pytest.raises(ConfigError, match="env_kwargs: .*unknown parameter 'gg'; known"):
        gym_env.gymnasium_kwargs("Pendulum-v1", {"gg": 1.0})


def test_gymnasium_rollout_backend_gets_the_kwargs():
    config = Config(num_envs=2, num_steps=8, minibatch_size=16, env_kwargs={"g": 9.81})
    network = make_components(config).network
    rollout = GymnasiumRollout(config.env, 2, network, seed=0, env_kwargs=config.env_kwargs)
    assert [sub.unwrapped.g for sub in rollout.env.envs] == [9.81, 9.81]
    rollout.close()
    with pytest.raises(ConfigError, match="cannot express max_torque=1.5"):
        GymnasiumRollout(config.env, 2, network, seed=0, env_kwargs={"max_torque": 1.5})


def test_parity_sections_refuse_inexpressible_kwargs():
    with pytest.raises(ConfigError, match="cannot express dt=0.02"):
        parity.dynamics(num_random=10, num_episodes=1, env_kwargs={"dt": 0.02})


def test_dynamics_section_passes_with_kwargs():
    section = parity.dynamics(
        num_random=300, num_episodes=2, env_kwargs={"g": 12.0, "max_episode_steps": 60}
    )
    assert section.passed, section.figures
    assert section.figures["env parameters"] == "g=12.0, max_episode_steps=60"
    assert section.figures["episodes ending on gymnasium's step with its flags"] == "2 of 2"
    assert section.figures["episodes ended by termination / truncation"] == "0 / 2"


@pytest.fixture(scope="module")
def trained_policy(finished_run):
    """The shared finished run's policy, trained at gymnasium's default g."""
    return parity.policy_functions(str(finished_run))


def test_policy_trained_at_default_g_evaluates_alike_at_g12_on_both_sides(trained_policy):
    rng = np.random.default_rng(3)
    n = 8
    # float32-representable starts: the state jaxppo holds (float32) is the one gymnasium gets.
    values = {
        "theta": rng.uniform(-np.pi, np.pi, n).astype(np.float32),
        "theta_dot": rng.uniform(-1, 1, n).astype(np.float32),
    }
    env10 = envs.make("Pendulum-v1")
    starts = {"start_states": env10.state_from(values, env10.default_params)}
    g12 = {"g": 12.0}
    env12 = envs.make("Pendulum-v1", **g12)
    ours = evaluate_jax(*trained_policy.args, env12, n, 0, host_loop=True, **starts).returns
    ref = evaluate_gymnasium(*trained_policy.args, "Pendulum-v1", n, 0, g12, **starts).returns
    # Alike within float32's drift from gymnasium's float64 over 200 steps (returns of about
    # -1e3: this bound is a relative 1e-5); g=10 against 12 parts them by far more (below).
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-2)
    # ... and g=12 is not the system the policy was trained on, on either side.
    ours10 = evaluate_jax(*trained_policy.args, env10, n, 0, host_loop=True, **starts).returns
    ref10 = evaluate_gymnasium(*trained_policy.args, "Pendulum-v1", n, 0, **starts).returns
    assert np.max(np.abs(ours - ours10)) > 1.0 and np.max(np.abs(ref - ref10)) > 1.0
    # The check's section, given the kwargs, compares the same system on both sides.
    section = parity.evaluation_parity(
        trained_policy, num_injected=n, num_episodes=20, env_kwargs=g12
    )
    assert section.figures["max |return difference|"] <= 1e-2
    assert section.figures["env parameters"] == "g=12.0"


@pytest.mark.integration  # the check's x64 sections run in a process of their own
def test_x64_subprocess_of_the_check_gets_the_kwargs():
    from jaxppo.check import suite, x64

    process = x64.start(None, suite.PLANS["quick"].x64, env_kwargs=(("g", 12.0),))
    sections = x64.sections(process)
    assert [s.title for s in sections] == ["Dynamics (x64)"], sections
    assert sections[0].passed, sections[0].figures
    assert sections[0].figures["env parameters"] == "g=12.0"
