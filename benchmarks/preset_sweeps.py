"""The sweeps that chose the presets: `jaxppo sweep --rank worst` over seeds 0-9, committed.

Each entry is one `jaxppo sweep` a preset was chosen by (in the order they were run: a later
entry starts from what an earlier one found). It trains into a temporary folder and copies the
sweep's reports (not its run folders, which hold checkpoints) to
`benchmarks/results/preset_sweeps/<name>/`: sweep.md, sweep.csv, results.json, sweep.json,
sweep.png, curves.png and best.toml. A sweep ranks training returns (a stochastic policy's);
a preset promises its deterministic policy's return in gymnasium, so every combination's seeds
are also scored the way `benchmarks/presets.py` scores a preset (`jaxppo eval RUN --episodes
100`, on gymnasium where the env has a twin), ranked by the worst seed, in eval.md.

    python benchmarks/preset_sweeps.py NAME [NAME ...]      # or --list
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import presets  # benchmarks/presets.py, beside this script: how a preset's seeds are scored

from jaxppo import envs
from jaxppo.store import sweep_folder

RESULTS = Path(__file__).parent / "results" / "preset_sweeps"
SEEDS = ["--num-seeds", "10", "--seed", "0", "--rank", "worst"]

SWEEPS: dict[str, list[str]] = {
    # rl-zoo's recipe lost seeds 4 and 5: fewer epochs, a smaller rate, an entropy bonus.
    "cartpole-1": ["--preset", "cartpole", "--lr", "3e-4,1e-3", "--ent-coef", "0,0.01",
                   "--num-epochs", "10,20"],
    # From cartpole-1's best (10 epochs, ent 0.01, lr 1e-3): fewer epochs, GAE lambda, rate.
    "cartpole-2": ["--preset", "cartpole", "--ent-coef", "0.01", "--lr", "1e-3,2e-3",
                   "--gae-lambda", "0.8,0.95", "--num-epochs", "5,10"],
    # cartpole-2's deterministic best (eval.md: 10 epochs, lambda 0.95, lr 2e-3) held every
    # seed; around it, with a longer run (10 epochs cost half of 20's update).
    "cartpole-3": ["--preset", "cartpole", "--ent-coef", "0.01", "--gae-lambda", "0.95",
                   "--num-epochs", "10", "--lr", "2e-3,3e-3", "--total-steps", "100000,150000"],
    # The preset's own program (layout, steps, epochs: what its compile and its benchmark rows
    # are) with only traced values changed: rate, GAE lambda, clip range, entropy bonus 0.01.
    "cartpole-4": ["--preset", "cartpole", "--ent-coef", "0.01", "--lr", "1e-3,2e-3",
                   "--gae-lambda", "0.8,0.95", "--clip-eps", "0.1,0.2"],
    # Pendulum-v1's fast preset lost seed 6 (one start it never swung up from): rate, discount.
    "fast-1": ["--preset", "fast", "--lr", "1e-3,2e-3,3e-3", "--gamma", "0.95,0.97"],
    # No rate or discount of fast-1 held every seed; rl-zoo's Pendulum recipe discounts by 0.9.
    "fast-2": ["--preset", "fast", "--gamma", "0.9,0.95", "--lr", "1e-3,2e-3",
               "--gae-lambda", "0.9,0.95"],
    # MountainCarContinuous-v0 held by one episode on seed 0: entropy bonus, rate.
    "mountain-car-continuous-1": ["--preset", "mountain-car-continuous",
                                  "--ent-coef", "0,0.005,0.01", "--lr", "3e-4,1e-3"],
    # MountainCar-v0: what a larger entropy bonus and a longer horizon do for rl-zoo's recipe.
    "mountain-car-1": ["--preset", "mountain-car", "--ent-coef", "0,0.01,0.05",
                       "--gamma", "0.99,0.999"],
    # brax's inverted_pendulum held 3 of 10 seeds: what did it for CartPole (a smaller clip,
    # an entropy bonus), on the preset's own program.
    "brax-inverted-pendulum-1": ["--preset", "brax-inverted-pendulum", "--ent-coef", "0,0.01",
                                 "--clip-eps", "0.1,0.2"],
}  # fmt: skip


def run(name: str) -> Path:
    """Runs sweep `name`; returns the folder its reports were copied to."""
    out = RESULTS / name
    work = Path(tempfile.mkdtemp(prefix="jaxppo-preset-sweep-"))  # kept if anything fails
    folder = work / name
    cmd = ["jaxppo", "sweep", *SWEEPS[name], *SEEDS, "--out", str(folder), "--no-progress"]
    print("$", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True)
    scored = evaluation(folder)
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    for file in (sweep_folder.PLAN_FILE, *sweep_folder.REPORTS):
        if (folder / file).is_file():
            shutil.copy2(folder / file, out / file)
    (out / "eval.md").write_text(scored)
    shutil.rmtree(work)
    (out / "command.txt").write_text(" ".join(["jaxppo", "sweep", *SWEEPS[name], *SEEDS]) + "\n")
    return out


def evaluation(folder: Path, episodes: int = 100) -> str:
    """eval.md: each combination's deterministic returns per seed (scored as
    `benchmarks/presets.py` scores a preset), worst seed first."""
    plan = json.loads((folder / sweep_folder.PLAN_FILE).read_text())
    config = plan["groups"][0]["run"]  # a run spec's JSON: its config's fields, flat
    env_id = config["env"]
    line = envs.make(env_id, **config.get("env_kwargs", {})).solved_return
    backend = presets.eval_backend(env_id)
    rows = []
    for group in plan["groups"]:
        run_dir = folder / "runs" / group["label"]
        by_combo: dict[str, list] = {}
        for seed in presets.score(run_dir, backend, episodes, dict(os.environ)):
            combo = ", ".join(f"{k}={v:g}" for k, v in seed.get("combination", {}).items())
            name = ", ".join(x for x in (group["label"] if group["label"] != "all" else "",
                                         combo) if x)  # fmt: skip
            by_combo.setdefault(name, []).append(seed)
        for name, seeds in by_combo.items():
            v = presets.verdict(seeds, line[0] if line else None)
            margin = "-" if line is None else str(v["with_margin"])
            rows.append((v["worst"], v["worst_se"], name, margin, len(seeds)))
    rows.sort(key=lambda r: -r[0])
    label = line[1] if line else "no solved line"
    text = [
        f"# Deterministic returns of every combination ({backend}, {episodes} episodes a seed)",
        "",
        f"Solved line: {label}. Margin: a seed's mean at least one standard error above it.",
        "",
        "| combination | worst seed's mean | its s.e. | seeds reaching the line with the margin |",
        "| --- | --- | --- | --- |",
    ]
    text += [f"| {n} | {w:.1f} | {e:.2f} | {m} of {k} |" for w, e, n, m, k in rows]
    return "\n".join([*text, ""])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help="sweeps to run (default: none; see --list)")
    parser.add_argument("--list", action="store_true", help="print every sweep's flags")
    args = parser.parse_args()
    if args.list or not args.names:
        for name, flags in SWEEPS.items():
            print(name, " ".join(flags))
        return
    unknown = [n for n in args.names if n not in SWEEPS]
    if unknown:
        parser.error(f"unknown sweep {unknown[0]!r}; known: {', '.join(SWEEPS)}")
    for name in args.names:
        print(f"{name}: {run(name)}", flush=True)


if __name__ == "__main__":
    main()
