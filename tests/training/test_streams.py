"""Seeds' streams are independent: the first rollout's actions of 1,000 seeds show no
correlation between seeds, whatever their distance, and a stream that did correlate would
be caught (the same statistic on seeds sharing keys)."""

import dataclasses

import jax
import numpy as np
import pytest

from jaxppo.config import HyperParams
from jaxppo.ppo.seeding import keys_from_seeds
from jaxppo.ppo.update import make_collect, make_init
from jaxppo.store.spec import stack_hparams
from tests.helpers import TINY

CONFIG = dataclasses.replace(TINY, env="CartPole-v1")
SEEDS = 1000
LAGS = (1, 2, 3, 4, 7, 8, 16, 31, 32, 64, 100, 256, 500)
# Under independence each lag's mean correlation has std 1/sqrt(values x pairs), about 0.003
# here; a bound of 0.03 is ten of those, and far below what shared or shifted keys give.
BOUND = 0.03


# Seed sets the tests compare: consecutive seeds, seeds far apart in value (high words,
# powers of two), and neighbouring seeds sharing a key (a seed's low bit dropped).
SEED_SETS = {
    "consecutive": list(range(SEEDS)),
    "far apart": [s * 2**32 + (s % 3) * 2**20 for s in range(SEEDS)],
    "sharing keys": [s // 2 for s in range(SEEDS)],
}


def first_actions_of(seed_sets: dict[str, list[int]]) -> dict[str, np.ndarray]:
    """Each set's `[S, T * B]` float actions in every agent's first rollout, drawn exactly as
    training draws them (init, then the first update's rollout key); all sets in one call."""
    init, collect = make_init(CONFIG), make_collect(CONFIG)

    def one(key, hparams):
        _, _, traj = collect(init(key, hparams))
        return traj.action.reshape(-1)

    seeds = [seed for values in seed_sets.values() for seed in values]
    hparams = stack_hparams([HyperParams()] * len(seeds))
    # lax.map, one agent at a time: a vmap over thousands of agents of this program has
    # hung on the CPU backend's two-thread pool (the bits are the same either way).
    run = jax.jit(lambda keys, hparams: jax.lax.map(lambda a: one(*a), (keys, hparams)))
    actions = np.asarray(run(keys_from_seeds(seeds), hparams), np.float64)
    bounds = np.cumsum([0, *(len(values) for values in seed_sets.values())])
    return {
        name: actions[a:b] for name, a, b in zip(seed_sets, bounds[:-1], bounds[1:], strict=True)
    }


@pytest.fixture(scope="module")
def first_actions() -> dict[str, np.ndarray]:
    return first_actions_of(SEED_SETS)


def lag_correlations(actions: np.ndarray) -> dict[int, float]:
    """Mean Pearson correlation between the action vectors of seeds `s` and `s + lag`, each
    position centred and scaled over the seeds first."""
    z = (actions - actions.mean(axis=0)) / (actions.std(axis=0) + 1e-12)
    return {lag: float(np.mean(z[:-lag] * z[lag:])) for lag in LAGS}


def test_the_first_actions_of_a_thousand_seeds_are_uncorrelated(first_actions):
    for name in ("consecutive", "far apart"):
        actions = first_actions[name]
        assert 0.4 < actions.mean() < 0.6, f"{name}: CartPole's first actions are coin flips"
        correlations = lag_correlations(actions)
        assert max(abs(c) for c in correlations.values()) < BOUND, (name, correlations)


def test_the_statistic_catches_correlated_streams(first_actions):
    assert lag_correlations(first_actions["sharing keys"])[1] > 10 * BOUND
