"""Every entry of the native env table (`envs.NATIVE_ENVS`), through the generic bridge and its
twin: one registration gives make, the twin, the preset and gymnasium's own values, and the
dynamics and resets pass the check's sections (float32 here; bit-exact where the twin says so
in the x64 tier). The per-env test files keep what is particular to each env."""

import gymnasium
import jax
import numpy as np
import pytest

from jaxppo import envs
from jaxppo.check import parity
from jaxppo.envs import NATIVE_ENVS, Box, Discrete
from jaxppo.presets import PRESETS, preset_for_env
from jaxppo.reference import twins
from tests.helpers import env_params

ENTRIES = pytest.mark.parametrize("entry", NATIVE_ENVS, ids=[e.id for e in NATIVE_ENVS])
# The sections step gymnasium in Python: the default tier runs them on one Box and one
# Discrete env (`helpers.DEFAULT_TIER_ENVS`), the slow tier on every other.
SECTIONS_BY_TIER = pytest.mark.parametrize("env_id", env_params([e.id for e in NATIVE_ENVS]))


@ENTRIES
def test_one_entry_gives_the_env_its_twin_and_its_preset(entry):
    env = envs.make(entry.id)
    assert type(env) is entry.env and entry.id in envs.registered_ids()
    assert twins.has_twin(entry.id) and twins.get(entry.id).env_id == entry.id
    assert preset_for_env(entry.id) == entry.preset
    assert PRESETS[entry.preset].config.env == entry.id


@ENTRIES
def test_spaces_limit_and_threshold_are_gymnasiums(entry):
    env, theirs = envs.make(entry.id), gymnasium.make(entry.id)
    spec = gymnasium.spec(entry.id)
    assert int(env.default_params.max_episode_steps) == spec.max_episode_steps
    if spec.reward_threshold is not None:  # an env gymnasium gives none may set its own
        assert env.reward_threshold == spec.reward_threshold
    for ours, ref in (
        (env.observation_space, theirs.observation_space),
        (env.action_space, theirs.action_space),
    ):
        assert ours.to_gymnasium() == ref  # kind, shape, dtype and bounds
        if isinstance(ours, Box):
            assert ours.dtype == np.float32
            np.testing.assert_array_equal(np.asarray(ours.low), ref.low)
            np.testing.assert_array_equal(np.asarray(ours.high), ref.high)
        else:
            assert isinstance(ours, Discrete) and ours.n == ref.n


@SECTIONS_BY_TIER
def test_dynamics_and_resets_pass_the_checks_sections(env_id):
    if jax.config.jax_enable_x64:
        pytest.skip("float32: the x64 tier runs the bit-exact test below")
    dynamics = parity.dynamics(500, 50, env_id=env_id)  # the check's own 50 episodes
    assert dynamics.passed, dynamics.figures
    assert dynamics.figures["injected steps"] > 500  # the twin's hard cases as well
    # The report leads with the scaled error: a hard case's huge state makes the unscaled one
    # read as a failure when it is within that state's own float32 spacing.
    errors = [name for name in dynamics.figures if "error" in name]
    assert errors[0] == "max state error / the twin's float32 scale", errors
    resets = parity.reset_distribution(5_000, env_id=env_id)
    assert resets.passed, resets.figures


@pytest.mark.x64
@ENTRIES
def test_x64_dynamics_are_bit_identical_where_the_twin_says_so(entry):
    assert jax.config.jax_enable_x64
    dynamics = parity.dynamics(2_000, 10, env_id=entry.id)
    assert dynamics.passed, dynamics.figures
    if not twins.get(entry.id).exactness:  # the twin states why where it is not bit-exact
        assert dynamics.figures["states not bit-identical"] == 0
        assert dynamics.figures["obs not bit-identical"] == 0
        assert dynamics.figures["terminated differs"] == 0
