"""The clipped objective, its gradient, and the entropy/value terms against closed forms."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxppo import envs
from jaxppo.config import HyperParams
from jaxppo.ppo.distributions import distribution_for, gaussian_entropy, gaussian_log_prob
from jaxppo.ppo.losses import Minibatch, clipped_surrogate_loss, normalize_advantages, ppo_loss
from jaxppo.ppo.networks import make_network

EPS = 0.2
# Ratios inside and outside [0.8, 1.2], each with a positive and a negative advantage.
RATIOS = jnp.array([0.5, 0.9, 1.0, 1.1, 1.5, 0.5, 0.9, 1.0, 1.1, 1.5])
ADVS = jnp.array([2.0, 2.0, 2.0, 2.0, 2.0, -3.0, -3.0, -3.0, -3.0, -3.0])


def test_clipped_surrogate_matches_hand_computation():
    # -min(r A, clip(r) A):  A>0: r=0.5 -> -1.0 (unclipped is smaller); r=1.5 -> -2.4 (clipped).
    #                        A<0: r=0.5 -> 2.4 (clip at 0.8 gives -2.4, min picks it); r=1.5 -> 4.5.
    expected = np.array([-1.0, -1.8, -2.0, -2.2, -2.4, 2.4, 2.7, 3.0, 3.3, 4.5])
    for fn in (clipped_surrogate_loss, jax.jit(clipped_surrogate_loss)):
        np.testing.assert_allclose(fn(RATIOS, ADVS, EPS), expected, rtol=1e-6)


def test_gradient_vanishes_exactly_where_the_clip_is_active():
    grad = jax.grad(lambda r: clipped_surrogate_loss(r, ADVS, EPS).sum())(RATIOS)
    active = np.array([False, False, False, False, True, True, False, False, False, False])
    assert np.all(np.asarray(grad)[active] == 0.0)
    np.testing.assert_allclose(np.asarray(grad)[~active], -np.asarray(ADVS)[~active])


def test_gaussian_log_prob_and_entropy_closed_forms():
    x, mean, log_std = jnp.array([[0.3, -1.0]]), jnp.array([[0.0, 0.5]]), jnp.array([0.2, -0.4])
    std = np.exp(np.asarray(log_std))
    expected = np.sum(
        -0.5 * ((np.asarray(x) - np.asarray(mean)) / std) ** 2
        - np.log(std)
        - 0.5 * np.log(2 * np.pi)
    )
    assert float(gaussian_log_prob(x, mean, log_std)[0]) == pytest.approx(expected, rel=1e-6)
    assert float(gaussian_entropy(log_std)) == pytest.approx(
        np.sum(0.5 * np.log(2 * np.pi * np.e * std**2)), rel=1e-6
    )


def _batch(network, params, n=32, seed=0):
    rng = np.random.default_rng(seed)
    obs = jnp.asarray(rng.normal(size=(n, 3)), jnp.float32)
    out = network.apply(params, obs)
    action = out.dist.head + jnp.asarray(rng.normal(size=(n, 1)), jnp.float32)
    return Minibatch(
        obs=obs,
        action=action,
        log_prob=gaussian_log_prob(action, out.dist.head, out.dist.log_std),
        advantage=jnp.asarray(rng.normal(size=n), jnp.float32),
        target=jnp.asarray(rng.normal(size=n), jnp.float32),
    )


def test_ppo_loss_terms_match_closed_forms():
    network = make_network(3, distribution_for(envs.make("Pendulum-v1").action_space))
    params = network.init(jax.random.key(0))
    batch = _batch(network, params)
    hp = HyperParams(vf_coef=0.5, ent_coef=0.01)
    loss, terms = jax.jit(ppo_loss, static_argnums=1)(params, network, batch, hp)
    out = network.apply(params, batch.obs)
    adv = np.asarray(normalize_advantages(batch.advantage))
    # At the behaviour parameters every ratio is 1: the clip is inactive, L_clip = -mean(A) = 0.
    assert float(terms.policy_loss) == pytest.approx(-adv.mean(), abs=1e-6)
    value_loss = 0.5 * np.mean((np.asarray(out.value) - np.asarray(batch.target)) ** 2)
    assert float(terms.value_loss) == pytest.approx(value_loss, rel=1e-5)
    assert float(terms.entropy) == pytest.approx(0.5 * np.log(2 * np.pi * np.e), rel=1e-6)
    assert float(loss) == pytest.approx(
        float(terms.policy_loss) + 0.5 * value_loss - 0.01 * float(terms.entropy), rel=1e-5
    )
    assert float(terms.approx_kl) == pytest.approx(0.0, abs=1e-6)
    assert float(terms.clip_frac) == 0.0


def test_advantage_normalisation_is_per_minibatch():
    adv = jnp.array([1.0, 2.0, 3.0, 4.0])
    out = normalize_advantages(adv)
    assert float(out.mean()) == pytest.approx(0.0, abs=1e-6)
    assert float(out.std()) == pytest.approx(1.0, abs=1e-5)
