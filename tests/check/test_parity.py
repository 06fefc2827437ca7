"""`jaxppo check`'s numbers: they pass on the real env and fail on a perturbed one."""

import jax
import pytest

from jaxppo.check import parity
from jaxppo.envs import PendulumParams
from jaxppo.ppo.acting import make_act
from jaxppo.ppo.update import acting_stats, make_components
from tests.helpers import trained_fast_preset


@pytest.fixture(scope="module")
def policy():
    config, state = trained_fast_preset(150_000)
    parts = make_components(config)
    act = jax.jit(make_act(parts.network))
    return parity.PolicyUnderTest(act, state.params, acting_stats(config, state))


@pytest.mark.slow  # the check's evaluation section, on a trained policy
def test_evaluation_parity_passes_on_the_real_env(policy):
    section = parity.evaluation_parity(policy, num_injected=30, num_episodes=300)
    assert section.passed, section.figures
    assert section.figures["max |return difference|"] <= 1e-3
    assert section.figures["Welch df"] > 100


def test_evaluation_parity_detects_a_perturbed_env(finished_run):
    # Any policy tells the perturbed env apart: the shared run's, briefly trained.
    policy = parity.policy_functions(str(finished_run))
    section = parity.evaluation_parity(
        policy, num_injected=10, num_episodes=40, params=PendulumParams(g=10.5)
    )
    assert not section.passed
    assert section.figures["max |return difference|"] > 1.0


# The sections pass on every native env: tests/reference/test_every_native_env.py.


def test_reset_section_detects_wrong_bounds():
    assert not parity.reset_distribution(5_000, params=PendulumParams(y_init=1.3)).passed


@pytest.mark.slow
def test_jaxppo_check_quick_passes(tmp_path):
    from tests.launch import jaxppo

    proc = jaxppo("check", "--quick", "--out", tmp_path / "check", timeout=900)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert (tmp_path / "check" / "report.md").is_file()
    assert (tmp_path / "check" / "learning_parity.png").is_file()
    assert "FAIL" not in proc.stdout


def test_a_check_replaces_its_own_learning_runs_and_nothing_else(tmp_path, finished_run):
    """A second check (of the env, or in the same --out) made way for its learning runs by
    removing the earlier check's; a folder holding anything else is refused, untouched."""
    import shutil

    from jaxppo.check.learning import replace_learning_runs as _replace_learning_runs
    from jaxppo.errors import RunFolderError

    root = tmp_path / "runs" / "learning-Pendulum-v1" / "jax"
    shutil.copytree(finished_run, root / "seed-0")
    _replace_learning_runs(root)
    assert not root.exists()
    shutil.copytree(finished_run, root / "seed-0")
    (root / "notes.txt").write_text("mine")
    with pytest.raises(RunFolderError, match="holds 'notes.txt', which no check wrote"):
        _replace_learning_runs(root)
    assert (root / "notes.txt").read_text() == "mine" and (root / "seed-0").is_dir()
    link = tmp_path / "link"
    link.symlink_to(root)
    with pytest.raises(RunFolderError, match="is not a folder of the check's learning runs"):
        _replace_learning_runs(link)


def test_learning_bands_stay_within_what_the_seeds_returned():
    """Four seeds at CartPole's 500 and one at 9.3: mean ± std reached 640; the band of the
    mean stays within [9.3, 500] at every step."""
    import numpy as np

    from jaxppo.check.suite import learning_band

    steps = np.arange(1.0, 51.0)
    runs = [(steps, np.full(50, 500.0)) for _ in range(4)] + [(steps, np.full(50, 9.3))]
    grid, mean, low, high = learning_band(runs)
    assert np.array_equal(grid, steps)
    assert (low >= 9.3).all() and (high <= 500.0).all() and (low <= mean).all()
    assert (mean <= high).all() and (high > low).all()
    assert learning_band([(steps, np.full(50, np.nan))]) is None  # no finished episode


def test_learning_parity_trains_a_preset_with_memory_without_it_on_both_sides(tmp_path):
    # The gymnasium backend carries no recurrent state; learning parity compares the envs.
    from jaxppo.check.learning import learning_runs
    from jaxppo.check.suite import PLANS

    runs = learning_runs(PLANS["full"], tmp_path, env_id="StatelessCartPole-v1")
    assert runs.preset_name == "stateless-cartpole" and runs.config.memory == "none"
    assert runs.without_memory and not runs.at_preset_budget  # the policy under test: its own
    pendulum = learning_runs(PLANS["full"], tmp_path)
    assert pendulum.at_preset_budget and not pendulum.without_memory
