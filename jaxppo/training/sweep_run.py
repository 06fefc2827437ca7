"""A sweep trained, resumed and reported: `start` records the plan, `resume` finishes one.

`start` writes `sweep.json` (the plan: every group's run spec) atomically into the new sweep
folder before the first group trains; then each group trains into `runs/<group>/`, one after
another. An interrupt keeps every finished run and the last checkpoint of the one in
progress; `resume` (`jaxppo sweep --resume DIR`) reads the plan, resumes a started group's run
as `jaxppo train --resume` would, trains the groups not yet started, and writes the reports.

The results are always read back from the runs' metrics.csv (never from memory), so an
interrupted and resumed sweep ranks exactly as one that ran straight through.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
from pathlib import Path

import numpy as np

from jaxppo.analysis import sweep_report
from jaxppo.analysis.stats import iqm_interval
from jaxppo.config import HyperParams
from jaxppo.errors import ConfigError, RunFolderError, TrainingInterrupted
from jaxppo.store.metrics import rows_to_columns
from jaxppo.store.run_folder import RunFolder
from jaxppo.store.spec import RunSpec
from jaxppo.store.sweep_folder import PLAN_FILE, RANKINGS, PlannedGroup, SweepFolder, SweepPlan
from jaxppo.training.result import final_returns
from jaxppo.training.sweep import Group


def default_sweep_dir() -> Path:
    """Under `runs/` beside plain runs, so `tensorboard --logdir runs` shows sweeps too."""
    return Path("runs") / ("sweep__" + datetime.datetime.now().strftime("%Y%m%d-%H%M%S-%f"))


def make_plan(
    groups: list[Group],
    hparams: HyperParams,
    seed: int,
    num_seeds: int,
    processes: int | None,
    rank: str = RANKINGS[0],
) -> SweepPlan:
    """The record of a new sweep; every group's run is validated here, before any compile."""
    from jaxppo.training.trainer import check_trainable

    planned = []
    for group in groups:
        sweep = group.combos if group.combos != ((),) else ()
        spec = RunSpec(group.config.resolved(), hparams, seed, num_seeds, sweep).validate()
        if processes is not None:
            dataclasses.replace(spec, processes=processes).validate()
        check_trainable(spec, resume=False)  # what train refuses, before the folder
        planned.append(PlannedGroup(group.label, spec))
    traced = tuple(name for name, _ in groups[0].combos[0])
    static = tuple(name for name, _ in groups[0].static)
    if rank not in RANKINGS:
        raise ConfigError(f"rank must be one of {', '.join(RANKINGS)}; got {rank!r}")
    return SweepPlan(tuple(planned), traced, static, processes, rank)


def start(plan: SweepPlan, out: str | Path, progress: bool = True, say=print):
    """Trains a new sweep into `out` (a new or empty folder); returns its `Report`."""
    folder = SweepFolder(out)
    folder.check_new()
    with folder.lock():
        folder.write_plan(plan)
        return _train_and_report(folder, plan, progress, say)


def resume(out: str | Path, progress: bool = True, say=print):
    """Finishes the sweep recorded in `out/sweep.json`; returns its `Report`."""
    from jaxppo.ppo.memory import check_training_fits

    folder = SweepFolder(out)
    plan = folder.read_plan()
    for group in plan.groups:
        check_training_fits(group.spec.config, len(group.spec.members))
    with folder.lock():
        return _train_and_report(folder, plan, progress, say)


def _train_and_report(folder: SweepFolder, plan: SweepPlan, progress: bool, say):
    count = len(plan.groups)
    if count > 1:
        say(f"sweep: {count} static combinations, one compile each, run one after another")
    at = None
    try:
        for at, group in enumerate(plan.groups, start=1):
            name = f"sweep: [{at}/{count}] {group.label}:" if count > 1 else "sweep:"
            _train_group(folder, plan, group, name, progress, say)
        at = None
        report = read_report(folder, plan)
        write_reports(folder, plan, report)
    except KeyboardInterrupt:  # TrainingInterrupted too: its resume line names one run
        raise TrainingInterrupted(_interrupted(folder, plan, at)) from None
    return report


def _interrupted(folder: SweepFolder, plan: SweepPlan, at: int | None) -> str:
    how = f"resume with: jaxppo sweep --resume {folder.path}"
    if at is None:
        return f"sweep interrupted while writing its reports; every group has finished ({how})"
    label = plan.groups[at - 1].label
    return (
        f"sweep interrupted in group {at} of {len(plan.groups)} ({label}); {at - 1} finished "
        f"group(s) and the last checkpoint of {label} are kept in {folder.path} ({how})"
    )


def _train_group(folder, plan, group: PlannedGroup, name: str, progress: bool, say) -> None:
    from jaxppo.training.trainer import train

    run = folder.run_folder(group.label)
    spec = group.spec
    if not run.holds_run():
        size = sweep_report.size_text(len(spec.combos), spec.num_seeds)
        say(f"{name} {size} in one compile")
        train(spec.config, spec.hparams, spec.seed, run.path, num_seeds=spec.num_seeds,
              sweep=spec.sweep, processes=plan.processes, progress=progress)  # fmt: skip
        return
    on_disk = run.read_spec().to_json()
    if {**on_disk, "processes": 1} != spec.to_json():
        raise RunFolderError(
            f"{str(run.path)!r} holds another run than {PLAN_FILE} records for group "
            f"{group.label}; move it away to train the group again"
        )
    if _finished(run, spec):
        say(f"{name} finished earlier")
        return
    say(f"{name} resuming its run")
    train(None, out_dir=run.path, resume=True, progress=progress)


def _finished(run: RunFolder, spec: RunSpec) -> bool:
    """Whether the run's last call ended after its last update (summary.json is written
    last, once curve.png is drawn; a resumed or interrupted call leaves none newer)."""
    summary = run.read_summary()
    want = spec.config.num_updates * spec.config.batch_size
    return summary is not None and summary.get("env_steps") == want


def read_report(folder: SweepFolder, plan: SweepPlan) -> sweep_report.Report:
    """Every combination's result from its group's metrics.csv, ranked."""
    results = []
    for group in plan.groups:
        spec = group.spec
        run = folder.run_folder(group.label)
        rows, _ = run.read_metrics(upto_update=spec.config.num_updates)
        columns = rows_to_columns(rows, spec.members)
        finals = final_returns(columns["episode_return"])
        wall = float(np.max(columns["wall_s"])) if columns["wall_s"].size else 0.0
        static = {name: getattr(spec.config, name) for name in plan.static}
        for c, combo in enumerate(spec.combos):
            index = [k for k, m in enumerate(spec.members) if m.combo == c]
            iqm, low, high = iqm_interval(finals[index])
            seeds = tuple(spec.members[k].seed for k in index)
            values = tuple(float(finals[k]) for k in index)
            results.append(sweep_report.Result(
                group.label, static, dict(combo), iqm, low, high, values, seeds, wall
            ))  # fmt: skip
    steps = max(g.spec.config.num_updates * g.spec.config.num_steps for g in plan.groups)
    num_seeds = plan.groups[0].spec.num_seeds
    threshold = _threshold(plan)
    return sweep_report.rank(results, plan.traced, plan.static, num_seeds, steps, plan.rank,
                             threshold)  # fmt: skip


def _threshold(plan: SweepPlan) -> sweep_report.Threshold | None:
    """The env's solved line, when it has one (`--env` and `--env-kwargs` are one per sweep:
    every group trains the same env)."""
    from jaxppo import envs

    config = plan.groups[0].spec.config
    solved = envs.make(config.env, **dict(config.env_kwargs)).solved_return
    return None if solved is None else sweep_report.Threshold(float(solved[0]), solved[1])


def write_reports(folder: SweepFolder, plan: SweepPlan, report: sweep_report.Report) -> None:
    """sweep.csv, sweep.md, results.json, sweep.png, curves.png and best.toml (removed when
    there is no best)."""
    from jaxppo.analysis.plotting import figure_png
    from jaxppo.analysis.sweep_plot import sweep_figure
    from jaxppo.store import sweep_folder as files

    folder.write(files.TABLE_CSV, sweep_report.to_csv(report).encode())
    folder.write(files.TABLE_MD, sweep_report.to_markdown(report).encode())
    data = sweep_report.to_json(report, str(folder.path))
    folder.write(files.RESULTS_JSON, (json.dumps(data, indent=2) + "\n").encode())
    title = sweep_title(plan)
    folder.write(files.FIGURE, figure_png(sweep_figure(report, title)))
    folder.write(files.CURVES, figure_png(_curves_figure(folder, plan, report, title)))
    best = report.best
    if best is None:
        folder.remove(files.BEST)
        return
    spec = next(g.spec for g in plan.groups if g.label == best.group)
    text = sweep_report.best_toml(spec.config, spec.hparams.replace(**best.combo))
    folder.write(files.BEST, text.encode())


def sweep_title(plan: SweepPlan) -> str:
    """`Pendulum-v1: sweep of num_envs x lr, 2 seeds each`."""
    spec = plan.groups[0].spec
    names = " x ".join([*plan.static, *plan.traced])
    seeds = "1 seed" if spec.num_seeds == 1 else f"{spec.num_seeds} seeds"
    return f"{spec.config.env}: sweep of {names}, {seeds} each"


def _curves_figure(folder: SweepFolder, plan: SweepPlan, report, title: str):
    """Every combination's learning curve (mean over its seeds), every group in one figure,
    in the report's order (best first) and in the colour sweep.png gives it."""
    from jaxppo.analysis.compare import curves_figure, load_run_curves
    from jaxppo.analysis.sweep_plot import combination_colors

    labels = {(r.group, tuple(sorted(r.combo.items()))): r.label() for r in report.results}
    curves = []
    for group in plan.groups:
        mine = load_run_curves(folder.run_folder(group.label).path, "")
        for combo, curve in zip(group.spec.combos, mine, strict=True):
            curves.append(curve._replace(name=labels[(group.label, combo)]))
    colors = combination_colors(report)
    order = list(colors)
    curves.sort(key=lambda c: order.index(c.name))
    return curves_figure(curves, "steps", title, [colors[c.name] for c in curves])
