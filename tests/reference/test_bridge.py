"""Pendulum-v1 parity with gymnasium, from injected states (gymnasium is the reference)."""

import jax
import numpy as np
import pytest

from jaxppo.envs.pendulum import PendulumParams
from jaxppo.reference import bridge

NUM_RANDOM = 2_000


@pytest.fixture(scope="module")
def cases():
    return bridge.injected_cases(NUM_RANDOM, seed=0)


def _episode_actions(seed, length=200):
    # Actions beyond ±2 exercise the clip; float32 like gymnasium's action space.
    rng = np.random.default_rng(seed)
    return rng.uniform(-2.5, 2.5, (length, 1)).astype(np.float32)


def test_cases_cover_the_hard_regions(cases):
    assert len(cases.theta) >= 2_000
    assert np.any(np.abs(cases.action) > 2.0)
    assert np.any(np.abs(cases.theta_dot) == 8.0)
    assert np.any(np.abs(cases.theta_dot) == np.nextafter(8.0, 0.0))
    assert np.any(np.abs(cases.theta) > 1e3)
    multiples = cases.theta / np.pi
    assert np.any((np.abs(multiples - np.round(multiples)) < 1e-12) & (np.abs(multiples) >= 1))


@pytest.mark.x64
def test_x64_step_matches_gymnasium(cases):
    assert jax.config.jax_enable_x64
    errors = bridge.compare(bridge.jaxppo_steps(cases), bridge.gymnasium_steps(cases))
    print(f"x64 injected-step parity: {errors}")
    assert errors.steps >= 2_000
    # The state is bit-for-bit; 1e-12 is the bound, kept as the assertion.
    assert errors.state <= 1e-12
    # gymnasium squares numpy scalars with libm's powf, which is not correctly rounded in
    # near-tie cases: the reward may differ by two float32 ulps of 0.001·u², no more.
    ours, ref = bridge.jaxppo_steps(cases), bridge.gymnasium_steps(cases)
    assert np.all(np.abs(ours.reward - ref.reward) <= bridge.reward_tolerance(cases.action))
    assert errors.reward <= 1e-9
    assert errors.obs_mismatches == 0


@pytest.mark.x64
def test_x64_state_is_bit_identical(cases):
    ours, ref = bridge.jaxppo_steps(cases), bridge.gymnasium_steps(cases)
    np.testing.assert_array_equal(ours.theta, ref.theta)
    np.testing.assert_array_equal(ours.theta_dot, ref.theta_dot)
    np.testing.assert_array_equal(ours.obs, ref.obs)


@pytest.mark.x64
@pytest.mark.parametrize("seed", range(5))
def test_x64_whole_episode_matches_gymnasium(seed):
    rng = np.random.default_rng(100 + seed)
    theta0, theta_dot0 = rng.uniform(-np.pi, np.pi), rng.uniform(-1, 1)
    actions = _episode_actions(seed, length=210)  # longer than the limit: both must stop at 200
    ref = bridge.gymnasium_episode(theta0, theta_dot0, actions)
    ours = bridge.jaxppo_episode(theta0, theta_dot0, actions)
    assert len(ref.reward) == len(ours.reward) == 200
    errors = bridge.episode_errors(ours, ref)
    assert errors.state <= 1e-9 and errors.reward <= 1e-9 and errors.obs_mismatches == 0
    assert ours.truncated[-1] and not ours.truncated[:-1].any()
    assert not ours.terminated.any()
    np.testing.assert_array_equal(ours.truncated, ref.truncated)


def _f32_representable(cases):
    # In float32 a state like θ = 98765.4321 cannot be stored; give gymnasium the same
    # float32-rounded state so that both start from identical inputs.
    return bridge.InjectedCases(
        theta=cases.theta.astype(np.float32).astype(np.float64),
        theta_dot=cases.theta_dot.astype(np.float32).astype(np.float64),
        action=cases.action,
    )


def test_float32_step_matches_gymnasium(cases):
    if jax.config.jax_enable_x64:
        pytest.skip("float32 parity runs in the default (float32) mode")
    cases = _f32_representable(cases)
    ours, ref = bridge.jaxppo_steps(cases), bridge.gymnasium_steps(cases)
    # Absolute bounds for ordinary angles; for |θ| ≫ 2π float32's spacing near θ is itself
    # larger than 1e-5, so the bound scales with |θ| (still "float32 rounding").
    scale = np.maximum(1.0, np.abs(cases.theta) / (2 * np.pi))
    assert np.all(np.abs(ours.theta - ref.theta) <= 1e-5 * scale)
    assert np.all(np.abs(ours.theta_dot - ref.theta_dot) <= 1e-5 * scale)
    assert np.all(np.abs(ours.obs - ref.obs).max(axis=-1) <= 1e-5 * scale)
    assert np.all(np.abs(ours.reward - ref.reward) <= 1e-4 * scale)
    ordinary = np.abs(cases.theta) <= 4 * np.pi
    assert ordinary.sum() >= 2_000
    small = bridge.compare(
        bridge.StepOutputs(*(x[ordinary] for x in ours)),
        bridge.StepOutputs(*(x[ordinary] for x in ref)),
    )
    print(f"float32 injected-step parity (|θ| ≤ 4π): {small}")
    assert small.state <= 1e-5 and small.obs <= 1e-5 and small.reward <= 1e-4


def test_float32_whole_episode_stays_close():
    actions = _episode_actions(7)
    theta0, theta_dot0 = 0.5, -0.25
    ref = bridge.gymnasium_episode(theta0, theta_dot0, actions)
    ours = bridge.jaxppo_episode(theta0, theta_dot0, actions)
    assert len(ours.reward) == len(ref.reward) == 200
    assert ours.truncated[-1] and not ours.truncated[:-1].any() and not ours.terminated.any()
    # Errors compound over 200 steps of a chaotic system; this bounds drift, not one step.
    assert bridge.episode_errors(ours, ref).state <= 1e-2


@pytest.mark.parametrize("g", [9.81, 10.5])
def test_custom_gravity_matches_gymnasium(g, cases):
    params = PendulumParams(g=g)
    sub = bridge.InjectedCases(*(x[:200] for x in _f32_representable(cases)))
    errors = bridge.compare(bridge.jaxppo_steps(sub, params), bridge.gymnasium_steps(sub, params))
    assert errors.state <= 1e-5 and errors.reward <= 1e-4
