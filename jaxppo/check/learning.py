"""The check's learning parity: the env's preset trained on jaxppo's env and on gymnasium's,
seed by seed, and their final returns compared.

The gymnasium side steps its envs in Python on one core, so it trains in a process of its own
(`start_gymnasium_seeds`), started at the beginning of the check: it runs beside the check's
other sections and its jax seeds, which need nothing it makes. Its process is given the
config itself (never a preset name or a folder to read), and reports its curves and final
returns as one JSON line; each seed's run folder is written as `jaxppo train` writes one.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import NamedTuple

import numpy as np

from jaxppo.check import parity
from jaxppo.check.parity import Section
from jaxppo.check.stats import welch
from jaxppo.config import Config, HyperParams, from_dict, to_dict
from jaxppo.errors import RunFolderError
from jaxppo.presets import PRESETS, preset_for_env
from jaxppo.reference.evaluate import evaluate_gymnasium
from jaxppo.store.run_folder import RunFolder

TITLE = "Learning parity (jax vs gymnasium backend)"


def system_name(env_id: str, env_kwargs) -> str:
    """The env and its parameters as a folder name (`Pendulum-v1-g=12.0`): one set of the
    check's runs per system."""
    return env_id + "".join(f"-{k}={v}" for k, v in env_kwargs)


def _holds_a_run(path: Path) -> bool:
    """Whether `path` is a real folder (not a link) holding a run: what a check may remove."""
    return not path.is_symlink() and path.is_dir() and RunFolder(path).holds_run()


def replace_check_run(run_dir: Path) -> None:
    """Makes way for a run the check trains at `run_dir`: an earlier check's run there is
    removed; anything else (a link, a file, a folder holding no run) is refused."""
    if not (run_dir.exists() or run_dir.is_symlink()):
        return
    if not _holds_a_run(run_dir):
        raise RunFolderError(f"{str(run_dir)!r} holds no run a check wrote; pick another --out")
    shutil.rmtree(run_dir)


def replace_learning_runs(root: Path) -> None:
    """Makes way for this check's learning runs in `root`: an earlier check's (folders
    `seed-K` holding a run, nothing else) are removed; anything else there is refused."""
    if root.is_symlink() or (root.exists() and not root.is_dir()):
        raise RunFolderError(f"{str(root)!r} is not a folder of the check's learning runs")
    if not root.exists():
        return
    for entry in root.iterdir():
        if not (entry.name.startswith("seed-") and _holds_a_run(entry)):
            raise RunFolderError(
                f"{str(root)!r} holds {entry.name!r}, which no check wrote; pick another --out"
            )
    shutil.rmtree(root)


@dataclasses.dataclass(frozen=True)
class LearningRuns:
    """What learning parity trains: the config (the preset at the plan's budget), where the
    runs go, and how many seeds and final gymnasium episodes each side gets."""

    preset_name: str
    config: Config
    hparams: HyperParams
    root: Path  # <out>/runs/learning-<system>/{jax,gymnasium}/seed-K
    seeds: int
    final_eval_episodes: int

    @property
    def at_preset_budget(self) -> bool:
        """Whether the runs learn the preset itself at its own budget: their seed 0 is then
        the preset's run of seed 0."""
        preset = PRESETS[self.preset_name].config
        return (self.config.total_steps, self.config.memory) == (preset.total_steps, preset.memory)

    @property
    def without_memory(self) -> bool:
        """Whether the preset's memory was left out (the gymnasium backend carries none)."""
        return self.config.memory != PRESETS[self.preset_name].config.memory


def learning_runs(plan, out: Path, env_kwargs=(), env_id: str = parity.DEFAULT_ENV_ID):
    """The check's `LearningRuns` for `plan` (a `CheckPlan`); makes way for them (an earlier
    check's runs of the same system are removed, anything else there is refused)."""
    preset_name = preset_for_env(env_id)
    preset = PRESETS[preset_name]
    config = dataclasses.replace(preset.config, env_kwargs=env_kwargs)
    if plan.learn_steps is not None:
        config = dataclasses.replace(config, total_steps=plan.learn_steps)
    # Learning parity compares the envs, so both sides train what the gymnasium backend can:
    # it carries no recurrent state, and a preset with memory is trained without it here too.
    config = dataclasses.replace(config, memory="none")
    # Each env (and its parameters) has its own learning runs, which the next check of it
    # replaces: a check of another env in the same --out keeps them.
    root = out / "runs" / f"learning-{system_name(env_id, env_kwargs)}"
    runs = LearningRuns(
        preset_name, config, preset.hparams, root, plan.seeds, plan.final_eval_episodes
    )
    for side in ("jax", "gymnasium"):
        replace_learning_runs(root / side)
    return runs


class SeedResult(NamedTuple):
    """One trained seed of learning parity."""

    run_dir: Path
    curve: tuple[np.ndarray, np.ndarray]  # (env_steps [U], episode_return [U])
    final: float  # its deterministic policy's mean return on gymnasium


def train_seed(config: Config, hparams: HyperParams, seed: int, root: Path, eval_eps: int):
    """Trains `seed` into `root/seed-K` and scores it on gymnasium: a `SeedResult`."""
    from jaxppo.training.trainer import train

    result = train(config, hparams, seed=seed, out_dir=root / f"seed-{seed}", progress=False)
    curve = (result.metrics["env_steps"][0], result.metrics["episode_return"][0])
    policy = parity.policy_functions(str(result.run_dir))
    final = evaluate_gymnasium(
        *policy.args, config.env, eval_eps, 10_000, config.env_kwargs, **policy.options
    )
    return SeedResult(result.run_dir, curve, final.mean)


def train_seeds(
    config: Config, hparams: HyperParams, seeds: int, root: Path, eval_eps: int, done=()
):
    """Trains seeds `0..seeds-1` into `root/seed-K` (but those `done` already holds, the
    `SeedResult`s of seeds `0..len(done)-1`) and scores each on gymnasium: `(curves
    [(env_steps, episode_return)], final returns [seeds])`."""
    results = [*done]
    results += [train_seed(config, hparams, k, root, eval_eps) for k in range(len(done), seeds)]
    return [r.curve for r in results], np.asarray([r.final for r in results])


def train_first_jax_seed(runs: LearningRuns) -> SeedResult:
    """The jax side's seed 0, trained ahead of the others: the check's policy under test when
    none is given (`learning_parity(..., first=)` then trains only the rest)."""
    return train_seed(runs.config, runs.hparams, 0, runs.root / "jax", runs.final_eval_episodes)


def start_gymnasium_seeds(runs: LearningRuns) -> subprocess.Popen:
    """Starts the gymnasium backend's seeds in a process of their own, handed its request as
    its one argument (JSON); `learning_parity` collects them."""
    gym_config = dataclasses.replace(runs.config, env_backend="gymnasium")
    request = {
        "config": to_dict(gym_config, runs.hparams),
        "seeds": runs.seeds,
        "root": str(runs.root / "gymnasium"),
        "final_eval_episodes": runs.final_eval_episodes,
        "parent": os.getpid(),
    }
    return subprocess.Popen(
        [sys.executable, "-P", "-m", "jaxppo.check.learning", json.dumps(request)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"},
    )


def _gymnasium_result(proc: subprocess.Popen):
    """The started process's `(curves, finals)`, or its error's first line (a str)."""
    stdout, stderr = proc.communicate()
    if proc.returncode != 0:
        lines = stderr.strip().splitlines()  # the last: the exception that ended it
        return lines[-1].strip() if lines else f"exit status {proc.returncode}"
    result = json.loads(stdout.strip().splitlines()[-1])
    curves = [(np.asarray(s, float), np.asarray(r, float)) for s, r in result["curves"]]
    return curves, np.asarray(result["finals"], float)


def _mean_std(values: np.ndarray) -> str:
    return f"{values.mean():.1f} ± {values.std(ddof=1):.1f}"


def learning_parity(
    runs: LearningRuns,
    gymnasium: subprocess.Popen,
    env_id: str = parity.DEFAULT_ENV_ID,
    first: SeedResult | None = None,
) -> tuple[Section, dict]:
    """Trains the jax side's seeds here (`first`, when given, is its seed 0, already
    trained), then waits for the `gymnasium` process's; the section passes when Welch's test
    of their final returns has p > 0.01."""
    config = runs.config
    done = () if first is None else (first,)
    jax_curves, jax_final = train_seeds(
        config, runs.hparams, runs.seeds, runs.root / "jax", runs.final_eval_episodes, done
    )
    theirs = _gymnasium_result(gymnasium)
    if isinstance(theirs, str):
        return Section(TITLE, False, {"error": f"the gymnasium backend's seeds: {theirs}"}), {}
    gym_curves, gym_final = theirs
    test = welch(jax_final, gym_final, 0.95)
    diff = float(jax_final.mean() - gym_final.mean())
    section = Section(
        TITLE,
        bool(test.pvalue > 0.01),
        {
            "config": f"{runs.preset_name} preset"
            + (
                " with --memory none (the gymnasium backend carries no state)"
                if runs.without_memory
                else ""
            )
            + f" on {env_id}, {config.total_steps:,} steps",
            "seeds": runs.seeds,
            "final return, jax (mean ± std)": _mean_std(jax_final),
            "final return, gymnasium (mean ± std)": _mean_std(gym_final),
            "difference of means": diff,
            "95% CI": f"[{test.low:.1f}, {test.high:.1f}]",
            "Welch t": test.statistic,
            "Welch df": test.df,
            "Welch p": test.pvalue,
        },
        f"final return: deterministic policy, {runs.final_eval_episodes} gymnasium episodes "
        "per seed; PASS when Welch p > 0.01",
    )
    curves = {"jaxppo (jax env)": jax_curves, "jaxppo (gymnasium env)": gym_curves}
    return section, curves


def main() -> None:
    """The gymnasium side's process: reads its request (its one argument), trains, prints one
    JSON line (`{"curves": [[env_steps, returns], ...], "finals": [...]}`)."""
    request = json.loads(sys.argv[1])
    from jaxppo.system import signals, threads

    signals.die_with_parent(request["parent"])
    threads.start_backend()  # one compute thread, as a `jaxppo` command computes
    config, hparams = from_dict(request["config"])
    curves, finals = train_seeds(
        config, hparams, request["seeds"], Path(request["root"]), request["final_eval_episodes"]
    )
    lists = [[np.asarray(s).tolist(), np.asarray(r).tolist()] for s, r in curves]
    print(json.dumps({"curves": lists, "finals": finals.tolist()}))


if __name__ == "__main__":
    main()
