"""Learning parity's gymnasium side trains in a process of its own, beside the check."""

import dataclasses

import numpy as np
import pytest

from jaxppo.check import learning
from jaxppo.config import HyperParams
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
