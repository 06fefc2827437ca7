"""Runs compared: `jaxppo plot RUN [RUN ...]` draws their episode returns in one figure.

Each run's curve is the mean over its seeds (each seed's last finished episode carried to
the updates that ended none), with a 95% bootstrap band across seeds for a multi-seed run
(`plotting.seed_band`), against environment steps (per agent) or wall time; a
sweep's run has one curve per combination, named by its overrides (`run lr=0.001`). The
numbers behind the figure go next to it as CSV (`run, x, mean, low, high`, one row per run
and update whose mean is finite).

Wall time: metrics.csv records `wall_s` once per compiled chunk (every row of a chunk holds
the time it ended, compile time included in the first), so against time the updates of a
chunk are placed back from its end at the run's steady pace rather than stacked at its end
(`_spread_within_chunks`).
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from jaxppo import envs
from jaxppo.analysis.plotting import (
    BAND_LABEL,
    LINESTYLES,
    RETURN_LABEL,
    STEPS_LABEL,
    distinct_colors,
    draw_solved,
    format_step_axis,
    legend_outside,
    pyplot,
    save_figure,
    seed_band,
)
from jaxppo.errors import RunFolderError
from jaxppo.store import checkpoint
from jaxppo.store.run_folder import RunFolder
from jaxppo.store.shards import read_shard_rows
from jaxppo.store.spec import combo_text
from jaxppo.store.sweep_folder import SweepFolder

X_AXES = ("steps", "time")
X_LABELS = {"steps": STEPS_LABEL, "time": "wall time since the run started (s)"}
IMAGE_SUFFIXES = (".png", ".svg", ".pdf")
CSV_COLUMNS = ("run", "x", "mean", "low", "high")


class Curve(NamedTuple):
    name: str  # the run's name (and a sweep's combination) in the legend and the CSV
    env: str
    seeds: tuple[int, ...]
    x: np.ndarray  # [U]
    mean: np.ndarray  # [U]
    low: np.ndarray  # [U]
    high: np.ndarray  # [U]


def expand_sweeps(paths: Sequence[str | Path]) -> list[Path]:
    """`paths` with each sweep folder replaced by its groups' run folders (those a training
    has started), in the sweep's order; a run folder stays as it is."""
    out: list[Path] = []
    for path in map(Path, paths):
        sweep = SweepFolder(path)
        if not sweep.plan_path.is_file():
            out.append(path)
            continue
        runs = [sweep.run_folder(g.label).path for g in sweep.read_plan().groups]
        started = [run for run in runs if RunFolder(run).holds_run()]
        if not started:
            raise RunFolderError(f"sweep folder {str(path)!r} has no run yet")
        out.extend(started)
    return out


def run_names(paths: Sequence[str | Path]) -> list[str]:
    """The folders' names, lengthened by parent folders where two would be the same
    (`a/run`, `b/run`), and numbered where the same folder is given twice."""
    parts = [Path(p).resolve().parts for p in paths]
    names = []
    for i, mine in enumerate(parts):
        depth = 1
        while depth < len(mine) and any(
            j != i and other != mine and other[-depth:] == mine[-depth:]
            for j, other in enumerate(parts)
        ):
            depth += 1
        names.append(str(Path(*mine)) if depth == len(mine) else "/".join(mine[-depth:]))
    seen: dict[str, int] = {}
    for i, name in enumerate(names):
        seen[name] = seen.get(name, 0) + 1
        if seen[name] > 1:
            names[i] = f"{name} ({seen[name]})"
    return names


def _spread_within_chunks(wall: np.ndarray) -> np.ndarray:
    """Per-update times from per-update chunk-end times (`wall`, non-decreasing).

    A chunk's updates are placed back from its end at the run's steady pace: the median over
    chunks of seconds per update, or the chunk's own pace where that is faster. So a chunk
    that includes compiling (the first of each training call) keeps its updates near its
    end, and the compile shows as the time before the curve starts.
    """
    ends, sizes = [], []
    for t in wall:
        if ends and t == ends[-1]:
            sizes[-1] += 1
        else:
            ends.append(float(t))
            sizes.append(1)
    starts = [0.0, *ends[:-1]]
    paces = [(end - start) / n for start, end, n in zip(starts, ends, sizes, strict=True)]
    steady = float(np.median(paces))
    out = []
    for end, n, pace in zip(ends, sizes, paces, strict=True):
        step = min(pace, steady)
        out.extend(end - (n - k) * step for k in range(1, n + 1))
    return np.asarray(out)


def load_run_curves(path: str | Path, name: str, x_axis: str = "steps") -> list[Curve]:
    """One run folder's curves: one per sweep combination (a plain run has one), each over
    its seeds. One-line `RunFolderError` for a folder that holds no run."""
    folder = RunFolder(path)
    spec = folder.read_spec()
    if folder.checkpoint_path.exists():  # a config.json edited since: eval and resume refuse it
        checkpoint.load(folder.checkpoint_path, checkpoint.state_template(spec), spec.to_json())
    rows, _ = folder.read_metrics()
    if not rows and spec.processes > 1:  # still training or interrupted: its shards' rows
        rows = read_shard_rows(folder, spec)
    members = set(spec.members)
    rows = [r for r in rows if (r["combo"], r["seed"]) in members]
    if not rows and folder.checkpoint_path.exists():  # it trained: its metrics went missing
        state = "is missing" if not folder.metrics_path.exists() else "holds no rows"
        raise RunFolderError(
            f"{str(folder.path)!r} has a checkpoint but its metrics.csv {state}: no curve to draw"
        )
    if not rows:
        raise RunFolderError(f"{str(folder.path)!r} has no metrics yet (no update has finished)")
    updates = sorted({r["update"] for r in rows})
    column = {u: i for i, u in enumerate(updates)}
    seeds = spec.seeds
    returns = np.full((len(spec.combos), len(seeds), len(updates)), np.nan)
    steps = np.full(len(updates), np.nan)
    wall = np.full(len(updates), np.nan)
    for row in rows:
        i = column[row["update"]]
        returns[row["combo"], seeds.index(row["seed"]), i] = row["episode_return"]
        steps[i] = row["env_steps"]
        # The time by which every agent had done the update (they share one clock; the
        # shards of a multi-process run finish theirs at slightly different times).
        wall[i] = np.fmax(wall[i], row["wall_s"])
    x = steps if x_axis == "steps" else _spread_within_chunks(wall)
    curves = []
    for c, combo in enumerate(spec.combos):
        label = name if len(spec.combos) == 1 else f"{name} {combo_text(combo)}".rstrip()
        curves.append(Curve(label, spec.config.env, seeds, x, *seed_band(returns[c])))
    return curves


def load_curves(paths: Sequence[str | Path], x_axis: str = "steps") -> list[Curve]:
    if x_axis not in X_AXES:
        raise ValueError(f"x_axis must be one of {X_AXES}, got {x_axis!r}")
    return [
        curve
        for path, name in zip(paths, run_names(paths), strict=True)
        for curve in load_run_curves(path, name, x_axis)
    ]


def csv_path(out: str | Path) -> Path:
    return Path(out).with_suffix(".csv")


def check_out(out: str | Path) -> Path:
    out = Path(out)
    if out.suffix.lower() not in IMAGE_SUFFIXES:
        raise RunFolderError(
            f"--out must name a {', '.join(IMAGE_SUFFIXES)} file (the CSV goes next to it), "
            f"got {str(out)!r}"
        )
    if not out.parent.is_dir():
        raise RunFolderError(f"cannot write {str(out)!r}: no folder {str(out.parent)!r}")
    for path in (out, csv_path(out)):
        # Where the file really is (a link to a folder's file would write over it).
        for where in dict.fromkeys((path, path.resolve())):
            for folder in (RunFolder(where.parent), SweepFolder(where.parent)):
                if folder.owns(where):
                    raise RunFolderError(
                        f"{str(path)!r} is a file of the {folder.kind} "
                        f"{str(where.parent)!r}; write the plot under another name"
                    )
    return out


def write_csv(curves: Sequence[Curve], path: str | Path) -> Path:
    path = Path(path)
    with path.open("w", newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(CSV_COLUMNS)
        for c in curves:
            for x, *band in zip(c.x, c.mean, c.low, c.high, strict=True):
                if np.isfinite(band[0]):  # x exact up to 10^10 steps; returns to 6 digits
                    writer.writerow([c.name, f"{x:.10g}", *(f"{v:.6g}" for v in band)])
    return path


TITLE_NAMES_CHARS = 90  # run names beyond this many characters are counted, not listed


def plot_title(names: Sequence[str], env_ids: Sequence[str]) -> str:
    """`Pendulum-v1: run-a vs run-b`: the env(s) and the runs (`5 runs` when listing them
    would not fit one line; the legend names each)."""
    listed = " vs ".join(names)
    if len(names) > 3 or len(listed) > TITLE_NAMES_CHARS:
        listed = f"{len(names)} runs"
    return f"{', '.join(dict.fromkeys(env_ids))}: {listed}"


def plot_curves(
    curves: Sequence[Curve], out: str | Path, x_axis: str = "steps", title: str = ""
) -> Path:
    """Saves the figure: each run's mean return, a band across seeds for multi-seed runs."""
    return save_figure(curves_figure(curves, x_axis, title), out)


BANDED_CURVES = 4  # past this many curves their bands hide one another: lines only


def curves_figure(curves: Sequence[Curve], x_axis: str = "steps", title: str = "", colors=None):
    """Each curve's mean return in its own colour (`colors`, one per curve, or distinct
    ones) and, past ten, line style; a band across seeds for multi-seed ones when there are
    at most `BANDED_CURVES`; the legend outside the axes. Returns the open figure."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(9.0, 4.2), dpi=120)
    colors = distinct_colors(len(curves)) if colors is None else list(colors)
    banded = False
    bands = len(curves) <= BANDED_CURVES
    for k, c in enumerate(curves):
        color, style = colors[k], LINESTYLES[(k // 10) % len(LINESTYLES)]
        keep = np.isfinite(c.mean)
        label = c.name if len(c.seeds) == 1 else f"{c.name} (mean of {len(c.seeds)} seeds)"
        few = keep.sum() < 3  # a line of one point would not show: mark the points
        ax.plot(c.x[keep], c.mean[keep], lw=1.6, color=color, ls=style, label=label,
                marker="o" if few else None, ms=3)  # fmt: skip
        if len(c.seeds) > 1 and bands:
            band_label = None if banded else BAND_LABEL  # once: every band is the same kind
            banded = True
            ax.fill_between(
                c.x[keep],
                c.low[keep],
                c.high[keep],
                color=color,
                alpha=0.15,
                lw=0,
                label=band_label,
            )
    if not bands and any(len(c.seeds) > 1 for c in curves):
        ax.plot([], [], ls="", label=f"(no seed bands past {BANDED_CURVES} curves)")
    draw_solved(ax, _solved_line({c.env for c in curves}))
    ax.set_xlabel(X_LABELS[x_axis])
    if x_axis == "steps":
        format_step_axis(ax.xaxis)
    ax.set_ylabel(RETURN_LABEL, fontsize=8)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    legend_outside(ax, fontsize=8)
    return fig


def _solved_line(env_ids: set[str]) -> tuple[float, str] | None:
    """The env's "solved" line when every run trained the same env (and it can be built)."""
    if len(env_ids) != 1:
        return None
    try:
        return envs.make(next(iter(env_ids))).solved_return
    except ValueError:  # e.g. a brax env without the brax extra: no line rather than no plot
        return None


def compare(
    paths: Sequence[str | Path], out: str | Path, x_axis: str = "steps"
) -> tuple[Path, Path]:
    """Writes the figure `out` and `out` with suffix .csv; returns both paths. Every run is
    read (and refused, in one line) before anything is written."""
    out = check_out(out)
    paths = expand_sweeps(paths)
    curves = load_curves(paths, x_axis)
    title = plot_title(run_names(paths), [c.env for c in curves])
    plot_curves(curves, out, x_axis, title)
    return out, write_csv(curves, csv_path(out))
