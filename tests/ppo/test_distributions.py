"""Action distributions chosen by the space: Gaussian for a Box, categorical for a Discrete,
one categorical per dimension for a MultiDiscrete; legal-action masks."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from jaxppo.envs.spaces import Box, Discrete, MultiDiscrete
from jaxppo.ppo.distributions import (
    Categorical,
    DistParams,
    Gaussian,
    MultiCategorical,
    distribution_for,
)

BOX = Box(low=np.full((2,), -1.0), high=np.full((2,), 1.0))
DISCRETE = Discrete(3)
LOGITS = jnp.array([[0.5, -1.0, 2.0], [0.0, 0.0, 0.0]], jnp.float32)


def test_distribution_is_chosen_by_the_space():
    assert isinstance(distribution_for(BOX), Gaussian)
    assert isinstance(distribution_for(DISCRETE), Categorical)
    with pytest.raises(ValueError, match="one-dimensional"):
        distribution_for(Box(low=np.zeros((2, 2)), high=np.ones((2, 2))))
    with pytest.raises(ValueError, match="no action distribution"):
        distribution_for("Tuple")


def test_sizes_follow_the_space():
    g, c = distribution_for(BOX), distribution_for(DISCRETE)
    assert (g.head_size, g.log_std_size, g.action_shape, g.noise_shape((5, 4))) == (
        2,
        2,
        (2,),
        (5, 4, 2),
    )
    assert (c.head_size, c.log_std_size, c.action_shape, c.noise_shape((5, 4))) == (
        3,
        0,
        (),
        (5, 4, 3),
    )
    assert c.action_dtype == jnp.int32 and g.action_dtype == jnp.float32


@pytest.mark.parametrize("jit", [False, True])
def test_categorical_log_prob_entropy_and_mode_closed_forms(jit):
    c = distribution_for(DISCRETE)
    dist = DistParams(LOGITS, None)
    wrap = jax.jit if jit else (lambda f: f)
    p = np.exp(LOGITS) / np.exp(LOGITS).sum(-1, keepdims=True)
    action = jnp.array([2, 1], jnp.int32)
    np.testing.assert_allclose(wrap(c.log_prob)(dist, action), np.log(p[[0, 1], [2, 1]]), rtol=1e-6)
    np.testing.assert_allclose(wrap(c.entropy)(dist), -(p * np.log(p)).sum(-1), rtol=1e-6)
    np.testing.assert_allclose(c.entropy(dist)[1], np.log(3.0), rtol=1e-6)
    np.testing.assert_array_equal(wrap(c.mode)(dist), [2, 0])


def test_gumbel_max_samples_follow_the_softmax():
    c = distribution_for(DISCRETE)
    n = 60_000
    noise = c.draw_noise(jax.random.key(0), (n,))
    logits = jnp.broadcast_to(LOGITS[0], (n, 3))
    samples = np.asarray(jax.jit(c.sample)(DistParams(logits, None), noise))
    counts = np.bincount(samples, minlength=3)
    p = np.asarray(jax.nn.softmax(LOGITS[0]), np.float64)
    p = p / p.sum()
    chi = stats.chisquare(counts, n * p)
    assert chi.pvalue > 1e-3, (counts, n * p)
    assert samples.dtype == np.int32 and set(np.unique(samples)) <= {0, 1, 2}


def test_categorical_to_env_adds_the_start():
    c = distribution_for(Discrete(3, start=-1))
    np.testing.assert_array_equal(c.to_env(jnp.array([0, 1, 2])), [-1, 0, 1])
    assert c.to_env(jnp.array([0])).dtype == jnp.int32


def test_gaussian_sample_is_mean_plus_std_noise_and_to_env_clips():
    g = distribution_for(BOX)
    dist = DistParams(jnp.array([[0.5, -0.5]]), jnp.array([0.0, np.log(2.0)], jnp.float32))
    noise = jnp.array([[1.0, -1.0]])
    action = g.sample(dist, noise)
    np.testing.assert_allclose(action, [[1.5, -2.5]], rtol=1e-6)
    np.testing.assert_allclose(g.to_env(action), [[1.0, -1.0]])
    assert g.to_env(action).dtype == jnp.float32
    np.testing.assert_array_equal(g.mode(dist), dist.head)
    expected = stats.norm(0.5, 1.0).logpdf(1.5) + stats.norm(-0.5, 2.0).logpdf(-2.5)
    assert float(g.log_prob(dist, action)[0]) == pytest.approx(expected, rel=1e-6)


def test_discrete_space_has_gymnasiums_semantics():
    import gymnasium

    space = Discrete(2)
    assert space.to_gymnasium() == gymnasium.spaces.Discrete(2)
    assert Discrete(3, start=-1).to_gymnasium() == gymnasium.spaces.Discrete(3, start=-1)
    assert space.contains(1) and space.contains(np.int64(0)) and not space.contains(2)
    assert not space.contains(0.0) and not space.contains(True) and not space.contains([1])
    assert space.shape == () and space.dtype == np.int64
    assert hash(space) == hash(Discrete(2)) and space != Discrete(3)
    for bad in (0, -1, 2.5, True):
        with pytest.raises(ValueError, match="n must be a positive integer"):
            Discrete(bad)


MULTI = MultiDiscrete((3, 2), start=(1, -1))


@pytest.mark.parametrize("jit", [False, True])
def test_a_multi_categorical_is_a_sum_of_independent_categoricals(jit):
    dist = distribution_for(MULTI)
    assert isinstance(dist, MultiCategorical)
    assert (dist.head_size, dist.mask_size, dist.action_shape) == (5, 5, (2,))
    logits = jnp.array([[0.5, -1.0, 2.0, 0.3, -0.3]], jnp.float32)
    params = DistParams(logits, None)
    action = jnp.array([[2, 0]], jnp.int32)
    f = (lambda fn: jax.jit(fn)) if jit else (lambda fn: fn)
    p0 = np.asarray(jax.nn.softmax(logits[0, :3]))
    p1 = np.asarray(jax.nn.softmax(logits[0, 3:]))
    log_prob = f(dist.log_prob)(params, action)
    np.testing.assert_allclose(log_prob, np.log(p0[2]) + np.log(p1[0]), rtol=1e-6)
    entropy = f(dist.entropy)(params)
    np.testing.assert_allclose(entropy, stats.entropy(p0) + stats.entropy(p1), rtol=1e-5)
    assert f(dist.mode)(params).tolist() == [[2, 0]]
    # to_env adds each dimension's start.
    assert dist.to_env(action).tolist() == [[3, -1]]


def test_multi_categorical_samples_each_dimension_from_its_softmax():
    dist = distribution_for(MULTI)
    logits = jnp.array([0.5, -1.0, 2.0, 1.0, -1.0], jnp.float32)
    noise = dist.draw_noise(jax.random.key(0), (40_000,))
    samples = np.asarray(
        dist.sample(DistParams(jnp.broadcast_to(logits, (40_000, 5)), None), noise)
    )
    for d, (lo, hi) in enumerate(((0, 3), (3, 5))):
        freq = np.bincount(samples[:, d], minlength=hi - lo) / len(samples)
        np.testing.assert_allclose(freq, jax.nn.softmax(logits[lo:hi]), atol=0.01)


@pytest.mark.parametrize("space", [DISCRETE, MULTI], ids=["Discrete", "MultiDiscrete"])
def test_a_masked_action_is_never_sampled_nor_the_mode(space):
    dist = distribution_for(space)
    n = 20_000
    # The illegal actions get the largest logits, so without the mask they would dominate.
    logits = jnp.broadcast_to(
        jnp.arange(dist.head_size, dtype=jnp.float32) * 3.0, (n, dist.head_size)
    )
    mask = jax.random.bernoulli(jax.random.key(1), 0.5, (n, dist.mask_size))
    masked = dist.masked(DistParams(logits, None), mask)
    samples = dist.sample(masked, dist.draw_noise(jax.random.key(2), (n,)))
    modes = dist.mode(masked)
    nvec = space.nvec if isinstance(space, MultiDiscrete) else (space.n,)
    for chosen in (samples, modes):
        chosen = np.asarray(chosen).reshape(n, -1)
        for d, (n_d, end) in enumerate(zip(nvec, np.cumsum(nvec), strict=True)):
            rows = np.asarray(mask[:, end - n_d : end])
            legal_somewhere = rows.any(axis=1)
            picked = rows[np.arange(n), chosen[:, d]]
            assert picked[legal_somewhere].all()  # only a row with no legal action is free
    # The log-probabilities are over the legal actions: they sum to one, and illegal ones
    # contribute nothing to the entropy (which is finite).
    row = DistParams(logits[:1], None)
    one = jnp.array(
        [[True, False, True]] if space is DISCRETE else [[True, False, True, False, True]]
    )
    m = dist.masked(row, one)
    assert np.isfinite(np.asarray(dist.entropy(m))).all()
    if space is DISCRETE:
        p = jnp.exp(jax.nn.log_softmax(m.head))
        np.testing.assert_allclose(p[0, 1], 0.0, atol=0)
        np.testing.assert_allclose(p.sum(), 1.0, rtol=1e-6)
        legal = jax.nn.softmax(logits[0, jnp.array([0, 2])])
        np.testing.assert_allclose(dist.entropy(m), stats.entropy(np.asarray(legal)), rtol=1e-5)


def test_multi_discrete_space_has_gymnasiums_semantics():
    import gymnasium

    assert MULTI.contains(np.array([3, 0])) and not MULTI.contains(np.array([4, 0]))
    assert not MULTI.contains(np.array([1.0, 0.0])) and not MULTI.contains(np.array([1]))
    theirs = MULTI.to_gymnasium()
    assert isinstance(theirs, gymnasium.spaces.MultiDiscrete)
    assert theirs.start.tolist() == [1, -1]
    binary = MultiDiscrete((2, 2, 2), dtype=np.int8).to_gymnasium()
    assert isinstance(binary, gymnasium.spaces.MultiBinary) and binary.n == 3
    with pytest.raises(ValueError, match="nvec"):
        MultiDiscrete((3, 0))
