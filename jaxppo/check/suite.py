"""`jaxppo check`: is a fast jaxppo result the same result gymnasium would give?

Four sections for the env chosen with `--env ID` (default Pendulum-v1), each PASS or FAIL
with its figures: dynamics parity (float32 here, x64 in a subprocess), the reset distribution,
evaluation parity of one trained policy, and learning parity of the env's preset trained on
jaxppo's env and on gymnasium's. A caller may add sections
of its own (an `Addendum`): `jaxppo check`'s full mode (the default; `--quick` is the small
one) adds, for Pendulum-v1, the harness's article reference (`jaxppo.harness.article`). Writes
`<out>/report.md` and plots; the exit status is 0 only if every section passes.

`env_kwargs` (e.g. `(("g", 9.81),)`, as `Config.env_kwargs`) checks that system instead of the
default one: every section simulates it on both sides, and the policy it trains learns it.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path
from typing import Protocol

import numpy as np

from jaxppo import envs
from jaxppo.analysis.plotting import BAND_LABEL, draw_solved
from jaxppo.analysis.stats import mean_band
from jaxppo.check import learning, parity
from jaxppo.check import x64 as x64_side
from jaxppo.check.parity import Section
from jaxppo.check.x64 import X64Sizes
from jaxppo.config import Config
from jaxppo.errors import ConfigError, RunFolderError
from jaxppo.presets import PRESETS, preset_for_env
from jaxppo.store.run_folder import RunFolder
from jaxppo.system.machine import describe, machine_info


@dataclasses.dataclass(frozen=True)
class CheckPlan:
    num_cases: int
    num_episodes: int
    num_resets: int
    injected_starts: int
    eval_episodes: int
    learn_steps: int | None  # None: the preset's own budget
    seeds: int
    final_eval_episodes: int
    x64: X64Sizes = X64Sizes(2_000, 20, 50, 200)  # the x64 process's sections


PLANS = {
    "quick": CheckPlan(10_000, 50, 20_000, 100, 500, 50_000, 5, 20),
    "full": CheckPlan(
        10_000, 50, 100_000, 100, 1000, None, 5, 100, X64Sizes(10_000, 50, 100, 1000)
    ),
}


class Addendum(Protocol):
    """What a caller adds to a check from outside it; each method returns nothing for an
    env it does not cover."""

    def curves(self, env_id: str, env_kwargs) -> dict[str, list]:
        """More learning-parity curves: label -> `[(env_steps, returns), ...]`, one per seed."""
        ...

    def sections(self, out: Path, env_id: str, env_kwargs) -> list[Section]:
        """More sections, after the check's own (their plots go to `out`)."""
        ...


def learning_band(runs: list) -> tuple[np.ndarray, ...] | None:
    """`(grid, mean, low, high)` over one side's seeds, `runs` being `(env_steps, returns)`
    per seed, each seed on the first one's steps; None when no seed finished an episode.

    A bootstrap band of the mean stays within the seeds' own returns (mean ± std went past
    CartPole's 500, a return no episode can reach).
    """
    # A seed that finished no episode (a budget shorter than one) has no curve to draw.
    runs = [(steps, returns) for steps, returns in runs if np.isfinite(returns).any()]
    if not runs:
        return None
    grid = np.asarray(runs[0][0], float)
    ys = []
    for steps, returns in runs:
        keep = np.isfinite(returns)
        ys.append(np.interp(grid, np.asarray(steps)[keep], np.asarray(returns)[keep]))
    return grid, *mean_band(np.asarray(ys))


def _plot_curves(curves: dict, path: Path, solved: tuple[float, str] | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=120)
    for name, runs in curves.items():
        band = learning_band(runs)
        if band is None:
            continue
        grid, mean, low, high = band
        ax.plot(grid, mean, label=f"{name}, n={sum(np.isfinite(r).any() for _, r in runs)}")
        ax.fill_between(grid, low, high, alpha=0.2)
    draw_solved(ax, solved)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("mean episode return (training)")
    ax.set_title(f"Learning parity: mean over seeds, {BAND_LABEL}", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _plot_eval(data: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4), dpi=120)
    low = min(v.min() for v in data.values())
    high = max(v.max() for v in data.values())
    bins = np.linspace(low, high if high > low else low + 1.0, 40)
    for name, values in data.items():
        ax.hist(values, bins=bins, alpha=0.5, label=f"{name} (mean {values.mean():.1f})")
    ax.set_xlabel("episode return (deterministic policy)")
    ax.set_ylabel("episodes")
    ax.set_title("Evaluation parity: returns from each env's own resets")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _render(
    sections: list[Section], mode: str, elapsed: float, run_dir: Path, env_kwargs=(), env_id=""
) -> str:
    lines = [
        f"# jaxppo check --{mode}",
        "",
        "Machine: " + describe(machine_info()),
        "",
        f"Environment: {env_id} with {parity.describe_env_kwargs(env_kwargs)}.",
        "",
        f"Policy under test: `{run_dir}`. Wall time {elapsed:.0f} s.",
        "",
    ]
    for s in sections:
        lines += s.markdown()
    verdict = "PASS" if all(s.passed for s in sections) else "FAIL"
    lines += [
        f"Overall: {verdict}",
        "",
        "![learning parity](learning_parity.png)",
        "",
        "![evaluation parity](eval_parity.png)",
        "",
    ]
    lines += [f"![{s.title}]({s.data['plot']})\n" for s in sections if s.data.get("plot")]
    return "\n".join(lines)


def _quiet(line: str) -> None:
    del line


def run(
    mode: str,
    out: Path,
    run_dir: Path | None = None,
    env_kwargs=(),
    env_id: str = parity.DEFAULT_ENV_ID,
    say: Callable[[str], None] = _quiet,
    addendum: Addendum | None = None,
) -> tuple[bool, str]:
    """Runs the check of `env_id`; `env_kwargs` (a mapping or pairs) are its parameters;
    `say(line)` is told each section as it starts (the command prints them on stderr);
    `addendum`'s sections, if given, follow the check's own.

    The policy under test is `run_dir`'s, or else the env's preset trained first (in
    `out/runs/`): learning parity's first jax seed when the plan learns for the preset's own
    budget (the same run, trained once).
    Raises `ConfigError` before any work when the env has no twin, the kwargs are unknown or
    gymnasium cannot express them, or `run_dir` trained another env.
    """
    from jaxppo.reference import twins
    from jaxppo.reference.gym_env import check_twin, gymnasium_kwargs

    plan = PLANS[mode]
    check_twin(env_id, instead=f"jaxppo check verifies jaxppo's twins: {', '.join(twins.ids())}")
    env_kwargs = Config(env_kwargs=env_kwargs).env_kwargs  # sorted (name, value) pairs
    gymnasium_kwargs(env_id, env_kwargs)
    preset_for_env(env_id)  # learning parity trains the env's preset
    if run_dir is not None:
        trained = RunFolder(run_dir).read_spec().config.env
        if trained != env_id:
            raise ConfigError(
                f"env: {run_dir} trained {trained}, not {env_id}; pass --env {trained}"
            )
    start = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    on_env = {"env_kwargs": env_kwargs, "env_id": env_id}
    runs = learning.learning_runs(plan, out, **on_env)
    # The gymnasium side of learning parity needs nothing the other sections make: it trains
    # beside them from the start, on the core this process leaves free.
    gymnasium_seeds = learning.start_gymnasium_seeds(runs)
    try:
        return _sections(
            plan, mode, out, run_dir, runs, gymnasium_seeds, start, say, addendum, **on_env
        )
    finally:
        if gymnasium_seeds.poll() is None:  # this process failed: its seeds are not wanted
            gymnasium_seeds.kill()
            gymnasium_seeds.wait()


def policy_is_current(run_dir: Path, config: Config, hparams) -> bool:
    """Whether `run_dir` holds the finished seed-0 run of `config` and `hparams`: an earlier
    check's policy under test, reused only while the preset it was trained from is unchanged
    (a changed preset is a new policy to test)."""
    folder = RunFolder(run_dir)
    if run_dir.is_symlink() or not folder.checkpoint_path.is_file():
        return False
    try:
        spec = folder.read_spec()
    except RunFolderError:
        return False
    same = (spec.config, spec.hparams, spec.seed, spec.num_seeds, spec.sweep)
    return same == (config.resolved(), hparams, 0, 1, ())


def _sections(
    plan, mode, out, run_dir, runs, gymnasium_seeds, start, say, addendum, env_kwargs, env_id
):
    """`run`'s sections, once its learning runs' gymnasium side has started."""
    from jaxppo.training.trainer import train

    first = None  # learning parity's first jax seed, when it is the policy under test
    if run_dir is None and runs.at_preset_budget:  # the same run: trained once
        say(f"training the policy under test (learning parity's seed 0, {runs.preset_name}) ...")
        first = learning.train_first_jax_seed(runs)
        run_dir = first.run_dir
    elif run_dir is None:
        run_dir = out / "runs" / f"policy-{learning.system_name(env_id, env_kwargs)}"
        preset = PRESETS[runs.preset_name]
        config = dataclasses.replace(preset.config, env_kwargs=env_kwargs)
        if not policy_is_current(run_dir, config, preset.hparams):
            learning.replace_check_run(run_dir)  # an earlier check's, of another preset
            say(f"training the policy under test ({runs.preset_name} preset) ...")
            train(config, preset.hparams, seed=0, out_dir=run_dir, progress=False)
    policy = parity.policy_functions(str(run_dir))
    on_env = {"env_kwargs": env_kwargs, "env_id": env_id}
    x64_process = x64_side.start(run_dir, plan.x64, **on_env)
    try:
        say("dynamics (float32) ...")
        dynamics = parity.dynamics(plan.num_cases, plan.num_episodes, **on_env)
        say("reset distribution ...")
        resets = parity.reset_distribution(plan.num_resets, **on_env)
        say("evaluation parity (float32) ...")
        evaluation = parity.evaluation_parity(
            policy, plan.injected_starts, plan.eval_episodes, **on_env
        )
        say(f"learning parity: {plan.seeds} seeds on each backend ...")
        learned, curves = learning.learning_parity(runs, gymnasium_seeds, env_id, first)
        say("the x64 sections (their own process, started first) ...")
        x64 = x64_side.sections(x64_process)
    finally:
        if x64_process.poll() is None:  # this process failed: the x64 one is not wanted
            x64_process.kill()
            x64_process.wait()
    sections = [dynamics, x64[0], resets, evaluation, *x64[1:], learned]
    if addendum is not None:
        curves |= addendum.curves(env_id, env_kwargs)
        sections += addendum.sections(out, env_id, env_kwargs)
    solved = envs.make(env_id, **dict(env_kwargs)).solved_return
    _plot_curves(curves, out / "learning_parity.png", solved)
    _plot_eval(evaluation.data, out / "eval_parity.png")
    text = _render(sections, mode, time.perf_counter() - start, run_dir, env_kwargs, env_id)
    (out / "report.md").write_text(text)
    summary = "\n".join(s.line() for s in sections)
    return all(s.passed for s in sections), summary + f"\nreport: {out / 'report.md'}"
