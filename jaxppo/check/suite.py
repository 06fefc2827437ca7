"""`jaxppo check`: is a fast jaxppo result the same result gymnasium would give?

Four sections for the env chosen with `--env ID` (default Pendulum-v1), each PASS or FAIL
with its figures: dynamics parity (float32 here, x64 in a subprocess), the reset distribution,
evaluation parity of one trained policy, and learning parity of the env's preset trained on
jaxppo's env and on gymnasium's. The full check (the default; `--quick` is the small one)
adds, for Pendulum-v1, the article reference (`check.article`: jaxppo against the article's
PyTorch trainer; reported as not run without the torch peer venv). Writes
`<out>/report.md` and plots; the exit status is 0 only if every section passes.

`env_kwargs` (e.g. `(("g", 9.81),)`, as `Config.env_kwargs`) checks that system instead of the
default one: every section simulates it on both sides, and the policy it trains learns it.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from jaxppo import envs
from jaxppo.analysis.plotting import draw_solved
from jaxppo.check import article, parity
from jaxppo.check.parity import Section
from jaxppo.config import Config, HyperParams
from jaxppo.errors import ConfigError, RunFolderError
from jaxppo.presets import PRESETS, preset_for_env
from jaxppo.reference.evaluate import evaluate_gymnasium
from jaxppo.store.run_folder import RunFolder
from jaxppo.system.machine import describe, machine_info
from jaxppo.system.peers import find_peers_dir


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
    torch_curve: bool
    article: article.ArticlePlan | None = None  # the article-reference sections (None: skip)
    x64: parity.X64Sizes = parity.X64Sizes(2_000, 20, 50, 200)  # the x64 process's sections


PLANS = {
    "quick": CheckPlan(10_000, 50, 20_000, 100, 1000, 100_000, 5, 20, False),
    "full": CheckPlan(
        10_000,
        50,
        100_000,
        100,
        1000,
        None,
        5,
        100,
        True,
        article.ArticlePlan(),
        parity.X64Sizes(10_000, 50, 100, 1000),
    ),  # fmt: skip
}


def _start_x64_sections(
    run_dir: Path | None,
    sizes: parity.X64Sizes,
    env_kwargs=(),
    env_id: str = parity.DEFAULT_ENV_ID,
) -> subprocess.Popen:
    """Starts the x64 sections in a process of their own (x64 is process-wide), which runs
    beside this one's float32 sections; `_x64_sections` collects them."""
    env = {**os.environ, "JAX_ENABLE_X64": "1"}
    cmd = [sys.executable, "-P", "-m", "jaxppo.check.parity", *([str(run_dir)] if run_dir else [])]
    cmd += ["--env", env_id, *sizes.flags()]
    if env_kwargs:
        cmd += ["--env-kwargs", ",".join(f"{k}={v}" for k, v in env_kwargs)]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def _x64_sections(proc: subprocess.Popen) -> list[Section]:
    """The started x64 process's sections, once it has finished (one failed section if it
    failed, with its last line of stderr)."""
    stdout, stderr = proc.communicate()
    if proc.returncode != 0:
        tail = stderr.strip().splitlines()[-1:] or ["no output"]
        return [Section("x64 parity", False, {"error": tail[0]})]
    return [Section(**d) for d in json.loads(stdout.strip().splitlines()[-1])]


def _system_name(env_id: str, env_kwargs) -> str:
    """The env and its parameters as a folder name (`Pendulum-v1-g=12.0`): one set of the
    check's runs per system."""
    return env_id + "".join(f"-{k}={v}" for k, v in env_kwargs)


def _replace_learning_runs(root: Path) -> None:
    """Makes way for this check's learning runs in `root`: an earlier check's (folders
    `seed-K` holding a run, nothing else) are removed; anything else there is refused."""
    if root.is_symlink() or (root.exists() and not root.is_dir()):
        raise RunFolderError(f"{str(root)!r} is not a folder of the check's learning runs")
    if not root.exists():
        return
    for entry in root.iterdir():
        ours = entry.name.startswith("seed-") and not entry.is_symlink() and entry.is_dir()
        if not (ours and RunFolder(entry).holds_run()):
            raise RunFolderError(
                f"{str(root)!r} holds {entry.name!r}, which no check wrote; pick another --out"
            )
    shutil.rmtree(root)


def _train_seeds(config: Config, hparams: HyperParams, seeds: int, root: Path, eval_eps: int):
    from jaxppo.training.trainer import train

    _replace_learning_runs(root)
    curves, finals = [], []
    for seed in range(seeds):
        result = train(config, hparams, seed=seed, out_dir=root / f"seed-{seed}", progress=False)
        curves.append((result.metrics["env_steps"][0], result.metrics["episode_return"][0]))
        policy = parity.policy_functions(str(result.run_dir))
        final = evaluate_gymnasium(*policy, config.env, eval_eps, 10_000, config.env_kwargs)
        finals.append(final.mean)
    return curves, np.asarray(finals)


def _torch_curve(steps: int) -> tuple[np.ndarray, np.ndarray] | None:
    peers_dir = find_peers_dir()
    python = peers_dir / ".venvs" / "torch" / "bin" / "python" if peers_dir else None
    if python is None or not python.is_file():
        return None
    out = Path(os.environ.get("TMPDIR", "/tmp")) / f"jaxppo-torch-curve-{os.getpid()}.csv"
    subprocess.run(
        [
            str(python),
            str(peers_dir / "torch_article.py"),
            "--total-steps",
            str(steps),
            "--curve",
            str(out),
        ],
        check=True,
        capture_output=True,
    )
    data = np.loadtxt(out, delimiter=",", skiprows=1, ndmin=2)
    return data[:, 0], data[:, 1]


def _mean_std(values: np.ndarray) -> str:
    return f"{values.mean():.1f} ± {values.std(ddof=1):.1f}"


def learning_parity(
    plan: CheckPlan, out: Path, env_kwargs=(), env_id: str = parity.DEFAULT_ENV_ID
) -> tuple[Section, dict]:
    preset_name = preset_for_env(env_id)
    preset = PRESETS[preset_name]
    config = dataclasses.replace(preset.config, env_kwargs=env_kwargs)
    if plan.learn_steps is not None:
        config = dataclasses.replace(config, total_steps=plan.learn_steps)
    # Each env (and its parameters) has its own learning runs, which the next check of it
    # replaces: a check of another env in the same --out keeps them.
    runs = out / "runs" / f"learning-{_system_name(env_id, env_kwargs)}"
    jax_curves, jax_final = _train_seeds(
        config, preset.hparams, plan.seeds, runs / "jax", plan.final_eval_episodes
    )
    gym_config = dataclasses.replace(config, env_backend="gymnasium")
    gym_curves, gym_final = _train_seeds(
        gym_config, preset.hparams, plan.seeds, runs / "gymnasium", plan.final_eval_episodes
    )
    welch = parity.welch(jax_final, gym_final, 0.95)
    diff = float(jax_final.mean() - gym_final.mean())
    section = Section(
        "Learning parity (jax vs gymnasium backend)",
        bool(welch.pvalue > 0.01),
        {
            "config": f"{preset_name} preset on {env_id}, {config.total_steps:,} steps",
            "seeds": plan.seeds,
            "final return, jax (mean ± std)": _mean_std(jax_final),
            "final return, gymnasium (mean ± std)": _mean_std(gym_final),
            "difference of means": diff,
            "95% CI": f"[{welch.low:.1f}, {welch.high:.1f}]",
            "Welch t": welch.statistic,
            "Welch df": welch.df,
            "Welch p": welch.pvalue,
        },
        f"final return: deterministic policy, {plan.final_eval_episodes} gymnasium episodes "
        "per seed; PASS when Welch p > 0.01",
    )
    curves = {"jaxppo (jax env)": jax_curves, "jaxppo (gymnasium env)": gym_curves}
    if plan.torch_curve and env_id == parity.DEFAULT_ENV_ID:  # the article trains Pendulum
        torch = _torch_curve(1_048_576)
        if torch is not None:
            curves["article PyTorch trainer (1 seed)"] = [torch]
    return section, curves


def _plot_curves(curves: dict, path: Path, solved: tuple[float, str] | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=120)
    for name, runs in curves.items():
        # A seed that finished no episode (a budget shorter than one) has no curve to draw.
        runs = [(steps, returns) for steps, returns in runs if np.isfinite(returns).any()]
        if not runs:
            continue
        grid = np.asarray(runs[0][0], float)
        ys = []
        for steps, returns in runs:
            keep = np.isfinite(returns)
            ys.append(np.interp(grid, np.asarray(steps)[keep], np.asarray(returns)[keep]))
        ys = np.asarray(ys)
        mean, std = ys.mean(axis=0), ys.std(axis=0)
        ax.plot(grid, mean, label=f"{name}, n={len(runs)}")
        ax.fill_between(grid, mean - std, mean + std, alpha=0.2)
    draw_solved(ax, solved)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("mean episode return (training)")
    ax.set_title("Learning parity: mean ± std over seeds")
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
) -> tuple[bool, str]:
    """Runs the check of `env_id`; `env_kwargs` (a mapping or pairs) are its parameters;
    `say(line)` is told each section as it starts (the command prints them on stderr).

    The policy under test is `run_dir`'s, or the env's preset trained first (in `out/runs/`).
    Raises `ConfigError` before any work when the env has no twin, the kwargs are unknown or
    gymnasium cannot express them, or `run_dir` trained another env.
    """
    from jaxppo.reference import twins
    from jaxppo.reference.gym_env import check_twin, gymnasium_kwargs
    from jaxppo.training.trainer import train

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
    if run_dir is None:
        run_dir = out / "runs" / f"policy-{_system_name(env_id, env_kwargs)}"
        if not RunFolder(run_dir).checkpoint_path.exists():
            say(f"training the policy under test ({preset_for_env(env_id)} preset) ...")
            preset = PRESETS[preset_for_env(env_id)]
            config = dataclasses.replace(preset.config, env_kwargs=env_kwargs)
            train(config, preset.hparams, seed=0, out_dir=run_dir, progress=False)
    policy = parity.policy_functions(str(run_dir))
    on_env = {"env_kwargs": env_kwargs, "env_id": env_id}
    x64_process = _start_x64_sections(run_dir, plan.x64, **on_env)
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
        learning, curves = learning_parity(plan, out, **on_env)
        say("the x64 sections (their own process, started first) ...")
        x64 = _x64_sections(x64_process)
    finally:
        if x64_process.poll() is None:  # this process failed: the x64 one is not wanted
            x64_process.kill()
            x64_process.wait()
    sections = [dynamics, x64[0], resets, evaluation, *x64[1:], learning]
    if plan.article is not None and env_id == parity.DEFAULT_ENV_ID:  # the article's env
        say("the article reference ...")
        sections += article.sections(plan.article, out, env_kwargs=env_kwargs)
    solved = envs.make(env_id, **dict(env_kwargs)).solved_return
    _plot_curves(curves, out / "learning_parity.png", solved)
    _plot_eval(evaluation.data, out / "eval_parity.png")
    text = _render(sections, mode, time.perf_counter() - start, run_dir, env_kwargs, env_id)
    (out / "report.md").write_text(text)
    summary = "\n".join(s.line() for s in sections)
    return all(s.passed for s in sections), summary + f"\nreport: {out / 'report.md'}"
