"""Learning-curve plots (matplotlib, imported lazily: it costs a second of start-up)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np


def plot_learning_curve(
    env_steps: Sequence[float], returns: Sequence[float], path: str | Path, title: str = ""
) -> Path:
    """Saves a PNG of mean episode return against environment steps (NaN points skipped)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = np.asarray(env_steps, float)
    rets = np.asarray(returns, float)
    keep = np.isfinite(rets)
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    ax.plot(steps[keep], rets[keep], lw=1.5, color="tab:blue", label="mean episode return")
    ax.axhline(-200, color="grey", ls="--", lw=1, label="solved (-200)")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("episode return")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path
