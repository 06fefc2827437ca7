"""The article reference `jaxppo check --full` adds: jaxppo against the article's PyTorch trainer.

The article's trainer (re-implemented in `benchmarks/peers/torch_article.py`, run in the
`torch` peer venv) and jaxppo's `article` preset train the same workload for the same budget,
`seeds` seeds each (0, 1, ...). Each seed's final policy then plays `eval_episodes`
deterministic gymnasium episodes (episode i reset with seed i, on both sides), and the
per-seed mean returns are compared:

1. jaxppo with `bootstrap_truncation=False` (a time limit treated as a termination, as the
   article's trainer does) against PyTorch: PASS when the two distributions are
   indistinguishable, Welch's t-test and the two-sample Kolmogorov-Smirnov test both with
   p > `alpha`.
2. jaxppo with `bootstrap_truncation=True` (its default: bootstrap from V(final obs) at time
   limits) against the same PyTorch runs, to show the effect of the fix. Informational: its
   verdict says whether the difference is significant (either test with p <= `alpha`), and it
   never fails the check.

Each PyTorch seed, and each jaxppo variant (its seeds one stack, one compile), runs as a
subprocess pinned to one core, as many at a time as this process may use cores, PyTorch's
(the slow Python loop) first. Without the torch venv both sections are reported as not run,
with the command that builds it, and do not fail the check.

    python -m jaxppo.harness.article [--out DIR] [--total-steps N] [--seeds N] [--eval-episodes N]

runs the two sections alone (the defaults are `jaxppo check --full`'s) and writes
`DIR/article_reference.md` and `DIR/article_reference.png`.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import queue
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from scipy import stats

from jaxppo.check.parity import Section
from jaxppo.harness import peers

TITLE = "Article reference: jaxppo (bootstrap_truncation=False) vs the article's PyTorch trainer"
FIX_TITLE = "Time-limit fix: jaxppo (bootstrap_truncation=True) vs the article's PyTorch trainer"
PLOT = "article_reference.png"
TORCH = peers.PeerRun("torch", "torch_article.py", ())
TORCH_TIMEOUT_S = 6 * 3600  # one seed of 1M steps is minutes; this only stops a hung run

TORCH_LABEL = "article PyTorch"
NO_FIX_LABEL = "jaxppo, bootstrap_truncation=False"
FIX_LABEL = "jaxppo, bootstrap_truncation=True"


@dataclasses.dataclass(frozen=True)
class ArticlePlan:
    total_steps: int = 1_000_000  # per seed, both sides (rounded down to whole 2048-step updates)
    seeds: int = 5  # per side and per jaxppo variant
    eval_episodes: int = 100  # deterministic gymnasium episodes per seed
    alpha: float = 0.05  # significance level of both tests


@dataclasses.dataclass
class ArticleSection(Section):
    """A `Section` whose line can say NOT RUN or INFO instead of PASS/FAIL, and a verdict."""

    label: str = ""  # shown instead of PASS/FAIL when set
    verdict: str = ""  # appended to the line when set

    def line(self) -> str:
        head = f"{self.label}  {self.title}" if self.label else super().line()
        return f"{head}: {self.verdict}" if self.verdict else head


# --- statistics -----------------------------------------------------------------------------


def compare(a: Sequence[float], b: Sequence[float], alpha: float = 0.05) -> tuple[bool, dict]:
    """Are samples `a` and `b` indistinguishable? Welch's t-test (with the `1 - alpha`
    interval of the difference of means, `a - b`) and the two-sample KS test; True when both
    p > `alpha`. Returns `(indistinguishable, figures)`."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    welch = stats.ttest_ind(a, b, equal_var=False)
    ci = welch.confidence_interval(1 - alpha)
    ks = stats.ks_2samp(a, b)
    same = bool(welch.pvalue > alpha and ks.pvalue > alpha)
    level = f"{100 * (1 - alpha):g}%"
    figures = {
        "difference of means": float(a.mean() - b.mean()),
        f"{level} CI of the difference (Welch)": f"[{ci.low:.1f}, {ci.high:.1f}]",
        "Welch t": float(welch.statistic),
        "Welch df": float(welch.df),
        "Welch p": float(welch.pvalue),
        "KS D": float(ks.statistic),
        "KS p": float(ks.pvalue),
    }
    return same, figures


def _mean_std(values: np.ndarray) -> str:
    spread = values.std(ddof=1) if values.size > 1 else 0.0
    return f"{values.mean():.1f} ± {spread:.1f}"


def _listed(values: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:.1f}" for v in values) + "]"


# --- running both trainers ------------------------------------------------------------------


def run_on_cores(jobs: Sequence[Callable[[set[int]], dict]], cores: Sequence[int]) -> list[dict]:
    """Runs `job(cpus)` for every job, at most one per core at a time, each given a core of
    its own (`{core}`), in the order given; returns their results in that order."""
    free: queue.SimpleQueue[int] = queue.SimpleQueue()
    for core in cores:
        free.put(core)

    def go(job):
        core = free.get()
        try:
            return job({core})
        finally:
            free.put(core)

    with ThreadPoolExecutor(max_workers=max(1, len(cores))) as pool:
        return list(pool.map(go, jobs))


def torch_run(plan: ArticlePlan, seed: int) -> peers.PeerRun:
    """One seed of the article's trainer, evaluated as jaxppo's seeds are."""
    args = ("--total-steps", str(plan.total_steps), "--seed", str(seed))
    return TORCH._replace(args=(*args, "--eval-episodes", str(plan.eval_episodes)))


def _torch_job(peers_dir: Path, plan: ArticlePlan, seed: int, cpus: set[int]) -> dict:
    return peers.run_peer(peers_dir, torch_run(plan, seed), TORCH_TIMEOUT_S, cpus=cpus)


def _jaxppo_job(plan: ArticlePlan, bootstrap: bool, run_dir: Path, cpus: set[int]) -> dict:
    command = [
        sys.executable,
        "-m",
        "jaxppo.harness.article",
        "--worker",
        str(run_dir),
        "--bootstrap-truncation",
        str(int(bootstrap)),
        *("--total-steps", str(plan.total_steps), "--seeds", str(plan.seeds)),
        *("--eval-episodes", str(plan.eval_episodes)),
    ]
    start = time.perf_counter()
    proc = subprocess.run(peers.pinned(command, cpus), capture_output=True, text=True)
    lines = [line for line in proc.stdout.splitlines() if line.startswith("{")]
    if proc.returncode != 0 or not lines:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["no output"]
        return {"error": f"jaxppo exit {proc.returncode}: {tail[0][:300]}"}
    return {**json.loads(lines[-1]), "process_s": time.perf_counter() - start}


def train_and_evaluate(plan: ArticlePlan, bootstrap_truncation: bool, run_dir: Path) -> dict:
    """jaxppo's side, in this process: the `article` preset, `plan.seeds` seeds as one stack,
    each seed's final policy evaluated on gymnasium. A run already in `run_dir` is replaced."""
    from jaxppo.analysis.evaluate import evaluate_run
    from jaxppo.analysis.policy import load_run
    from jaxppo.presets import PRESETS
    from jaxppo.training.trainer import train

    preset = PRESETS["article"]
    config = dataclasses.replace(
        preset.config, total_steps=plan.total_steps, bootstrap_truncation=bootstrap_truncation
    )
    if run_dir.exists():
        shutil.rmtree(run_dir)
    result = train(
        config,
        preset.hparams,
        seed=0,
        num_seeds=plan.seeds,
        processes=1,
        out_dir=run_dir,
        progress=False,
    )
    report = evaluate_run(load_run(result.run_dir), plan.eval_episodes, seed=0, backend="gymnasium")
    return {
        "run_dir": str(result.run_dir),
        "seeds": list(report.seeds),
        "steps": result.env_steps,
        "final_eval_returns": [float(r.mean) for r in report.results],
        "final_train_returns": [float(r) for r in result.final_returns],
        "compile_s": result.compile_s,
        "total_s": result.total_s,
        "steady_sps": result.steady_sps,
    }


# --- the sections ---------------------------------------------------------------------------


def _not_run_reason(peers_dir: Path | None, env_kwargs) -> str | None:
    if env_kwargs:
        return "the article's trainer simulates gymnasium's default Pendulum-v1 only"
    if peers_dir is None:
        return "no benchmarks/peers folder (run from the source checkout)"
    if not peers.peer_python(peers_dir, TORCH.name).is_file():
        return f"no torch peer venv: build it with {peers.setup_command(peers_dir, TORCH.name)}"
    return None


def _unfinished(reason: str, failed: bool) -> list[ArticleSection]:
    """Both sections, not run (a pass) or failed, with the reason."""
    label, key = ("", "error") if failed else ("NOT RUN", "reason")
    return [
        ArticleSection(TITLE, not failed, {key: reason}, label=label),
        ArticleSection(FIX_TITLE, True, {key: reason}, label="INFO" if failed else "NOT RUN"),
    ]


def sections(
    plan: ArticlePlan,
    out: Path,
    peers_dir: Path | None = None,
    env_kwargs=(),
    cores: Sequence[int] | None = None,
) -> list[ArticleSection]:
    """Trains and evaluates both sides, writes `out/article_reference.png`, returns the two
    sections (the second is informational: it always passes).

    `peers_dir` defaults to `jaxppo.harness.peers.find_peers_dir()`; `cores` to the cores this
    process may run on. jaxppo's runs go to `out/runs/article/`."""
    from jaxppo.system.machine import available_cores

    start = time.perf_counter()
    peers_dir = peers_dir if peers_dir is not None else peers.find_peers_dir()
    reason = _not_run_reason(peers_dir, env_kwargs)
    if reason is not None:
        return _unfinished(reason, failed=False)
    cores = list(cores) if cores is not None else available_cores()
    runs = out / "runs" / "article"
    jobs = [functools.partial(_torch_job, peers_dir, plan, seed) for seed in range(plan.seeds)]
    jobs += [
        functools.partial(_jaxppo_job, plan, False, runs / "bootstrap_truncation-false"),
        functools.partial(_jaxppo_job, plan, True, runs / "bootstrap_truncation-true"),
    ]
    rows = run_on_cores(jobs, cores)
    errors = [r["error"] for r in rows if "error" in r]
    if errors:
        return _unfinished("; ".join(dict.fromkeys(errors)), failed=True)
    torch_rows, (no_fix, fix) = rows[: plan.seeds], rows[plan.seeds :]
    torch_final = np.asarray([r["final_eval_return"] for r in torch_rows])
    no_fix_final = np.asarray(no_fix["final_eval_returns"])
    fix_final = np.asarray(fix["final_eval_returns"])
    groups = {TORCH_LABEL: torch_final, NO_FIX_LABEL: no_fix_final, FIX_LABEL: fix_final}
    plot(groups, out / PLOT, plan.eval_episodes)

    timing = {
        "jaxppo steady SPS (one core, all seeds)": float(no_fix["steady_sps"]),
        "jaxppo training wall time, all seeds, compile included (s)": float(no_fix["total_s"]),
        "cores used": len(cores),
        "wall time of both sections (s)": time.perf_counter() - start,
    }
    return _the_two_sections(plan, torch_rows, groups, timing)


def _the_two_sections(plan: ArticlePlan, torch_rows, groups: dict, timing: dict):
    """The main section (jaxppo without the time-limit fix against PyTorch) and the
    informational one (with it), from the per-seed final returns of each group."""
    torch_final, no_fix_final, fix_final = (
        groups[TORCH_LABEL],
        groups[NO_FIX_LABEL],
        groups[FIX_LABEL],
    )
    steps = torch_rows[0]["steps"]
    versions = torch_rows[0].get("versions") or {}
    common = {
        "workload": f"article preset: 1 env x 2048, 10 epochs x 64, {steps:,} steps per seed",
        "seeds": f"{plan.seeds} per side (0-{plan.seeds - 1})",
        f"final return, {TORCH_LABEL} (mean ± std)": _mean_std(torch_final),
        f"per seed, {TORCH_LABEL}": _listed(torch_final),
    }
    same, figures = compare(no_fix_final, torch_final, plan.alpha)
    torch_sps = np.asarray([r["steady_sps"] for r in torch_rows])
    main = ArticleSection(
        TITLE,
        same,
        {
            **common,
            f"final return, {NO_FIX_LABEL} (mean ± std)": _mean_std(no_fix_final),
            f"per seed, {NO_FIX_LABEL}": _listed(no_fix_final),
            **figures,
            "article PyTorch steady SPS (one core, mean over seeds)": float(torch_sps.mean()),
            "article PyTorch train time per seed (mean, s)": float(
                np.mean([r["train_s"] for r in torch_rows])
            ),
            "article PyTorch stack": ", ".join(f"{k} {v}" for k, v in versions.items()),
            **timing,
        },
        f"final return: each seed's deterministic policy, mean over {plan.eval_episodes} "
        "gymnasium episodes (episode i reset with seed i, on both sides); PASS when Welch p > "
        f"{plan.alpha:g} and KS p > {plan.alpha:g}",
        data={"plot": PLOT, "returns": groups},
    )
    fix_same, fix_figures = compare(fix_final, torch_final, plan.alpha)
    welch_p, ks_p = fix_figures["Welch p"], fix_figures["KS p"]
    verdict = (
        f"{'no significant difference' if fix_same else 'significant difference'} "
        f"(Welch p {welch_p:.3g}, KS p {ks_p:.3g})"
    )
    info = ArticleSection(
        FIX_TITLE,
        True,
        {
            **common,
            f"final return, {FIX_LABEL} (mean ± std)": _mean_std(fix_final),
            f"per seed, {FIX_LABEL}": _listed(fix_final),
            **fix_figures,
            "verdict": verdict,
            "difference of means, True - False": float(fix_final.mean() - no_fix_final.mean()),
        },
        f"informational, never fails the check: the difference is significant when Welch p <= "
        f"{plan.alpha:g} or KS p <= {plan.alpha:g}",
        label="INFO",
        verdict=verdict,
    )
    return [main, info]


def plot(groups: dict[str, np.ndarray], path: Path, eval_episodes: int | None = None) -> None:
    """Box plot with the points over it: each group's per-seed final returns."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(groups)
    positions = np.arange(1, len(names) + 1)
    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=120)
    ax.boxplot([np.asarray(groups[n]) for n in names], positions=positions, widths=0.5)
    jitter = np.random.default_rng(0)
    for x, name in zip(positions, names, strict=True):
        values = np.asarray(groups[name])
        xs = x + jitter.uniform(-0.12, 0.12, values.size)
        ax.scatter(xs, values, s=22, alpha=0.8, zorder=3)
    ax.set_xticks(positions, [n.replace(", ", ",\n") for n in names])
    episodes = f", mean of {eval_episodes} gymnasium episodes" if eval_episodes else ""
    ax.set_ylabel(f"final return per seed{episodes}", fontsize=8)
    ax.set_title("Article reference: final return of each seed (deterministic policy)")
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def render(sections_: Sequence[Section]) -> str:
    """The sections as Markdown (for the standalone run; `jaxppo check` renders its own)."""
    lines = ["# jaxppo article reference", ""]
    for s in sections_:
        lines += s.markdown()
        if s.data.get("plot"):
            lines += [f"![{s.title}]({s.data['plot']})", ""]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    default = ArticlePlan()
    parser.add_argument("--out", type=Path, default=Path("check"), help="default check/")
    parser.add_argument("--total-steps", type=int, default=default.total_steps)
    parser.add_argument("--seeds", type=int, default=default.seeds)
    parser.add_argument("--eval-episodes", type=int, default=default.eval_episodes)
    # Internal: one jaxppo variant, trained and evaluated in this process; prints one JSON line.
    parser.add_argument("--worker", type=Path, metavar="RUN_DIR", help=argparse.SUPPRESS)
    parser.add_argument("--bootstrap-truncation", type=int, choices=(0, 1), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    plan = ArticlePlan(args.total_steps, args.seeds, args.eval_episodes)
    from jaxppo.system import compile_cache, threads

    compile_cache.enable()
    threads.start_backend()
    if args.worker is not None:
        print(json.dumps(train_and_evaluate(plan, bool(args.bootstrap_truncation), args.worker)))
        return 0
    args.out.mkdir(parents=True, exist_ok=True)
    result = sections(plan, args.out)
    (args.out / "article_reference.md").write_text(render(result))
    print("\n".join(s.line() for s in result))
    print(f"report: {args.out / 'article_reference.md'}")
    return 0 if all(s.passed for s in result) else 1


if __name__ == "__main__":
    sys.exit(main())
