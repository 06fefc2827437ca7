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


def test_repr_is_one_short_line(tmp_path):
    updates = 10_000
    result = TrainResult(
        run_dir=tmp_path / "run",
        members=((0, 0), (0, 1)),
        state=None,
        metrics={"env_steps": np.tile(np.arange(1, updates + 1) * 256.0, (2, 1))},
        total_s=12.34,
        compile_s=4.56,
        steady_sps=81_234.5,
        final_returns=np.array([-160.25, -140.5]),
    )
    text = repr(result)
    assert "\n" not in text and len(text) < 300
    assert text.startswith(f"TrainResult(run_dir='{tmp_path / 'run'}', agents=2, updates=10000")
    for part in ("env_steps=2,560,000", "final_return=-150.4 (agents -160.2 to -140.5)"):
        assert part in text
    assert "total_s=12.3, compile_s=4.6, steady_sps=81,234" in text


def test_summary_says_what_its_return_is(tmp_path):
    result = TrainResult(
        run_dir=tmp_path,
        members=((0, 0),),
        state=None,
        metrics={"env_steps": np.array([[256.0, 512.0]])},
        total_s=1.0,
        compile_s=0.5,
        steady_sps=1000.0,
        final_returns=np.array([-150.0]),
    )
    assert "final return -150.0 (mean training return over the last 10% of updates)" in (
        result.summary()
    )
