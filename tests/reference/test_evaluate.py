"""The two evaluators: injected starts, the env's own episode limit, batching, shared keys."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxppo import envs
from jaxppo.analysis.evaluate import EvalResult, evaluate_jax
from jaxppo.ppo.acting import make_act
from jaxppo.ppo.update import make_components
from jaxppo.reference.evaluate import batches, evaluate_gymnasium
from tests.helpers import TINY

ENV = envs.make("Pendulum-v1")
X64 = bool(jax.config.jax_enable_x64)


def zero_torque(params, stats, obs, key):
    return jnp.zeros(obs.shape[:-1] + (1,), jnp.float32)


@pytest.fixture(scope="module")
def untrained():
    """`(act, params)` of an untrained network with large weights (actions that vary)."""
    network = make_components(TINY).network
    init = network.init(jax.random.key(1))
    params = 0.5 * jax.random.normal(jax.random.key(0), init.shape, init.dtype)
    return network, params


def pendulum_starts(theta0, theta_dot0) -> dict:
    """`start_states=` for both evaluators: Pendulum states injected through `state_from`."""
    dtype = np.float64 if X64 else np.float32
    values = {"theta": np.asarray(theta0, dtype), "theta_dot": np.asarray(theta_dot0, dtype)}
    return {"start_states": ENV.state_from(values, ENV.default_params)}


def test_batches_cover_every_episode_once():
    assert list(batches(25, 10)) == [(0, 10), (10, 10), (20, 5)]
    assert list(batches(3)) == [(0, 3)]
    with pytest.raises(ValueError):
        list(batches(0))


@pytest.mark.parametrize("host_loop", [False, True])
def test_injected_starts_give_the_known_returns(host_loop):
    # Upright at rest stays upright at rest (cost 0); hanging at rest stays down (cost π²).
    theta0, theta_dot0 = np.array([0.0, np.pi, 0.0]), np.zeros(3)
    ours = evaluate_jax(
        zero_torque,
        None,
        None,
        ENV,
        3,
        seed=0,
        host_loop=host_loop,
        **pendulum_starts(theta0, theta_dot0),
    )
    ref = evaluate_gymnasium(
        zero_torque, None, None, "Pendulum-v1", 3, seed=0, **pendulum_starts(theta0, theta_dot0)
    )
    assert isinstance(ours, EvalResult) and ours.backend == "jax" and ref.backend == "gymnasium"
    expected = np.array([0.0, -200 * np.pi**2, 0.0])
    np.testing.assert_allclose(ours.returns, expected, rtol=1e-5, atol=1e-6)
    # gymnasium gets the state jaxppo holds: float32's π unless under x64.
    exact = 1e-12 if X64 else 1e-6
    np.testing.assert_allclose(ref.returns, expected, rtol=exact, atol=1e-12)


def test_episodes_last_the_envs_own_limit():
    params = ENV.default_params.replace(max_episode_steps=50)
    starts = pendulum_starts(np.array([np.pi]), np.zeros(1))
    for host_loop in (False, True):
        result = evaluate_jax(
            zero_torque, None, None, ENV, 1, 0, env_params=params, host_loop=host_loop, **starts
        )
        np.testing.assert_allclose(result.returns, [-50 * np.pi**2], rtol=1e-5)
    short = envs.make("Pendulum-v1", max_episode_steps=50)  # the env's own default params
    result = evaluate_jax(zero_torque, None, None, short, 1, 0, **starts)
    np.testing.assert_allclose(result.returns, [-50 * np.pi**2], rtol=1e-5)
    ref = evaluate_gymnasium(
        zero_torque, None, None, "Pendulum-v1", 1, 0, {"max_episode_steps": 50}, **starts
    )
    np.testing.assert_allclose(ref.returns, [-50 * np.pi**2], rtol=1e-12 if X64 else 1e-6)


def test_batching_does_not_change_the_episodes(untrained):
    network, params = untrained
    act = make_act(network)
    rng = np.random.default_rng(0)
    theta0, theta_dot0 = rng.uniform(-np.pi, np.pi, 23), rng.uniform(-1, 1, 23)
    if not X64:
        theta0 = theta0.astype(np.float32).astype(np.float64)
        theta_dot0 = theta_dot0.astype(np.float32).astype(np.float64)
    starts = pendulum_starts(theta0, theta_dot0)
    whole = evaluate_jax(act, params, None, ENV, 23, 0, **starts).returns
    batched = evaluate_jax(act, params, None, ENV, 23, 0, batch_size=5, **starts).returns
    assert whole.shape == batched.shape == (23,)
    np.testing.assert_allclose(batched, whole, rtol=1e-4, atol=1e-3)
    gym_whole = evaluate_gymnasium(act, params, None, "Pendulum-v1", 23, 0, **starts).returns
    gym_batched = evaluate_gymnasium(
        act, params, None, "Pendulum-v1", 23, 0, batch_size=5, **starts
    ).returns
    np.testing.assert_allclose(gym_batched, gym_whole, rtol=1e-4, atol=1e-3)
    # Own resets: gymnasium's episode i is reset with seed + i whatever the batches.
    own = evaluate_gymnasium(act, params, None, "Pendulum-v1", 7, 3, batch_size=3).returns
    np.testing.assert_allclose(
        own, evaluate_gymnasium(act, params, None, "Pendulum-v1", 7, 3).returns, rtol=1e-4
    )
    # jaxppo's own resets differ per batch and per seed.
    a = evaluate_jax(act, params, None, ENV, 8, 0, batch_size=4).returns
    assert len(np.unique(a)) == 8
    assert not np.allclose(a, evaluate_jax(act, params, None, ENV, 8, 1, batch_size=4).returns)


def test_fused_and_host_loop_agree(untrained):
    network, params = untrained
    for stochastic in (False, True):
        act = make_act(network, stochastic)
        fused = evaluate_jax(act, params, None, ENV, 6, 2).returns
        host = evaluate_jax(act, params, None, ENV, 6, 2, host_loop=True).returns
        np.testing.assert_allclose(host, fused, rtol=1e-3, atol=1e-2)


def test_stochastic_policy_draws_its_noise_from_the_seed(untrained):
    network, params = untrained
    act = make_act(network, stochastic=True)
    starts = pendulum_starts(np.zeros(4), np.zeros(4))
    a = evaluate_jax(act, params, None, ENV, 4, 0, **starts).returns
    b = evaluate_jax(act, params, None, ENV, 4, 0, **starts).returns
    c = evaluate_jax(act, params, None, ENV, 4, 1, **starts).returns
    np.testing.assert_array_equal(a, b)
    assert len(np.unique(a)) == 4  # one draw per episode, not one shared by the batch
    assert not np.allclose(a, c)


def test_injected_starts_are_checked():
    three = pendulum_starts(np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="3 rows|2 rows"):
        evaluate_jax(zero_torque, None, None, ENV, 2, 0, **three)
    with pytest.raises(ValueError, match="2 rows"):
        evaluate_gymnasium(zero_torque, None, None, "Pendulum-v1", 2, 0, **three)
    with pytest.raises(ValueError, match="no field 'phi'"):
        ENV.state_from({"phi": np.zeros(2)}, ENV.default_params)


@pytest.mark.x64
@pytest.mark.parametrize("stochastic", [False, True])
def test_x64_host_loop_matches_gymnasium_episode_by_episode(untrained, stochastic):
    network, params = untrained
    act = make_act(network, stochastic)
    rng = np.random.default_rng(1)
    starts = pendulum_starts(rng.uniform(-np.pi, np.pi, 12), rng.uniform(-1, 1, 12))
    ours = evaluate_jax(act, params, None, ENV, 12, 0, host_loop=True, **starts).returns
    ref = evaluate_gymnasium(act, params, None, "Pendulum-v1", 12, 0, **starts).returns
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-9)


def test_each_episode_is_stepped_until_it_ends_and_no_further(monkeypatch):
    """Episodes of different lengths in one batch: each return is that of the same episode
    played alone in gymnasium, and an ended episode's env is not stepped again."""
    import gymnasium
    from gymnasium.envs.classic_control.cartpole import CartPoleEnv

    steps = []
    step = CartPoleEnv.step
    monkeypatch.setattr(CartPoleEnv, "step", lambda self, a: steps.append(1) or step(self, a))

    def lean(params, stats, obs, key):  # push towards the pole's lean: episodes that vary
        return (obs[:, 2] > 0).astype(jnp.int32)

    returns = evaluate_gymnasium(lean, None, None, "CartPole-v1", 6, seed=10).returns
    assert len(set(returns.tolist())) > 1  # the batch's episodes end at different steps
    assert len(steps) == returns.sum()  # CartPole pays 1 per step: no step after an end
    for i, expected in enumerate(returns):
        alone, total, done = gymnasium.make("CartPole-v1"), 0.0, False
        obs, _ = alone.reset(seed=10 + i)
        while not done:
            obs, reward, terminated, truncated, _ = alone.step(int(obs[2] > 0))
            total, done = total + reward, terminated or truncated
        assert total == expected


def _greedy_for_two(params, stats, obs, key, mask=None):
    """Prefers action 2, then 0: the legal one it can, when given a mask."""
    logits = jnp.broadcast_to(jnp.array([1.0, 0.0, 2.0]), (*obs.shape[:-1], 3))
    return jnp.argmax(logits if mask is None else jnp.where(mask, logits, -jnp.inf), axis=-1)


@pytest.mark.parametrize("host_loop", [False, True])
def test_a_masked_policy_is_evaluated_under_the_envs_masks(monkeypatch, host_loop):
    from tests import probes

    probes.registered(monkeypatch)
    env = envs.make(probes.MaskedReward.id)
    # Half the starts allow action 2 (pays 1); the other half mask it (taking it pays 5).
    masked = evaluate_jax(_greedy_for_two, None, None, env, 200, 0, host_loop=host_loop,
                          masked=True)  # fmt: skip
    assert set(np.unique(masked.returns)) <= {0.0, 1.0} and masked.returns.mean() > 0.3
    unmasked = evaluate_jax(_greedy_for_two, None, None, env, 200, 0, host_loop=host_loop)
    assert 5.0 in unmasked.returns  # without the mask the illegal action is taken
