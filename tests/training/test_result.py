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
    text = result.summary()
    assert text.startswith("nothing left to train: the run had finished its 0 steps"), text
    assert "SPS" not in text and "trained" not in text.split(";")[0]


def test_a_run_without_a_finished_episode_says_it_has_no_final_return(tmp_path):
    metrics = {"env_steps": np.array([[256.0, 512.0]] * 4)}
    members = tuple((0, s) for s in range(4))
    many = TrainResult(tmp_path, members, None, metrics, 1.0, 0.5, 1000.0, np.full(4, np.nan))
    assert "no final return: none of the 4 agents finished one" in many.summary()
    assert "nan" not in many.summary()
    one = TrainResult(tmp_path, members[:1], None, metrics, 1.0, 0.5, 1000.0, np.full(1, np.nan))
    assert "no final return: no episode finished" in one.summary()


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


def test_train_reports_the_iqm_with_a_bootstrap_interval_as_eval_and_sweep_do(tmp_path):
    """One aggregate across agents everywhere: the IQM and its percentile-bootstrap 95%
    interval, named where it is printed; summary.json holds the same numbers."""
    from jaxppo.analysis.stats import describe_iqm, iqm_interval
    from jaxppo.store.spec import Member

    finals = np.array([-300.0, -160.0, -150.0, -140.0, -100.0, math.nan])
    result = TrainResult(
        run_dir=tmp_path,
        members=tuple(Member(0, s) for s in range(6)),
        state=None,
        metrics={"env_steps": np.array([[256.0, 512.0]] * 6)},
        total_s=1.0,
        compile_s=0.5,
        steady_sps=1000.0,
        final_returns=finals,
    )
    iqm, low, high = iqm_interval(finals)
    assert result.final_return == iqm and low <= iqm <= high
    text = result.summary()
    assert f"final return IQM {iqm:.1f} [95% bootstrap CI {low:.1f}, {high:.1f}] over 5 agents" in (
        text
    )
    assert "(1 without a finished episode)" in text
    summary = result.to_json()
    assert summary["final_return"] == iqm and summary["final_return_ci95"] == [low, high]
    assert summary["final_return_aggregate"].startswith("IQM")
    assert summary["final_return_mean"] is None  # one agent has no final return
    # Two agents: the IQM trims nothing (their mean) and the interval stays between them,
    # where a t-interval of two values reaches 6.4 times their spread past each.
    two = TrainResult(tmp_path, ((0, 0), (0, 1)), None, result.metrics, 1.0, 0.5, 1.0,
                      np.array([-200.0, -100.0]))  # fmt: skip
    assert two.final_return == -150.0
    assert -200.0 <= two.final_return_interval[0] <= two.final_return_interval[1] <= -100.0
    assert describe_iqm(-150.0, -150.0, -150.0, 1) == "-150.0 (1 seed)"
