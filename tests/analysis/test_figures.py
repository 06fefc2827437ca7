"""What the learning-curve figures say: one vocabulary on their axes (curve.png and `jaxppo
plot` alike), compact step ticks, a title naming the runs, bands inside the seeds' range,
and one clock per update against wall time."""

import math

import numpy as np
import pytest

from jaxppo.analysis.compare import X_LABELS, curves_figure, load_run_curves, plot_title
from jaxppo.analysis.plotting import (
    BAND_LABEL,
    SEED_LINES_LABEL,
    STEPS_LABEL,
    learning_curve_figure,
    pyplot,
    step_tick,
)
from tests.analysis.test_compare import make_run


def _ticks(ax):
    """The x tick labels inside the axes' view, as drawn."""
    ax.figure.canvas.draw()
    low, high = ax.get_xlim()
    return [t.get_text() for t in ax.get_xticklabels() if low <= t.get_position()[0] <= high]


def test_step_ticks_are_compact():
    assert [step_tick(v) for v in (0, 500, 250_000, 1_000_000, 1_500_000, 2e9)] == [
        "0", "500", "250k", "1M", "1.5M", "2B",
    ]  # fmt: skip


def test_curve_png_figure_says_per_agent_and_bands_stay_within_the_seeds():
    steps = np.arange(1, 201) * 5000.0  # to 1M steps
    rng = np.random.default_rng(0)
    returns = -1000 + np.cumsum(rng.normal(5, 20, size=(4, 200)), axis=1)
    fig = learning_curve_figure(
        steps, {"mean of 4 seeds": returns}, title="Pendulum-v1 (seeds 0-3)"
    )
    (ax,) = fig.axes
    try:
        assert ax.get_xlabel() == STEPS_LABEL == "environment steps (per agent)"
        assert ax.get_title() == "Pendulum-v1 (seeds 0-3)"
        ticks = _ticks(ax)
        assert "1M" in ticks and "200k" in ticks and not ax.xaxis.get_offset_text().get_text()
        legend = [t.get_text() for t in ax.get_legend().get_texts()]
        assert legend == [SEED_LINES_LABEL, "mean of 4 seeds", BAND_LABEL]
        (band,) = ax.collections
        ys = np.concatenate([p.vertices[:, 1] for p in band.get_paths()])
        assert returns.min() - 1e-6 <= ys.min() and ys.max() <= returns.max() + 1e-6
    finally:
        pyplot().close(fig)


def test_plot_figure_is_titled_and_shares_curve_pngs_axis(tmp_path):
    run = make_run(tmp_path / "run", seed=0, num_seeds=2, returns=lambda k, u, c: -900.0 + u + k,
                   steps_per_update=100_000, walls=[1.0, 2.0, 3.0])  # fmt: skip
    curves = load_run_curves(run, "run")
    fig = curves_figure(curves, "steps", plot_title(["run"], [c.env for c in curves]))
    (ax,) = fig.axes
    try:
        assert ax.get_xlabel() == STEPS_LABEL
        assert ax.get_title() == "Pendulum-v1: run"
        assert all(t.endswith(("k", "M")) or t == "0" for t in _ticks(ax)), _ticks(ax)
    finally:
        pyplot().close(fig)
    assert X_LABELS["time"].startswith("wall time")


def test_plot_title_names_few_runs_and_counts_many():
    assert plot_title(["a", "b"], ["CartPole-v1"] * 2) == "CartPole-v1: a vs b"
    assert plot_title(list("abcde"), ["Pendulum-v1", "Acrobot-v1"]) == (
        "Pendulum-v1, Acrobot-v1: 5 runs"
    )
    assert plot_title(["x" * 60, "y" * 60], ["E"]) == "E: 2 runs"


def test_against_time_an_update_is_placed_when_its_last_agent_did_it(tmp_path):
    """Two agents on one clock finish an update at different times (the shards of a
    multi-process run): the update sits at the later one, whichever row comes last."""
    run = make_run(tmp_path / "run", seed=0, num_seeds=2, returns=lambda k, u, c: -1.0,
                   steps_per_update=100, walls=[1.0, 2.0])  # fmt: skip
    path = run / "metrics.csv"
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    wall, seed = header.index("wall_s"), header.index("seed")
    rows = [line.split(",") for line in lines[1:]]
    for row in rows:  # seed 0 finishes each update 0.5 s after seed 1
        row[wall] = f"{float(row[wall]) + (0.5 if row[seed] == '0' else 0.0):.3f}"
    path.write_text("\n".join([lines[0], *(",".join(r) for r in rows)]) + "\n")
    (curve,) = load_run_curves(run, "run", "time")
    assert curve.x.tolist() == pytest.approx([1.5, 2.5])
    assert not any(math.isnan(x) for x in curve.x)


def test_every_point_of_a_multi_seed_curve_averages_every_seed():
    """Four seeds at 500 and one that finished an episode only in updates 0 and 5 (return
    9.3): each update's point averages all five (each seed's last episode carried forward),
    where averaging the episodes that ended in it swung between 9.3 and 500."""
    from jaxppo.analysis.plotting import RETURN_LABEL, carried_forward, seed_band

    returns = np.full((5, 10), 500.0)
    returns[4] = np.nan
    returns[4, [0, 5]] = 9.3
    returns[0, 3] = np.nan  # an update in which one of the good seeds finished no episode
    mean, low, high = seed_band(returns)
    np.testing.assert_allclose(mean, (4 * 500 + 9.3) / 5)
    assert np.all(low >= 9.3) and np.all(high <= 500.0)
    np.testing.assert_array_equal(carried_forward([[np.nan, 1.0, np.nan, 2.0]]),
                                  [[np.nan, 1.0, 1.0, 2.0]])  # fmt: skip
    fig = learning_curve_figure(np.arange(1, 11) * 100.0, {"run": returns})
    try:
        assert fig.axes[0].get_ylabel() == RETURN_LABEL  # the figure says what a point is
    finally:
        pyplot().close(fig)
