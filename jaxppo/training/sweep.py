"""Hyperparameter sweeps: every combination x every seed in one compile, then a ranked table.

Traced hyperparameters (`lr`, `ent_coef`, ...) of all combinations train together in one run
folder (the combinations are its `RunSpec.sweep`), so a grid of 3 x 2 values x 4 seeds is one
compiled program spread over the cores. Static fields (`num_envs`, `hidden_sizes`, ...) change
the program: each static combination is its own run, one after another.

`DIR/` holds `runs/<group>/` (one run folder per static combination), `sweep.csv` and
`sweep.md` (per combination: the final return's interquartile mean over seeds with a 95%
bootstrap interval, and the group's wall time; best first), `sweep.png` and `best.toml`
(the best combination, ready for `jaxppo train --config best.toml`).
"""

from __future__ import annotations

import csv
import datetime
import io
import itertools
import math
import time
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from jaxppo.analysis.stats import iqm_interval
from jaxppo.config import (
    CONFIG_FIELDS,
    HPARAM_FIELDS,
    Config,
    HyperParams,
    apply_overrides,
    to_dict,
)
from jaxppo.errors import ConfigError, RunFolderError
from jaxppo.store.run_folder import write_atomic
from jaxppo.store.spec import Combo


class Range(NamedTuple):
    """`lo:hi` of a randomly searched hyperparameter."""

    low: float
    high: float

    @property
    def log_uniform(self) -> bool:
        """Positive ranges spanning a decade or more are searched on a log scale."""
        return self.low > 0 and self.high / self.low >= 10

    def sample(self, rng: np.random.Generator) -> float:
        if self.log_uniform:
            return float(np.exp(rng.uniform(np.log(self.low), np.log(self.high))))
        return float(rng.uniform(self.low, self.high))


class Group(NamedTuple):
    """One static combination and the traced combinations trained with it."""

    label: str  # e.g. "num_envs=16" ("all" when nothing static is swept)
    config: Config
    combos: tuple[Combo, ...]


def parse_hparam_values(name: str, text: str) -> list[float] | Range:
    """`a,b,c` (a grid's values) or `lo:hi` (a range for `--random`)."""
    try:
        if ":" in text:
            low, high = (float(part) for part in text.split(":"))
            if not (math.isfinite(low) and math.isfinite(high)) or low >= high:
                raise ValueError
            return Range(low, high)
        return [float(part) for part in text.split(",")]
    except ValueError:
        raise ConfigError(
            f"--{name.replace('_', '-')} takes comma-separated numbers or a range lo:hi with "
            f"lo < hi, got {text!r}"
        ) from None


def plan(
    base: Config,
    hparams: HyperParams,
    traced: dict[str, list[float] | Range],
    static: dict[str, list[Any]],
    random: int | None = None,
    seed: int = 0,
) -> list[Group]:
    """The sweep's groups: the grid (or `random` samples) of traced values, per static combo.

    Every combination is validated here, before anything compiles.
    """
    for name, values in (*traced.items(), *static.items()):
        if isinstance(values, Range):
            continue
        seen = [v for i, v in enumerate(values) if v in values[:i]]
        if seen:  # two groups (or combinations) would write one folder, or train twice
            raise ConfigError(f"{name} lists {_text(seen[0])} twice; give each value once")
    ranges = [name for name, v in traced.items() if isinstance(v, Range)]
    if ranges and random is None:
        raise ConfigError(f"a range ({ranges[0]}=lo:hi) needs --random K; a grid takes a,b,c")
    names = list(traced)
    if random is None:
        combos = [
            tuple(zip(names, values, strict=True)) for values in itertools.product(*traced.values())
        ]
    else:
        if random < 1:
            raise ConfigError(f"random must be a positive integer, got {random}")
        rng = np.random.default_rng(seed)
        combos = [
            tuple(
                (n, v.sample(rng) if isinstance(v, Range) else float(rng.choice(v)))
                for n, v in traced.items()
            )
            for _ in range(random)
        ]
    combos = [tuple(sorted(c)) for c in combos] if names else [()]
    for combo in combos:
        hparams.replace(**dict(combo)).validate()
    fixed = {k: v[0] for k, v in static.items() if len(v) == 1}  # a plain override
    base, _ = apply_overrides(base, hparams, fixed)
    swept = {k: v for k, v in static.items() if len(v) > 1}
    groups = []
    for values in itertools.product(*swept.values()):
        overrides = dict(zip(swept, values, strict=True))
        config, _ = apply_overrides(base, hparams, overrides)
        config.validate()
        label = ",".join(f"{k}={_text(v)}" for k, v in overrides.items()) or "all"
        groups.append(Group(label, config, tuple(combos)))
    return groups


def _text(value: Any) -> str:
    if isinstance(value, tuple):
        return "x".join(str(v) for v in value)
    return f"{value:g}" if isinstance(value, float) else str(value)


class Row(NamedTuple):
    """One combination's result."""

    group: str
    combo: dict[str, float]
    iqm: float
    low: float
    high: float
    finals: list[float]  # per seed
    wall_s: float  # of its group's run


def default_sweep_dir() -> Path:
    return Path("sweeps") / datetime.datetime.now().strftime("%Y%m%d-%H%M%S-%f")


def check_sweep_folder(out: str | Path) -> None:
    """A sweep writes a new, named folder: not the current one, not a file, not a folder
    that holds anything (a `RunFolderError`, one line, before anything trains)."""
    path = Path(out)
    if str(out) in ("", "."):
        raise RunFolderError("the sweep folder must be a named folder, not the current one")
    if path.exists() and not path.is_dir():
        raise RunFolderError(f"sweep folder {str(out)!r} exists and is not a folder")
    if path.is_dir() and any(path.iterdir()):
        raise RunFolderError(f"sweep folder {str(out)!r} is not empty; pick another --out")


def run(
    groups: list[Group],
    hparams: HyperParams,
    out: Path,
    seed: int = 0,
    num_seeds: int = 1,
    processes: int | None = None,
    progress: bool = True,
    say=print,
) -> list[Row]:
    """Trains every group (one compile each) and writes the reports into `out`."""
    from jaxppo.ppo.memory import check_training_fits
    from jaxppo.training.trainer import train

    for group in groups:  # refuse what cannot fit before the first compile
        check_training_fits(group.config, len(group.combos) * num_seeds)
    check_sweep_folder(out)
    rows = []
    if len(groups) > 1:
        say(f"sweep: {len(groups)} static combinations, one compile each, run one after another")
    for i, group in enumerate(groups, start=1):
        say(
            f"sweep: [{i}/{len(groups)}] {group.label}: {len(group.combos)} combinations x "
            f"{num_seeds} seeds in one compile"
        )
        start = time.perf_counter()
        result = train(
            group.config,
            hparams,
            seed,
            out / "runs" / group.label,
            num_seeds=num_seeds,
            sweep=group.combos if group.combos != ((),) else (),
            processes=processes,
            progress=progress,
        )
        wall = time.perf_counter() - start
        for c, combo in enumerate(group.combos):
            finals = [
                float(result.final_returns[k]) for k, m in enumerate(result.members) if m.combo == c
            ]
            iqm, low, high = iqm_interval(np.asarray(finals))
            rows.append(Row(group.label, dict(combo), iqm, low, high, finals, wall))
    rows.sort(key=lambda r: -r.iqm if math.isfinite(r.iqm) else math.inf)
    write_reports(rows, groups, hparams, out)
    return rows


def write_reports(rows: list[Row], groups: list[Group], hparams: HyperParams, out: Path) -> None:
    names = sorted({k for r in rows for k in r.combo})
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["rank", "group", *names, "iqm", "ci95_low", "ci95_high", "seeds", "wall_s"])
    for rank, r in enumerate(rows, start=1):
        writer.writerow(
            [
                rank,
                r.group,
                *(r.combo.get(n, "") for n in names),
                r.iqm,
                r.low,
                r.high,
                len(r.finals),
                f"{r.wall_s:.1f}",
            ]
        )
    write_atomic(out / "sweep.csv", buffer.getvalue().encode())
    lines = [
        "# jaxppo sweep",
        "",
        "Final return: each seed's mean training return over its last 10% of updates; per "
        "combination the interquartile mean over seeds with a 95% percentile-bootstrap interval.",
        "",
        "| rank | group | "
        + " | ".join(names)
        + " | final return IQM | 95% CI | seeds | group wall s |",
        "| --- | --- | " + " | ".join("---" for _ in names) + " | --- | --- | --- | --- |",
    ]
    for rank, r in enumerate(rows, start=1):
        values = " | ".join(f"{r.combo[n]:g}" if n in r.combo else "" for n in names)
        lines.append(
            f"| {rank} | {r.group} | {values} | {r.iqm:.1f} | [{r.low:.1f}, {r.high:.1f}] | "
            f"{len(r.finals)} | {r.wall_s:.1f} |"
        )
    lines += ["", "![sweep](sweep.png)", ""]
    write_atomic(out / "sweep.md", "\n".join(lines).encode())
    _plot(rows, names, out / "sweep.png")
    best = rows[0]
    group = next(g for g in groups if g.label == best.group)
    write_atomic(out / "best.toml", _toml(group.config, hparams.replace(**best.combo)).encode())


def _toml(config: Config, hparams: HyperParams) -> str:
    data = to_dict(config, hparams)
    lines = ["# The best combination of a jaxppo sweep: jaxppo train --config best.toml"]
    tables = {}
    for name in (*CONFIG_FIELDS, *HPARAM_FIELDS):
        value = data[name]
        if isinstance(value, dict):
            tables[name] = value
        else:
            lines.append(f"{name} = {_toml_value(value)}")
    for name, table in tables.items():
        lines += ["", f"[{name}]", *(f"{k} = {_toml_value(v)}" for k, v in table.items())]
    return "\n".join(lines) + "\n"


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(value)


def _plot(rows: list[Row], names: list[str], path: Path) -> None:
    """Final return (IQM and interval) against each swept value, one panel per name."""
    from jaxppo.analysis.plotting import pyplot, save_figure

    plt = pyplot()
    panels = names or ["group"]
    fig, axes = plt.subplots(
        1, len(panels), figsize=(4.2 * len(panels), 3.6), dpi=110, squeeze=False
    )
    for ax, name in zip(axes[0], panels, strict=True):
        xs = [r.combo.get(name, i) if names else i for i, r in enumerate(rows)]
        ys = np.array([r.iqm for r in rows])
        err = np.array([[r.iqm - r.low for r in rows], [r.high - r.iqm for r in rows]])
        ax.errorbar(xs, ys, yerr=np.nan_to_num(err), fmt="o", capsize=3)
        if names and all(x > 0 for x in xs) and max(xs) / min(xs) >= 10:
            ax.set_xscale("log")
        ax.set_xlabel(name)
        ax.set_ylabel("final return (IQM, 95% CI)")
        ax.grid(alpha=0.3)
    fig.suptitle("jaxppo sweep")
    save_figure(fig, path)
