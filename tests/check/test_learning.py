"""Learning parity's gymnasium side trains in a process of its own, beside the check."""

import dataclasses

import numpy as np
import pytest

from jaxppo.check import learning
from jaxppo.config import HyperParams
from jaxppo.errors import RunFolderError
from tests.helpers import TINY_RUN


def _runs(tmp_path, config, seeds=1):
    return learning.LearningRuns("tiny", config, HyperParams(), tmp_path / "runs", seeds, 2)


@pytest.mark.integration  # the gymnasium side's own process
def test_the_gymnasium_seeds_train_in_their_own_process(tmp_path):
    runs = _runs(tmp_path, dataclasses.replace(TINY_RUN, env="CartPole-v1"), seeds=2)
    result = learning._gymnasium_result(learning.start_gymnasium_seeds(runs))
    assert not isinstance(result, str), result
    curves, finals = result
    assert len(curves) == 2 and finals.shape == (2,) and np.all(np.isfinite(finals))
    for seed in (0, 1):  # each seed's run folder, as `jaxppo train` writes it
        folder = tmp_path / "runs" / "gymnasium" / f"seed-{seed}"
        assert (folder / "summary.json").is_file() and (folder / "config.json").is_file()
        assert '"env_backend": "gymnasium"' in (folder / "config.json").read_text()


@pytest.mark.integration
def test_a_failed_gymnasium_side_is_a_failed_section_with_its_line(tmp_path):
    runs = _runs(tmp_path, dataclasses.replace(TINY_RUN, env="Pendulum-v1", total_steps=-5))
    section, curves = learning.learning_parity(
        dataclasses.replace(runs, seeds=0), learning.start_gymnasium_seeds(runs)
    )
    assert not section.passed and curves == {}
    error = section.figures["error"]
    assert error.startswith("the gymnasium backend's seeds: ") and "total_steps" in error
    assert "\n" not in error and "Traceback" not in error


def test_an_earlier_checks_policy_is_reused_only_while_its_preset_is_unchanged(
    finished_run, tmp_path
):
    """The check keeps its policy under test in `OUT/runs/policy-<env>` between checks: a
    preset changed since (other hyperparameters, another layout) is a new policy to train,
    and what makes way for it removes only a run a check wrote."""
    from jaxppo.check.suite import policy_is_current
    from jaxppo.store.run_folder import RunFolder
    from tests.helpers import copy_run

    spec = RunFolder(finished_run).read_spec()
    config, hparams = spec.config, spec.hparams
    assert policy_is_current(finished_run, config, hparams)
    assert not policy_is_current(finished_run, config, hparams.replace(ent_coef=0.5))
    assert not policy_is_current(
        finished_run, dataclasses.replace(config, num_envs=config.num_envs * 2), hparams
    )
    assert not policy_is_current(tmp_path / "none", config, hparams)

    old = copy_run(finished_run, tmp_path / "policy-old")
    learning.replace_check_run(old)
    assert not old.exists()
    learning.replace_check_run(tmp_path / "never")  # nothing there: nothing to do
    planted = tmp_path / "planted"
    planted.mkdir()
    (planted / "notes.txt").write_text("mine")
    link = tmp_path / "link"
    link.symlink_to(finished_run)
    for path in (planted, link):
        with pytest.raises(RunFolderError, match="holds no run a check wrote"):
            learning.replace_check_run(path)
    assert (planted / "notes.txt").is_file() and finished_run.is_dir()
