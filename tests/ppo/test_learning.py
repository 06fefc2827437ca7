"""Learning happens: a short default-preset run beats a random policy by a wide margin."""

import jax
import numpy as np
import pytest

from jaxppo import envs
from jaxppo.analysis.evaluate import evaluate_gymnasium, evaluate_jax
from jaxppo.ppo.acting import make_act
from jaxppo.ppo.update import acting_stats, make_components
from jaxppo.presets import PRESETS
from tests.helpers import trained_fast_preset


def _random_policy_return(env, episodes=100):
    def act(params, stats, obs, key):  # obs [N, 3] -> uniform torques [N, 1]
        return jax.random.uniform(key, obs.shape[:-1] + (1,), minval=-2.0, maxval=2.0)

    return evaluate_jax(act, None, None, env, episodes, seed=5).mean


@pytest.mark.slow  # the default suite's learning checks are the probes (test_probes.py)
def test_short_default_run_beats_random_policy():
    config, state = trained_fast_preset(300_000)
    parts = make_components(config)
    act = make_act(parts.network)
    trained = evaluate_jax(
        act, state.params, acting_stats(config, state), parts.env, 100, seed=5
    ).mean
    random = _random_policy_return(envs.make("Pendulum-v1"))
    print(f"trained {trained:.1f} vs random {random:.1f}")
    assert random < -1000
    assert trained > random + 400


@pytest.mark.slow
def test_default_preset_solves_pendulum_in_gymnasium():
    preset = PRESETS["fast"]
    _, state = trained_fast_preset(preset.config.total_steps)
    parts = make_components(preset.config)
    act = make_act(parts.network)
    result = evaluate_gymnasium(
        act, state.params, acting_stats(preset.config, state), "Pendulum-v1", 100, seed=0
    )
    print(f"gymnasium mean return {result.mean:.1f} ± {result.std:.1f}")
    assert np.isfinite(result.mean) and result.mean >= -200
