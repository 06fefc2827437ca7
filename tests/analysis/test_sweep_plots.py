"""A sweep's figures and tables, built from synthetic results (nothing trains): sweep.png's
panels, legend and ticks, the learning curves' colours, legend and title, sweep.md's table."""

import itertools
import math

import matplotlib.colors
import numpy as np
import pytest

from jaxppo.analysis.plotting import learning_curve_figure, pyplot
from jaxppo.analysis.sweep_plot import sweep_figure
from jaxppo.analysis.sweep_report import (
    Result,
    Threshold,
    rank,
    to_csv,
    to_json,
    to_markdown,
)
from jaxppo.presets import PRESETS
from jaxppo.store.spec import RunSpec
from jaxppo.training.result import curve_title


def result(iqm, group="all", static=None, **combo):
    finals = (iqm - 5.0, iqm, iqm + 5.0) if math.isfinite(iqm) else (math.nan,) * 3
    low, high = (iqm - 5.0, iqm + 5.0) if math.isfinite(iqm) else (math.nan, math.nan)
    return Result(group, static or {}, combo, iqm, low, high, finals, (0, 1, 2), 1.0)


def grid_report():
    """lr x ent_coef within two num_envs groups: points that share an lr in every panel."""
    results = [
        result(-100.0 * (i + 1), f"num_envs={n}", {"num_envs": n}, ent_coef=e, lr=lr)
        for i, (n, e, lr) in enumerate(itertools.product((8, 16), (0.0, 0.01), (1e-4, 3e-4, 1e-3)))
    ]
    return rank(results, ("ent_coef", "lr"), ("num_envs",), 3, 1000)


def _drawn(fig):
    fig.canvas.draw()
    return fig.canvas.get_renderer()


def _tick_boxes(ax, renderer):
    labels = [t for t in ax.get_xticklabels() if t.get_visible() and t.get_text()]
    return [t.get_window_extent(renderer) for t in labels], [t.get_text() for t in labels]


def _overlapping(boxes):
    return [(a, b) for a, b in itertools.combinations(boxes, 2) if a.overlaps(b)]


def test_every_combination_has_its_own_style_and_legend_entry():
    report = grid_report()
    fig = sweep_figure(report, "Pendulum-v1: sweep of num_envs x ent_coef x lr")
    try:
        panels = [ax for ax in fig.axes if ax.get_xlabel()]
        assert [ax.get_xlabel() for ax in panels] == ["num_envs", "ent_coef", "lr"]
        (legend,) = [ax.get_legend() for ax in fig.axes if ax.get_legend()]
        texts = [t.get_text() for t in legend.get_texts()]
        assert texts == [r.label() for r in report.results] and len(set(texts)) == 12
        assert "num_envs=8, ent_coef=0, lr=0.0001" in texts
        styles = {(h.get_color(), h.get_marker()) for h in legend.legend_handles}
        assert len(styles) == 12  # no two combinations look alike
        # Every panel shows every combination: the static one too, one category per group.
        for ax in panels:
            assert len(ax.containers) == 12
        assert [t.get_text() for t in panels[0].get_xticklabels()] == ["8", "16"]
        assert fig._suptitle.get_text().startswith("Pendulum-v1: sweep of")
    finally:
        pyplot().close(fig)


@pytest.mark.parametrize("values", [(1e-4, 3e-4, 1e-3), (1e-4, 2e-4, 3e-4, 1e-3, 1e-2), "random"])
def test_log_scale_tick_labels_do_not_overlap(values):
    if values == "random":  # a random search: 30 values log-uniform over three decades
        values = 10 ** np.random.default_rng(0).uniform(-5, -2, 30)
    results = [result(-100.0 - i, lr=float(v)) for i, v in enumerate(values)]
    fig = sweep_figure(rank(results, ("lr",), (), 3, 1000))
    try:
        (ax,) = [ax for ax in fig.axes if ax.get_xlabel() == "lr"]
        assert ax.get_xscale() == "log"
        boxes, texts = _tick_boxes(ax, _drawn(fig))
        assert len(texts) >= 2 and not _overlapping(boxes), texts
    finally:
        pyplot().close(fig)


def test_a_static_only_sweep_is_drawn_and_tabled():
    results = [result(-300.0, "hidden_sizes=64x64", {"hidden_sizes": (64, 64)}),
               result(-200.0, "hidden_sizes=8", {"hidden_sizes": (8,)})]  # fmt: skip
    report = rank(results, (), ("hidden_sizes",), 3, 1000)
    fig = sweep_figure(report)
    try:
        (ax,) = [ax for ax in fig.axes if ax.get_xlabel()]
        assert ax.get_xlabel() == "hidden_sizes" and len(ax.containers) == 2
        assert [t.get_text() for t in ax.get_xticklabels()] == ["8", "64,64"]
    finally:
        pyplot().close(fig)
    table = to_markdown(report)
    assert "|  |" not in table and "| rank | hidden_sizes | final return IQM |" in table
    assert "| 1 | 8 | -200.0 |" in table and "Best: hidden_sizes=8 " in table
    assert to_csv(report).splitlines()[1].startswith("1,runs/hidden_sizes=8,8,-200.0,")


def test_results_without_a_finished_episode_are_not_ranked():
    results = [result(math.nan, lr=1e-4), result(-50.0, lr=1e-3), result(math.nan, lr=3e-3)]
    report = rank(results, ("lr",), (), 3, 128)
    assert report.ranks() == [1, None, None] and report.best.combo == {"lr": 1e-3}
    assert "listed unranked" in to_markdown(report)
    nothing = rank([results[0], results[2]], ("lr",), (), 3, 128)
    assert nothing.best is None and "each env ran at most 128 steps" in nothing.no_best
    table = to_markdown(nothing)
    assert "**No best combination: no agent finished an episode" in table
    assert "Best:" not in table and "| - | 0.0001 | - | no finished episode |" in table
    data = to_json(nothing, "runs/s")
    assert data["best"] is None and [r["rank"] for r in data["results"]] == [None, None]
    assert data["results"][0]["final_returns"] == [None, None, None]
    fig = sweep_figure(nothing)
    try:
        texts = [t.get_text() for ax in fig.axes for t in ax.texts]
        assert "no finished episode" in texts  # said, rather than an empty panel
    finally:
        pyplot().close(fig)


def _seeds(finals, **combo):
    from jaxppo.analysis.stats import iqm_interval

    iqm, low, high = iqm_interval(finals)
    return Result("all", {}, combo, iqm, low, high, tuple(finals), tuple(range(len(finals))), 1.0)


def test_a_sweep_ranks_by_the_iqm_the_worst_seed_or_the_mean():
    """A: high IQM with one collapsed seed; B: lower IQM, every seed near it; C: one seed that
    finished no episode. Each ranking orders them its own way, and every table shows each
    combination's worst seed and how many seeds reached the solved line."""
    a = _seeds([500.0, 500.0, 500.0, 9.0], lr=1e-3)
    b = _seeds([480.0, 490.0, 485.0, 482.0], lr=3e-4)
    c = _seeds([495.0, 495.0, math.nan, 495.0], lr=1e-4)
    line = Threshold(475.0, "gymnasium's reward threshold (475)")
    order = {by: [r.combo["lr"] for r in rank([a, b, c], ("lr",), (), 4, 500, by, line).results]
             for by in ("iqm", "worst", "mean")}  # fmt: skip
    assert order == {"iqm": [1e-3, 1e-4, 3e-4], "worst": [3e-4, 1e-3, 1e-4],
                     "mean": [1e-4, 3e-4, 1e-3]}  # fmt: skip
    report = rank([a, b, c], ("lr",), (), 4, 500, "worst", line)
    assert report.best.combo == {"lr": 3e-4} and report.ranks() == [1, 2, 3]
    table = to_markdown(report)
    assert "Ranked by the worst seed (`--rank worst`)" in table
    assert "Solved line: gymnasium's reward threshold (475)." in table
    header = (
        "| rank | lr | final return IQM | 95% bootstrap CI | worst seed | mean | seeds >= 475 |"
    )
    assert header in table
    assert "| 480.0 | 484.2 | 4 | 4 |" in table  # b: worst, mean, reached, seeds
    assert "| 9.0 | 377.2 | 3 | 4 |" in table and "| no finished episode | 495.0 | 3 | 4 |" in table
    rows = to_csv(report).splitlines()
    assert rows[0].endswith(",worst,mean,reached_threshold,seeds,wall_s")
    assert rows[1].split(",")[6:9] == ["480.0", "484.25", "4"]
    data = to_json(report, "runs/s")
    assert data["rank"] == "worst" and data["threshold"]["value"] == 475.0
    assert [r["worst"] for r in data["results"]] == [480.0, 9.0, None]
    assert [r["reached_threshold"] for r in data["results"]] == [4, 3, 3]
    # An env without a solved line: no such column, and the JSON says null.
    plain = rank([a, b], ("lr",), (), 4, 500)
    assert "seeds >=" not in to_markdown(plain) and plain.rank_by == "iqm"
    assert to_json(plain, "runs/s")["results"][0]["reached_threshold"] is None
    fig = sweep_figure(report)
    try:  # the worst seeds as hollow triangles, and the solved line, in the panel
        ax = fig.axes[0]
        worst = [line for line in ax.get_lines() if line.get_marker() == "v"]
        assert sorted(float(line.get_ydata()[0]) for line in worst) == [9.0, 480.0]
        assert [line.get_ydata()[0] for line in ax.get_lines() if line.get_linestyle() == "--"] == [
            475.0
        ]
        legend_texts = [t.get_text() for ax in fig.axes if ax.get_legend()
                        for t in ax.get_legend().get_texts()]  # fmt: skip
        assert "gymnasium's reward threshold (475)" in legend_texts
    finally:
        pyplot().close(fig)


def test_learning_curves_of_many_combinations_stay_apart():
    steps = np.arange(1, 21) * 100.0
    curves = {f"lr={k}e-4": np.full((2, 20), -100.0 * k) for k in range(1, 13)}
    fig = learning_curve_figure(steps, curves, "Pendulum-v1: sweep of lr, 12 combinations")
    try:
        (ax,) = fig.axes
        lines = [line for line in ax.get_lines() if line.get_label() in curves]
        assert len(lines) == 12
        colors = {matplotlib.colors.to_hex(line.get_color()) for line in lines}
        assert len(colors) == 12  # the default cycle repeats after ten
        renderer = _drawn(fig)
        legend = ax.get_legend()
        assert legend.get_window_extent(renderer).x0 >= ax.get_window_extent(renderer).x1
        assert ax.get_title() == "Pendulum-v1: sweep of lr, 12 combinations"
    finally:
        pyplot().close(fig)


def test_a_sweep_runs_curve_title_names_what_was_swept():
    preset = PRESETS["fast"]
    combos = ((("ent_coef", 0.0), ("lr", 1e-4)), (("ent_coef", 0.01), ("lr", 1e-4)))
    spec = RunSpec(preset.config, preset.hparams, seed=0, num_seeds=4, sweep=combos)
    title = curve_title(spec)
    assert "sweep of ent_coef x lr" in title and "2 combinations" in title and "seeds 0-3" in title
    plain = RunSpec(preset.config, preset.hparams)
    assert curve_title(plain) == f"{preset.config.env} (seed 0)"


def _line_colors(fig) -> dict:
    ax = fig.axes[0]
    return {
        line.get_label(): matplotlib.colors.to_hex(line.get_color())
        for line in ax.get_lines()
        if not line.get_label().startswith("_")
    }


def test_a_combination_has_the_same_colour_in_sweep_png_and_curves_png(finished_sweep):
    """A finished 2 x 2 sweep of 2 seeds: each combination's colour in sweep.png's legend is
    its line's in curves.png, whose curves come best first."""
    from jaxppo.store.sweep_folder import SweepFolder
    from jaxppo.training import sweep_run

    folder = SweepFolder(finished_sweep[0])
    plan = folder.read_plan()
    report = sweep_run.read_report(folder, plan)
    fig = sweep_figure(report)
    (legend,) = [ax.get_legend() for ax in fig.axes if ax.get_legend()]
    in_sweep = {
        text.get_text(): matplotlib.colors.to_hex(handle.get_color())
        for text, handle in zip(legend.get_texts(), legend.legend_handles, strict=True)
    }
    pyplot().close(fig)
    fig = sweep_run._curves_figure(folder, plan, report, "title")
    labels = [r.label() for r in report.results]
    in_curves = {  # the combinations' lines (the solved line aside), by combination
        name.split(" (mean of")[0]: color
        for name, color in _line_colors(fig).items()
        if name.split(" (mean of")[0] in labels
    }
    pyplot().close(fig)
    assert list(in_curves) == labels  # best first
    assert in_sweep.pop(report.threshold.label) == "#808080"  # Pendulum's solved line
    assert len(in_sweep) == 4 and len(set(in_sweep.values())) == 4
    assert in_curves == in_sweep


def test_past_four_curves_there_are_lines_and_no_seed_bands():
    """Six combinations' bands hid one another: past four curves, lines only, and the legend
    says the bands were left out."""
    from jaxppo.analysis.compare import BANDED_CURVES, Curve, curves_figure

    x = np.arange(1.0, 11.0)

    def curve(k):
        return Curve(f"c{k}", "Pendulum-v1", (0, 1), x, -x * k, -x * k - 5, -x * k + 5)

    for n in (BANDED_CURVES, BANDED_CURVES + 2):
        fig = curves_figure([curve(k) for k in range(n)])
        ax = fig.axes[0]
        labels = [t.get_text() for t in ax.get_legend().get_texts()]
        if n <= BANDED_CURVES:
            assert len(ax.collections) == n and not any("no seed bands" in t for t in labels)
        else:
            assert not ax.collections and any("no seed bands" in t for t in labels)
        pyplot().close(fig)
