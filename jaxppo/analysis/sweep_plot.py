"""sweep.png: a sweep's final returns against each swept field, one panel per field.

Every combination has its own colour (the one curves.png gives it) and marker in every panel
(named in one legend beside the panels), so the points of a grid that share a value, say
`lr=1e-3` with two entropy coefficients, are told apart; they are also set a little apart
sideways. Traced hyperparameters are numeric axes (log-scaled when they span a decade);
static fields (`num_envs`, `hidden_sizes`) are categories, one tick per group. Each point is
a combination's IQM with its interval; a small hollow triangle below it marks its worst seed,
and a dashed line the env's solved line, when it has one.
"""

from __future__ import annotations

import math

import numpy as np

from jaxppo.analysis.plotting import MARKERS, distinct_colors, legend_outside, pyplot
from jaxppo.analysis.sweep_report import Report, value_text

DODGE = 0.025  # sideways spread of points sharing a value, as a fraction of the axis
GRID_TICKS = 12  # up to this many distinct values get a tick each; more get decades


def sweep_figure(report: Report, title: str = "jaxppo sweep"):
    """The open figure (one panel per swept field, then the legend's own column)."""
    plt = pyplot()
    panels = [*report.static, *report.traced]
    shown = [r for r in report.results if r.ranked]
    fig, axes = plt.subplots(
        1,
        len(panels) + 1,
        figsize=(3.8 * len(panels) + 3.4, 3.8),
        dpi=110,
        squeeze=False,
        gridspec_kw={"width_ratios": [1.0] * len(panels) + [0.8]},
    )
    colors = combination_colors(report)
    styles = [(colors[r.label()], m) for r, m in zip(shown, _markers(len(shown)), strict=True)]
    for ax, name in zip(axes[0], panels, strict=False):
        if name in report.static:
            _static_panel(ax, name, shown, styles)
        else:
            _traced_panel(ax, name, shown, styles)
        ax.set_xlabel(name)
        ax.set_ylabel("final return (IQM, 95% bootstrap CI;\n\u25bd worst seed)")
        ax.grid(alpha=0.3)
        if report.threshold is not None and shown:
            ax.axhline(report.threshold.value, color="grey", ls="--", lw=1)
        if not shown:
            ax.text(0.5, 0.5, "no finished episode", ha="center", va="center",
                    transform=ax.transAxes)  # fmt: skip
    legend_ax = axes[0][-1]
    legend_ax.axis("off")
    handles = [
        legend_ax.plot([], [], ls="", marker=marker, color=color)[0] for color, marker in styles
    ]
    labels = [r.label() for r in shown]
    if handles and report.threshold is not None:
        handles.append(legend_ax.plot([], [], color="grey", ls="--", lw=1)[0])
        labels.append(report.threshold.label)
    if handles:
        legend = legend_outside(legend_ax, handles, labels)
        legend.set_bbox_to_anchor((0.0, 1.0))
    fig.suptitle(title)
    _thin_tick_labels(fig)
    return fig


def combination_colors(report: Report) -> dict:
    """Each combination's colour by its label, from its place in the report (ranked best
    first, then the unranked): sweep.png and curves.png draw a combination in the same one."""
    labels = [r.label() for r in report.results]
    return dict(zip(labels, distinct_colors(len(labels)), strict=True))


def _order(value) -> tuple:
    return (len(value), value) if isinstance(value, tuple) else (0, value)


def _markers(n: int) -> list[str]:
    return [MARKERS[i % len(MARKERS)] for i in range(n)]


def _draw(ax, xs, results, styles) -> None:
    for x, r, (color, marker) in zip(xs, results, styles, strict=True):
        err = [[r.iqm - r.low], [r.high - r.iqm]]
        ax.errorbar([x], [r.iqm], yerr=err, fmt=marker, color=color, capsize=3, ms=5)
        if math.isfinite(r.worst):  # -inf: a seed finished no episode (said in the table)
            ax.plot([x], [r.worst], ls="", marker="v", mfc="none", color=color, ms=4)


def _offsets(values: list) -> np.ndarray:
    """Each point's place among those sharing its value: 0 alone, else spread about 0."""
    out = np.zeros(len(values))
    for value in set(values):
        same = [i for i, v in enumerate(values) if v == value]
        for k, i in enumerate(same):
            out[i] = k - (len(same) - 1) / 2
    return out


def _static_panel(ax, name, results, styles) -> None:
    """One category per group value, in increasing order (64 before 64,64 before 128)."""
    values = [value_text(r.static[name]) for r in results]
    order = sorted({r.static[name]: None for r in results}, key=_order)
    categories = [value_text(v) for v in order]
    span = max(len(categories) - 1, 1)
    offsets = _offsets(values)
    xs = [categories.index(v) + DODGE * span * o for v, o in zip(values, offsets, strict=True)]
    _draw(ax, xs, results, styles)
    ax.set_xticks(range(len(categories)), categories)
    ax.set_xlim(-0.5, len(categories) - 0.5)


def _traced_panel(ax, name, results, styles) -> None:
    """Numeric; log-scaled (ticks at the values, or at decades for many) past a decade."""
    values = [r.combo[name] for r in results]
    if not values:
        return
    low, high = min(values), max(values)
    log = low > 0 and high / low >= 10
    offsets = _offsets(values)
    if log:
        decades = math.log10(high / low)
        xs = [v * 10 ** (DODGE * decades * o) for v, o in zip(values, offsets, strict=True)]
    else:
        xs = [v + DODGE * ((high - low) or 1.0) * o for v, o in zip(values, offsets, strict=True)]
    _draw(ax, xs, results, styles)
    if log:
        from matplotlib.ticker import LogLocator, NullFormatter, NullLocator

        ax.set_xscale("log")
        distinct = sorted(set(values))
        if len(distinct) <= GRID_TICKS:  # a grid: a tick at each value, nothing between
            ax.set_xticks(distinct, [f"{v:g}" for v in distinct])
            ax.xaxis.set_minor_locator(NullLocator())
        else:  # a random search: labelled decades, unlabelled minor ticks
            ax.xaxis.set_major_locator(LogLocator(base=10))
            ax.xaxis.set_minor_formatter(NullFormatter())


def _thin_tick_labels(fig) -> None:
    """Blanks each x tick label that would overlap the last one kept, left to right (grid
    values such as 1e-4, 2e-4, 3e-4 sit close on a log axis); the ticks themselves stay."""
    from matplotlib.ticker import FixedLocator

    fig.tight_layout()  # the labels' final places
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    for ax in fig.axes:
        if not isinstance(ax.xaxis.get_major_locator(), FixedLocator):
            continue  # decades (a random search's axis) never crowd
        ticks, labels = ax.get_xticks(), ax.get_xticklabels()
        texts, kept = [t.get_text() for t in labels], None
        for i in np.argsort(ticks):
            box = labels[i].get_window_extent(renderer)
            if kept is not None and box.x0 < kept.x1 + 2:  # 2 pixels apart at least
                texts[i] = ""
            else:
                kept = box
        ax.set_xticks(ticks, texts)  # a label's text set in place is redrawn from the ticks
