"""Learning-curve plots (matplotlib, imported lazily: it costs a second of start-up)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from jaxppo.analysis.stats import mean_band

BAND_LABEL = "95% bootstrap CI of the mean"
# One name for the x axis of every learning curve (curve.png, `jaxppo plot`, a sweep's
# curves.png): each agent (a seed, or a sweep combination's seed) counts its own env steps.
STEPS_LABEL = "environment steps (per agent)"
SEED_LINES_LABEL = "each seed"


def step_tick(value: float, _position=None) -> str:
    """A step count as a tick label: `0`, `500`, `250k`, `1.5M`, `2B` (matplotlib's default
    prints 1e6 as `1.0` with a `1e6` offset above the axis)."""
    for scale, suffix in ((1e9, "B"), (1e6, "M"), (1e3, "k")):
        if abs(value) >= scale:
            return f"{value / scale:.4g}{suffix}"
    return f"{value:.4g}"


def format_step_axis(axis) -> None:
    """Step tick labels (`step_tick`) on `axis` (`ax.xaxis`)."""
    from matplotlib.ticker import FuncFormatter

    axis.set_major_formatter(FuncFormatter(step_tick))


def pyplot():
    """matplotlib's pyplot on the file-only Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: str | Path) -> Path:
    """Lays out, writes and closes a figure (one place, so no figure is left open)."""
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    pyplot().close(fig)
    return path


def figure_png(fig) -> bytes:
    """A laid-out figure as PNG bytes, then closed (for files written atomically)."""
    import io

    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    pyplot().close(fig)
    return buffer.getvalue()


MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
LINESTYLES = ("-", "--", "-.", ":")


def distinct_colors(n: int) -> list:
    """`n` colours no two alike: the default cycle's ten, tab20's twenty, else a sample of
    a continuous map (the default cycle repeats after ten, so an eleventh curve would share
    the first one's colour)."""
    from matplotlib import colormaps

    if n <= 10:
        return list(pyplot().rcParams["axes.prop_cycle"].by_key()["color"])[:n]
    if n <= 20:
        return [colormaps["tab20"](i) for i in range(n)]
    return [colormaps["turbo"](x) for x in np.linspace(0.05, 0.95, n)]


def legend_outside(ax, handles=None, labels=None, fontsize: float = 7):
    """A legend to the right of `ax`, outside it (a legend inside hides curves); more than
    25 entries go in several columns."""
    if handles is None:
        handles, labels = ax.get_legend_handles_labels()
    columns = max(1, -(-len(handles) // 25))
    return ax.legend(
        handles,
        labels,
        loc="upper left",
        bbox_to_anchor=(1.02, 1.0),
        borderaxespad=0.0,
        fontsize=fontsize,
        ncol=columns,
    )


def draw_solved(ax, solved: tuple[float, str] | None) -> None:
    """The env's "solved" line (`Environment.solved_return`: `(return, label)`), if it has one."""
    if solved is not None:
        ax.axhline(solved[0], color="grey", ls="--", lw=1, label=solved[1])


# What a training curve's point is: an update records a return only where an episode ended in
# it, so each seed's last finished episode is carried to the updates that ended none. Every
# point then averages every seed that has finished an episode (not just the seeds whose
# episodes happened to end in that update, which made a curve swing between them).
RETURN_LABEL = "episode return (training; each seed's last finished episode)"


def carried_forward(returns: np.ndarray) -> np.ndarray:
    """`returns [S, U]` with each NaN replaced by the last finite value before it in its row
    (NaN before a row's first)."""
    returns = np.atleast_2d(np.asarray(returns, float))
    index = np.where(np.isfinite(returns), np.arange(returns.shape[1]), -1)
    last = np.maximum.accumulate(index, axis=1)
    filled = np.take_along_axis(returns, np.maximum(last, 0), axis=1)
    return np.where(last >= 0, filled, np.nan)


def seed_band(returns: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and a 95% percentile-bootstrap band of it across seeds of `returns [S, U]`, each
    seed's last finished episode carried forward (`carried_forward`; `stats.mean_band`). For
    one seed the band is the curve."""
    return mean_band(carried_forward(returns))


def plot_learning_curve(
    env_steps: Sequence[float],
    curves: dict[str, np.ndarray],
    path: str | Path,
    title: str = "",
    solved: tuple[float, str] | None = None,
) -> Path:
    """Saves `learning_curve_figure(...)` as a PNG at `path`."""
    return save_figure(learning_curve_figure(env_steps, curves, title, solved), path)


def learning_curve_figure(
    env_steps: Sequence[float],
    curves: dict[str, np.ndarray],
    title: str = "",
    solved: tuple[float, str] | None = None,
):
    """Episode return against env steps, one curve per entry of `curves` (label -> returns
    `[S, U]`): with several seeds, their mean, a 95% bootstrap band and (for one curve) a
    thin line per seed. Every curve has its own colour (and, past ten, its own line style);
    with several curves the legend sits outside the axes. `solved` is the env's
    `solved_return`, `(return, label)`, a line. Returns the open figure."""
    plt = pyplot()
    steps = np.asarray(env_steps, float)
    many = len(curves) > 1
    fig, ax = plt.subplots(figsize=(9.0 if many else 6.4, 4.0), dpi=120)
    colors = distinct_colors(len(curves))
    banded = False
    for i, (label, returns) in enumerate(curves.items()):
        rets = np.atleast_2d(np.asarray(returns, float))
        if not rets.size:
            continue
        color, style = colors[i], LINESTYLES[(i // 10) % len(LINESTYLES)]
        if rets.shape[0] > 1 and not many:
            for k, row in enumerate(carried_forward(rets)):
                keep = np.isfinite(row)
                ax.plot(
                    steps[keep],
                    row[keep],
                    lw=0.6,
                    alpha=0.35,
                    color=color,
                    label=SEED_LINES_LABEL if k == 0 else None,
                )
        mean, low, high = seed_band(rets)
        keep = np.isfinite(mean)
        ax.plot(steps[keep], mean[keep], lw=1.8, color=color, ls=style, label=label)
        if rets.shape[0] > 1:
            band_label = None if banded else BAND_LABEL  # once: every band is the same kind
            banded = True
            ax.fill_between(
                steps[keep], low[keep], high[keep], alpha=0.15, color=color, label=band_label
            )
    draw_solved(ax, solved)
    ax.set_xlabel(STEPS_LABEL)
    format_step_axis(ax.xaxis)
    ax.set_ylabel(RETURN_LABEL, fontsize=8)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    if many:
        legend_outside(ax)
    else:
        ax.legend(loc="lower right", fontsize=7)
    return fig
