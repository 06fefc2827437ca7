"""A sweep's ranked results and the tables made of them: sweep.md, sweep.csv, the JSON of
`jaxppo sweep --json` (also results.json) and best.toml.

Ranking (`jaxppo sweep --rank`, recorded in the sweep's plan): by the final return's
interquartile mean over seeds (`iqm`, the default), by the worst seed (`worst`: what a user who
trains any seed can count on; a seed that finished no episode is the worst of all) or by the
mean (`mean`), best first. Every table also shows each combination's worst seed and, for an
env with a solved line, how many seeds reached it. A combination none of whose agents finished
an episode has no final return (NaN): it is listed after the ranked ones, without a rank, and
when no combination has one there is no best.
"""

from __future__ import annotations

import csv
import io
import math
from typing import Any, NamedTuple

from jaxppo.config import Config, HyperParams
from jaxppo.config_files import to_toml
from jaxppo.store.sweep_folder import RANKINGS

JSON_FORMAT = 1  # of the --json output and results.json
_RANKED_BY = {"iqm": "final return IQM", "worst": "worst seed", "mean": "mean final return"}


class Result(NamedTuple):
    """One combination's result (a combination: a group's static values and traced ones)."""

    group: str  # its run folder's name under `runs/` ("all" when nothing static is swept)
    static: dict[str, Any]  # swept config field -> the group's value (64 or (64, 64))
    combo: dict[str, float]  # swept hyperparameter -> value
    iqm: float  # interquartile mean over seeds of the final return (NaN: no episode ended)
    low: float  # its 95% percentile-bootstrap interval
    high: float
    finals: tuple[float, ...]  # per seed: mean training return over the last 10% of updates
    seeds: tuple[int, ...]
    wall_s: float  # its group's run, as its metrics.csv records it (compile included)

    @property
    def ranked(self) -> bool:
        return math.isfinite(self.iqm)

    @property
    def worst(self) -> float:
        """The worst seed's final return: -inf when a seed finished no episode, NaN when none
        did."""
        if not self.ranked:
            return math.nan
        return min(x if math.isfinite(x) else -math.inf for x in self.finals)

    @property
    def mean(self) -> float:
        """The mean final return over the seeds that finished an episode (NaN: none did)."""
        finite = [x for x in self.finals if math.isfinite(x)]
        return sum(finite) / len(finite) if finite else math.nan

    def score(self, by: str) -> float:
        """What `--rank by` orders on (higher is better)."""
        return {"iqm": self.iqm, "worst": self.worst, "mean": self.mean}[by]

    def reached(self, threshold: float) -> int:
        """How many seeds' final returns reached `threshold`."""
        return sum(math.isfinite(x) and x >= threshold for x in self.finals)

    def label(self) -> str:
        """`num_envs=16, lr=0.001`: every value that tells this combination apart."""
        parts = [f"{k}={value_text(v)}" for k, v in self.static.items()]
        return ", ".join([*parts, *(f"{k}={v:g}" for k, v in self.combo.items())])


class Threshold(NamedTuple):
    """The env's solved line (`Environment.solved_return`): its value and what it is."""

    value: float
    label: str  # e.g. "gymnasium's reward threshold (475)"


class Report(NamedTuple):
    """A sweep's results, best first, and what was swept."""

    results: tuple[Result, ...]  # ranked ones by `rank_by`, best first; then the unranked
    traced: tuple[str, ...]
    static: tuple[str, ...]
    num_seeds: int
    no_best: str | None  # why there is no best combination (None: `results[0]` is best)
    rank_by: str = RANKINGS[0]
    threshold: Threshold | None = None  # None: the env has no solved line

    @property
    def best(self) -> Result | None:
        return None if self.no_best else self.results[0]

    def ranks(self) -> list[int | None]:
        return [i + 1 if r.ranked else None for i, r in enumerate(self.results)]


def rank(
    results: list[Result],
    traced: tuple[str, ...],
    static: tuple[str, ...],
    num_seeds: int,
    steps_per_env: int,
    by: str = RANKINGS[0],
    threshold: Threshold | None = None,
) -> Report:
    """Orders `results` best first by `by` (one of `RANKINGS`; stable, so a rerun ranks ties
    alike); `steps_per_env` (the most env steps any group's env ran) explains a sweep with no
    finished episode."""
    if by not in RANKINGS:
        raise ValueError(f"rank must be one of {', '.join(RANKINGS)}, got {by!r}")
    ranked = sorted((r for r in results if r.ranked), key=lambda r: -r.score(by))
    unranked = [r for r in results if not r.ranked]
    no_best = None
    if not ranked:
        no_best = (
            f"no best combination: no agent finished an episode (each env ran at most "
            f"{steps_per_env:,} steps); train longer with --total-steps"
        )
    return Report(tuple(ranked + unranked), traced, static, num_seeds, no_best, by, threshold)


def size_text(combinations: int, seeds: int) -> str:
    """A sweep's size in words: "1 combination x 4 seeds"."""
    combos = "1 combination" if combinations == 1 else f"{combinations} combinations"
    return f"{combos} x " + ("1 seed" if seeds == 1 else f"{seeds} seeds")


def value_text(value: Any) -> str:
    """A value as its flag takes it: `64,64` for hidden sizes, `0.001` for a float."""
    if isinstance(value, tuple | list):
        return ",".join(str(v) for v in value)
    return f"{value:g}" if isinstance(value, float) else str(value)


def _number(x: float, digits: str = ".1f") -> str:
    return format(x, digits) if math.isfinite(x) else "-"


def to_csv(report: Report) -> str:
    """One row per combination: rank (empty when unranked), run folder, static and traced
    values, IQM, interval, worst seed, mean, seeds that reached the solved line (empty for an
    env without one), seeds and wall time."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(
        ["rank", "run", *report.static, *report.traced, "iqm", "ci95_low", "ci95_high", "worst",
         "mean", "reached_threshold", "seeds", "wall_s"]
    )  # fmt: skip
    for rank_, r in zip(report.ranks(), report.results, strict=True):
        writer.writerow(
            [
                "" if rank_ is None else rank_,
                f"runs/{r.group}",
                *(value_text(r.static[n]) for n in report.static),
                *(r.combo[n] for n in report.traced),
                r.iqm,
                r.low,
                r.high,
                r.worst,
                r.mean,
                "" if report.threshold is None else r.reached(report.threshold.value),
                len(r.finals),
                f"{r.wall_s:.1f}",
            ]
        )
    return buffer.getvalue()


def to_markdown(report: Report) -> str:
    """sweep.md: what was swept, the ranked table (one column per swept field) and the best."""
    num_seeds = report.num_seeds
    axes = [f"{', '.join(report.traced)} (one compile per group)"] if report.traced else []
    if report.static:
        axes.append(f"{', '.join(report.static)} (one run each, one after another)")
    lines = [
        "# jaxppo sweep",
        "",
        f"Swept {' x '.join(axes)}; {num_seeds} seed{'s' * (num_seeds != 1)} per combination.",
        "",
        "Final return: each seed's mean training return over its last 10% of updates; per "
        "combination the interquartile mean over seeds with a 95% percentile-bootstrap interval, "
        "the worst seed and the mean.",
        "",
        f"Ranked by the {_RANKED_BY[report.rank_by]} (`--rank {report.rank_by}`).",
        "",
    ]
    if report.threshold is not None:
        lines += [f"Solved line: {report.threshold.label}.", ""]
    if report.no_best:
        lines += [f"**{report.no_best[0].upper()}{report.no_best[1:]}.**", ""]
    else:
        lines += [f"Best: {report.best.label()} (its config: [best.toml](best.toml)).", ""]
        if not all(r.ranked for r in report.results):
            lines += ["Combinations whose agents finished no episode are listed unranked.", ""]
    reached = [] if report.threshold is None else [f"seeds >= {report.threshold.value:g}"]
    columns = ["rank", *report.static, *report.traced, "final return IQM",
               "95% bootstrap CI", "worst seed", "mean", *reached, "seeds",
               "wall s of its run"]  # fmt: skip
    lines += ["| " + " | ".join(columns) + " |", "|" + " --- |" * len(columns)]
    for rank_, r in zip(report.ranks(), report.results, strict=True):
        cells = [
            "-" if rank_ is None else str(rank_),
            *(value_text(r.static[n]) for n in report.static),
            *(f"{r.combo[n]:g}" for n in report.traced),
            _number(r.iqm),
            f"[{_number(r.low)}, {_number(r.high)}]" if r.ranked else "no finished episode",
            worst_text(r),
            _number(r.mean),
            *([] if report.threshold is None else [str(r.reached(report.threshold.value))]),
            str(len(r.finals)),
            f"{r.wall_s:.1f}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "![sweep](sweep.png)", "", "![learning curves](curves.png)", ""]
    return "\n".join(lines)


def worst_text(r: Result) -> str:
    """The worst seed's final return as the tables print it."""
    worst = r.worst
    return "no finished episode" if worst == -math.inf else _number(worst)


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def to_json(report: Report, sweep_dir: str) -> dict[str, Any]:
    """The schema of `jaxppo sweep --json` (README, "Sweeps"): NaN is written as null."""

    def one(rank_: int | None, r: Result) -> dict[str, Any]:
        return {
            "rank": rank_,
            "run_dir": f"{sweep_dir}/runs/{r.group}",
            "static": {k: list(v) if isinstance(v, tuple) else v for k, v in r.static.items()},
            "hparams": dict(r.combo),
            "final_return_iqm": _finite(r.iqm),
            "final_return_ci95": [r.low, r.high] if r.ranked else None,
            "final_returns": [_finite(x) for x in r.finals],
            "worst": _finite(r.worst),  # null: a seed (or every seed) finished no episode
            "mean": _finite(r.mean),
            "reached_threshold": None if threshold is None else r.reached(threshold.value),
            "seeds": list(r.seeds),
            "wall_s": r.wall_s,
        }

    threshold = report.threshold
    results = [one(k, r) for k, r in zip(report.ranks(), report.results, strict=True)]
    return {
        "format": JSON_FORMAT,
        "sweep_dir": sweep_dir,
        "traced": list(report.traced),
        "static": list(report.static),
        "num_seeds": report.num_seeds,
        "rank": report.rank_by,
        "threshold": None
        if threshold is None
        else {"value": threshold.value, "label": threshold.label},  # fmt: skip
        "best": None if report.no_best else results[0],
        "no_best": report.no_best,
        "results": results,
    }


def best_toml(config: Config, hparams: HyperParams) -> str:
    """The best combination as a config file for `jaxppo train --config best.toml`."""
    return to_toml(
        config, hparams, "The best combination of a jaxppo sweep: jaxppo train --config best.toml"
    )
