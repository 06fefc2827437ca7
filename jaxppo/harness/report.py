"""Markdown tables and PNG plots of benchmark results."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path


def fmt(value, digits: int = 1) -> str:
    if value is None:
        return "—"
    if isinstance(value, float):
        if abs(value) >= 1000:
            return f"{value:,.0f}"
        if abs(value) < 10:
            return f"{value:.2f}"
        return f"{value:.{digits}f}"
    return str(value)


def table(rows: Sequence[dict], columns: Sequence[tuple[str, str]]) -> str:
    """A Markdown table of `rows` with (key, header) `columns`."""
    lines = [
        "| " + " | ".join(h for _, h in columns) + " |",
        "| " + " | ".join("---" for _ in columns) + " |",
    ]
    for row in rows:
        lines.append("| " + " | ".join(fmt(row.get(k)) for k, _ in columns) + " |")
    return "\n".join(lines)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def bar_chart(
    labels: Sequence[str],
    values: Sequence[float],
    path: Path,
    title: str,
    ylabel: str,
    log: bool = True,
) -> Path:
    """Bars of `values`, on a log axis, or (`log` False) a linear one from zero: for values
    of one order, where a log axis would magnify their differences."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.2), dpi=120)
    colors = ["tab:blue" if label.startswith("jaxppo") else "tab:gray" for label in labels]
    bars = ax.bar(range(len(values)), values, color=colors)
    ax.set_xticks(range(len(values)), labels, rotation=25, ha="right", fontsize=8)
    if log:
        ax.set_yscale("log")
    else:
        ax.set_ylim(bottom=0)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    for bar, value in zip(bars, values, strict=True):
        ax.text(
            bar.get_x() + bar.get_width() / 2,
            value,
            f"{value:,.0f}",
            ha="center",
            va="bottom",
            fontsize=7,
        )
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def line_chart(
    series: dict[str, tuple[Sequence[float], Sequence[float]]],
    path: Path,
    title: str,
    xlabel: str,
    ylabel: str,
    logx: bool = True,
) -> Path:
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    for name, (xs, ys) in series.items():
        ax.plot(xs, ys, marker="o", label=name)
    if logx:
        ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def write_result_files(
    folder: Path,
    name: str,
    lines: Sequence[str],
    payload: dict,
    bars: tuple,
    title: str,
    ylabel: str = "seconds (log)",
    log: bool = True,
) -> None:
    """A benchmark script's outputs: `NAME.md` (`lines`), `NAME.json` (`payload`) and
    `NAME.png`, a bar chart of `bars` = `(labels, values)` (`bar_chart`'s `log`)."""
    import json

    folder.mkdir(exist_ok=True)
    (folder / f"{name}.md").write_text("\n".join(lines))
    (folder / f"{name}.json").write_text(json.dumps(payload, indent=1) + "\n")
    bar_chart(*bars, folder / f"{name}.png", title, ylabel, log)
