"""What a training call returns (`TrainResult`) and what it writes when it ends: the
summary, curve.png, and for a run over processes the merged run folder."""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import jax
import numpy as np

from jaxppo import envs
from jaxppo.analysis.plotting import plot_learning_curve
from jaxppo.analysis.stats import describe_iqm, iqm_interval
from jaxppo.ppo.update import TrainState
from jaxppo.store import checkpoint, tensorboard
from jaxppo.store.metrics import rows_to_columns
from jaxppo.store.run_folder import RunFolder
from jaxppo.store.spec import Member, RunSpec

FINAL_FRACTION = 0.1  # the final return averages the last 10% of a run's updates
FINAL_RETURN_MEANING = f"mean training return over the last {FINAL_FRACTION:.0%} of updates"
FINAL_RETURN_AGGREGATE = "IQM across agents, 95% percentile-bootstrap CI"  # as eval, sweep


@dataclasses.dataclass(repr=False)  # the generated repr would print every array
class TrainResult:
    """What `train` returns. Per-seed arrays have a leading seed axis `[S]`."""

    run_dir: Path
    members: tuple[Member, ...]  # (combination, seed) of each agent, in stack order
    state: TrainState  # stacked: leaves [S, ...], one per member
    metrics: dict[str, np.ndarray]  # column -> [S, U], every update of this and earlier calls
    total_s: float  # wall time of this call, compile included
    compile_s: float
    steady_sps: float  # env steps per second of all seeds together, compilation excluded
    final_returns: np.ndarray  # [S] mean training return over the last 10% of updates

    @property
    def seeds(self) -> tuple[int, ...]:
        return tuple(m.seed for m in self.members)

    @property
    def final_return(self) -> float:
        """The interquartile mean across agents of their final returns (eval's and a
        sweep's aggregate too; with fewer than four agents, their mean)."""
        return iqm_interval(self.final_returns)[0]

    @property
    def final_return_interval(self) -> tuple[float, float] | None:
        """The 95% percentile-bootstrap interval of `final_return` (None for fewer than two
        agents with a finished episode)."""
        if np.isfinite(self.final_returns).sum() < 2:
            return None
        _, low, high = iqm_interval(self.final_returns)
        return low, high

    @property
    def final_return_mean(self) -> float:
        """The plain mean across agents of their final returns (NaN where one has none)."""
        return float(np.mean(self.final_returns)) if self.final_returns.size else math.nan

    def seed_state(self, index: int) -> TrainState:
        """The state of the `index`-th seed of the stack."""
        return jax.tree_util.tree_map(lambda x: x[index], self.state)

    @property
    def env_steps(self) -> int:
        """Env steps of one seed so far."""
        steps = self.metrics["env_steps"]
        return int(steps[0, -1]) if steps.size else 0

    @property
    def updates(self) -> int:
        """Updates of one agent so far (every call's)."""
        return int(self.metrics["env_steps"].shape[-1]) if "env_steps" in self.metrics else 0

    def __repr__(self) -> str:
        """One line: where, how many agents and updates, the final return, the timings."""
        finite = self.final_returns[np.isfinite(self.final_returns)]
        final = f"{self.final_return:.1f}"
        if finite.size > 1:
            final += f" (agents {finite.min():.1f} to {finite.max():.1f})"
        return (
            f"TrainResult(run_dir={str(self.run_dir)!r}, agents={len(self.members)}, "
            f"updates={self.updates}, env_steps={self.env_steps:,}, final_return={final}, "
            f"total_s={self.total_s:.1f}, compile_s={self.compile_s:.1f}, "
            f"steady_sps={self.steady_sps:,.0f})"
        )

    def summary(self) -> str:
        n = len(self.members)
        # "final return" alone reads like eval's number; say which return it is.
        what = FINAL_RETURN_MEANING
        finite = int(np.isfinite(self.final_returns).sum())
        if finite == 0:
            none = "no episode finished" if n <= 1 else f"none of the {n} agents finished one"
            final = f"no final return: {none} ({what})"
        elif n == 1:
            final = f"final return {self.final_return:.1f} ({what})"
        else:
            iqm = describe_iqm(*iqm_interval(self.final_returns), finite, "agents")
            if finite < n:
                iqm += f" ({n - finite} without a finished episode)"
            final = f"final return {iqm} ({what}, per agent)"
        seeds = "" if n <= 1 else f" x {n} agents"
        if not (math.isfinite(self.steady_sps) and self.steady_sps > 0):  # a finished run's
            return (
                f"nothing left to train: the run had finished its {self.env_steps:,} "
                f"steps{seeds} (loaded in {self.total_s:.1f} s); {final}; run: {self.run_dir}"
            )
        pace = f"steady {self.steady_sps:,.0f} SPS after compiling"
        return (
            f"trained {self.env_steps:,} steps{seeds} in {self.total_s:.1f} s (compile "
            f"{self.compile_s:.1f} s, {pace}); {final}; run: {self.run_dir}"
        )

    def to_json(self) -> dict:
        """The machine-readable summary (also written to the run folder's summary.json)."""
        interval = self.final_return_interval
        return {
            "run_dir": str(self.run_dir),
            "members": [list(m) for m in self.members],
            "seeds": list(self.seeds),
            "env_steps": self.env_steps,
            "total_env_steps": self.env_steps * len(self.members),
            "total_s": self.total_s,
            "compile_s": self.compile_s,
            "steady_sps": _finite_or_none(self.steady_sps),
            "final_return": _finite_or_none(self.final_return),
            "final_return_ci95": list(interval) if interval else None,
            "final_return_aggregate": FINAL_RETURN_AGGREGATE,
            "final_return_mean": _finite_or_none(self.final_return_mean),
            "final_returns": [_finite_or_none(float(r)) for r in self.final_returns],
        }


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def final_returns(returns: np.ndarray) -> np.ndarray:
    """`[S]`: each seed's mean training return over the last 10% of its finite updates."""
    out = []
    for row in np.atleast_2d(returns):
        finite = row[np.isfinite(row)]
        tail = max(1, int(len(finite) * FINAL_FRACTION))
        out.append(float(np.mean(finite[-tail:])) if finite.size else math.nan)
    return np.asarray(out)


def write_outputs(folder: RunFolder, spec: RunSpec, result: TrainResult) -> None:
    """curve.png (a band across seeds per combination) and summary.json of a finished call."""
    members, columns = result.members, result.metrics
    curves = {}
    for c, combo in enumerate(spec.combos):
        index = [i for i, m in enumerate(members) if m.combo == c]
        if not index:
            continue
        if combo:
            label = ", ".join(f"{k}={v:g}" for k, v in combo)
        else:
            label = "mean episode return" if len(index) == 1 else f"mean of {len(index)} seeds"
        curves[label] = columns["episode_return"][index]
    plot_learning_curve(
        columns["env_steps"][0] if columns["env_steps"].size else [],
        curves,
        folder.curve_path,
        title=curve_title(spec),
        solved=envs.make(spec.config.env, **dict(spec.config.env_kwargs)).solved_return,
    )
    folder.write_summary(result.to_json())


def curve_title(spec: RunSpec) -> str:
    """`Pendulum-v1 (seeds 0-3)`; a sweep's run names what it swept: `Pendulum-v1: sweep of
    ent_coef x lr, 4 combinations (seeds 0-3)`."""
    seeds = _seed_label(spec.seeds)
    if not spec.sweep:
        return f"{spec.config.env} ({seeds})"
    names = sorted({name for combo in spec.sweep for name, _ in combo})
    return (
        f"{spec.config.env}: sweep of {' x '.join(names)}, {len(spec.sweep)} combinations ({seeds})"
    )


def _seed_label(seeds: tuple[int, ...]) -> str:
    return f"seed {seeds[0]}" if len(seeds) == 1 else f"seeds {seeds[0]}-{seeds[-1]}"


def write_merged(
    folder: RunFolder,
    spec: RunSpec,
    state: TrainState,
    rows: list[dict],
    timings: np.ndarray,
    start: float,
) -> TrainResult:
    """Writes a multi-process run's merged metrics, checkpoint, curve and summary from its
    shares' `state` (stacked in the spec's order) and `rows`; `timings` `[K, 3]` holds each
    share's compile time, steady SPS and total time."""
    columns = rows_to_columns(rows, spec.members)
    update = int(np.asarray(state.update_step).reshape(-1)[0])
    folder.rewrite_metrics(rows)
    # The shards logged into shards/<k>/tb/ as they trained; the run's own tb/ holds every
    # agent's series, as a one-process run's does (rewritten whole: a second merge after a
    # resume must not log the same steps twice).
    tensorboard.rewrite_log(folder.path, spec.members, spec.to_json(), rows)
    checkpoint.save(folder.checkpoint_path, state, spec.to_json(), update)
    merged = TrainResult(
        run_dir=folder.path,
        members=spec.members,
        state=state,
        metrics=columns,
        total_s=time.perf_counter() - start,
        compile_s=float(timings[:, 0].max()),
        steady_sps=_side_by_side_sps(timings),
        final_returns=final_returns(columns["episode_return"]),
    )
    write_outputs(folder, spec, merged)
    return merged


def _side_by_side_sps(timings: np.ndarray) -> float:
    """Env steps per second of shares that trained side by side, `timings [K, 3]` holding
    each share's compile s, steady SPS and total s: every share's steps of this call over
    the longest share's seconds after compiling (so the figure agrees with wall time);
    NaN when no share trained."""
    compile_s, sps, total_s = timings[:, 0], np.nan_to_num(timings[:, 1]), timings[:, 2]
    run_s = np.maximum(total_s - compile_s, 0.0)
    steps = float(np.sum(sps * run_s))
    return steps / float(run_s.max()) if steps > 0 and run_s.max() > 0 else math.nan
