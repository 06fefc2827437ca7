"""Pendulum-v1 parity with gymnasium through the generic bridge and Pendulum's twin."""

import gymnasium
import jax
import numpy as np
import pytest

from jaxppo import envs
from jaxppo.reference import bridge, twins
from jaxppo.reference.gym_env import make_gymnasium
from jaxppo.reference.twins import concat_cases

NUM_RANDOM = 2_000
TWIN = twins.get("Pendulum-v1")
ENV = envs.make("Pendulum-v1")
PARAMS = ENV.default_params


@pytest.fixture(scope="module")
def cases():
    rng = np.random.default_rng(0)
    return concat_cases(TWIN.random_cases(rng, NUM_RANDOM, PARAMS), TWIN.hard_cases(PARAMS))


def _both(cases, env=ENV, kwargs=()):
    ours = bridge.jaxppo_steps(env, env.default_params, cases, TWIN.fields)
    ref = bridge.gymnasium_steps(TWIN, cases, make_gymnasium("Pendulum-v1", kwargs))
    return ours, ref


def _episode_actions(seed, length=200):
    # Actions beyond ±2 exercise the clip; float32 like gymnasium's action space.
    rng = np.random.default_rng(seed)
    return rng.uniform(-2.5, 2.5, (length, 1)).astype(np.float32)


def _episodes(start, actions):
    ref = bridge.gymnasium_episode(TWIN, gymnasium.make("Pendulum-v1"), start, actions)
    ours = bridge.jaxppo_episode(ENV, PARAMS, TWIN.fields, start, actions)
    return ours, ref


def test_cases_cover_the_hard_regions(cases):
    theta, theta_dot = cases.states["theta"], cases.states["theta_dot"]
    assert cases.size >= 2_000
    assert np.any(np.abs(cases.actions) > 2.0)
    assert np.any(np.abs(theta_dot) == 8.0)
    assert np.any(np.abs(theta_dot) == np.nextafter(8.0, 0.0))
    assert np.any(np.abs(theta) > 1e3)
    multiples = theta / np.pi
    assert np.any((np.abs(multiples - np.round(multiples)) < 1e-12) & (np.abs(multiples) >= 1))


@pytest.mark.x64
def test_x64_step_matches_gymnasium(cases):
    assert jax.config.jax_enable_x64
    ours, ref = _both(cases)
    errors = bridge.compare(ours, ref)
    print(f"x64 injected-step parity: {errors}")
    assert errors.steps >= 2_000
    # gymnasium squares numpy scalars with libm's powf, which is not correctly rounded in
    # near-tie cases: the reward may differ by two float32 ulps of 0.001·u², no more.
    assert np.all(np.abs(ours.reward - ref.reward) <= TWIN.reward_tolerance(cases, x64=True))
    assert errors.reward <= 1e-9
    assert errors.obs_mismatches == errors.state_mismatches == 0
    assert errors.termination_mismatches == 0


@pytest.mark.x64
def test_x64_state_is_bit_identical(cases):
    ours, ref = _both(cases)
    for field in TWIN.fields:
        np.testing.assert_array_equal(ours.state[field], ref.state[field])
    np.testing.assert_array_equal(ours.obs, ref.obs)


@pytest.mark.x64
@pytest.mark.parametrize("seed", range(5))
def test_x64_whole_episode_matches_gymnasium(seed):
    rng = np.random.default_rng(100 + seed)
    start = {"theta": rng.uniform(-np.pi, np.pi), "theta_dot": rng.uniform(-1, 1)}
    # Longer than the limit: both must stop at 200.
    ours, ref = _episodes(start, _episode_actions(seed, length=210))
    assert len(ref.reward) == len(ours.reward) == 200
    errors = bridge.episode_errors(ours, ref)
    assert errors.state <= 1e-9 and errors.reward <= 1e-9 and errors.obs_mismatches == 0
    assert ours.truncated[-1] and not ours.truncated[:-1].any()
    assert not ours.terminated.any()
    np.testing.assert_array_equal(ours.truncated, ref.truncated)


def test_float32_step_matches_gymnasium(cases):
    if jax.config.jax_enable_x64:
        pytest.skip("float32 parity runs in the default (float32) mode")
    # In float32 a state like θ = 98765.4321 cannot be stored; give gymnasium the same
    # float32-rounded state so that both start from identical inputs.
    cases = bridge.float32_cases(cases)
    ours, ref = _both(cases)
    # Absolute bounds for ordinary angles; for |θ| ≫ 2π float32's spacing near θ is itself
    # larger than 1e-5, so the bound scales with |θ| (still "float32 rounding").
    scale = TWIN.float32_scale(cases)
    for field in TWIN.fields:
        assert np.all(np.abs(ours.state[field] - ref.state[field]) <= 1e-5 * scale)
    assert np.all(np.abs(ours.obs - ref.obs).max(axis=-1) <= 1e-5 * scale)
    assert np.all(np.abs(ours.reward - ref.reward) <= TWIN.reward_tolerance(cases, x64=False))
    ordinary = np.abs(cases.states["theta"]) <= 4 * np.pi
    assert ordinary.sum() >= 2_000
    small = bridge.compare(ours.select(ordinary), ref.select(ordinary))
    print(f"float32 injected-step parity (|θ| ≤ 4π): {small}")
    assert small.state <= 1e-5 and small.obs <= 1e-5 and small.reward <= 1e-4


def test_float32_whole_episode_stays_close():
    ours, ref = _episodes({"theta": 0.5, "theta_dot": -0.25}, _episode_actions(7))
    assert len(ours.reward) == len(ref.reward) == 200
    assert ours.truncated[-1] and not ours.truncated[:-1].any() and not ours.terminated.any()
    # Errors compound over 200 steps of a chaotic system; this bounds drift, not one step.
    assert bridge.episode_errors(ours, ref).state <= 1e-2


def test_episodes_of_different_length_are_infinitely_apart():
    ours, ref = _episodes({"theta": 0.5, "theta_dot": -0.25}, _episode_actions(7))
    short = bridge.EpisodeTrace(
        {f: v[:-1] for f, v in ours.state.items()},
        ours.reward[:-1],
        ours.obs[:-1],
        ours.terminated[:-1],
        ours.truncated[:-1],
    )
    assert bridge.episode_errors(short, ref).state == np.inf


@pytest.mark.parametrize("g", [9.81, 10.5])
def test_custom_gravity_matches_gymnasium(g, cases):
    sub = bridge.float32_cases(
        twins.Cases({f: v[:200] for f, v in cases.states.items()}, cases.actions[:200])
    )
    env = envs.make("Pendulum-v1", g=g)
    errors = bridge.compare(*_both(sub, env, {"g": g}))
    assert errors.state <= 1e-5 and errors.reward <= 1e-4
