"""Learning-curve plots (matplotlib, imported lazily: it costs a second of start-up)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from jaxppo.analysis.stats import mean_band

BAND_LABEL = "95% bootstrap CI of the mean"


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


def draw_solved(ax, solved: tuple[float, str] | None) -> None:
    """The env's "solved" line (`Environment.solved_return`: `(return, label)`), if it has one."""
    if solved is not None:
        ax.axhline(solved[0], color="grey", ls="--", lw=1, label=solved[1])


def seed_band(returns: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and a 95% percentile-bootstrap band of it across seeds of `returns [S, U]` (NaNs
    ignored per update; `stats.mean_band`). For one seed the band is the curve."""
    return mean_band(returns)


def plot_learning_curve(
    env_steps: Sequence[float],
    curves: dict[str, np.ndarray],
    path: str | Path,
    title: str = "",
    solved: tuple[float, str] | None = None,
) -> Path:
    """Saves a PNG of episode return against env steps, one curve per entry of `curves`
    (label -> returns `[S, U]`): with several seeds, their mean, a 95% bootstrap band and a
    thin line per seed. `solved` is the env's `solved_return`, `(return, label)`, a line."""
    plt = pyplot()
    steps = np.asarray(env_steps, float)
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    banded = False
    for i, (label, returns) in enumerate(curves.items()):
        rets = np.atleast_2d(np.asarray(returns, float))
        if not rets.size:
            continue
        color = colors[i % len(colors)]
        if rets.shape[0] > 1 and len(curves) == 1:
            for k, row in enumerate(rets):
                keep = np.isfinite(row)
                ax.plot(
                    steps[keep],
                    row[keep],
                    lw=0.6,
                    alpha=0.35,
                    color=color,
                    label="per seed" if k == 0 else None,
                )
        mean, low, high = seed_band(rets)
        keep = np.isfinite(mean)
        ax.plot(steps[keep], mean[keep], lw=1.8, color=color, label=label)
        if rets.shape[0] > 1:
            band_label = None if banded else BAND_LABEL  # once: every band is the same kind
            banded = True
            ax.fill_between(
                steps[keep], low[keep], high[keep], alpha=0.2, color=color, label=band_label
            )
    draw_solved(ax, solved)
    ax.set_xlabel("environment steps (per agent)")
    ax.set_ylabel("episode return (training)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=7)
    return save_figure(fig, path)
