"""What a training call reports: throughput that agrees with wall time, and a summary that
says when there was nothing left to train."""

import math

import numpy as np

from jaxppo.training.result import TrainResult, _side_by_side_sps


def test_shares_side_by_side_give_their_steps_over_the_longest_share():
    # Two shares: 10 s and 20 s after compiling at 100 and 50 SPS: 2,000 steps in 20 s.
    timings = np.array([[2.0, 100.0, 12.0], [3.0, 50.0, 23.0]])
    assert _side_by_side_sps(timings) == 100.0
    # Never more than the sum, and never the sum of two paces over different spans.
    assert _side_by_side_sps(timings) < timings[:, 1].sum()
    assert math.isnan(_side_by_side_sps(np.array([[2.0, np.nan, 2.5], [3.0, np.nan, 3.1]])))


def test_a_call_that_trained_nothing_says_so(tmp_path):
    result = TrainResult(
        run_dir=tmp_path,
        members=(),
        state=None,
        metrics={"env_steps": np.zeros((1, 0))},
        total_s=1.0,
        compile_s=0.9,
        steady_sps=math.nan,
        final_returns=np.array([-150.0]),
    )
    assert "nothing left to train" in result.summary() and "SPS" not in result.summary()
